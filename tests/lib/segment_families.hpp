#pragma once

#include <array>
#include <cmath>
#include <random>
#include <string_view>

#include "random_vectors.hpp"
#include "trocar/common/segment.hpp"

/// Seeded generators of segment pairs, one per family the foundation issue names. Coordinates are
/// in metres at laparoscopic scale (a 0.2 m cube, segments up to ~0.35 m).
namespace trocar::test {

enum class SegmentFamily {
  kGeneral,       ///< Independent uniform endpoints.
  kParallel,      ///< Parallel or antiparallel, random offset and lengths.
  kCollinear,     ///< On one line: overlapping, touching or disjoint.
  kCrossing,      ///< Both pass through a common point (distance 0).
  kZeroLength,    ///< One or both segments are points.
  kNearParallel,  ///< Angle 10^U(-12, -3) rad, the ill-conditioned family.
};

inline constexpr std::array<SegmentFamily, 6> kAllSegmentFamilies = {
    SegmentFamily::kGeneral,  SegmentFamily::kParallel,   SegmentFamily::kCollinear,
    SegmentFamily::kCrossing, SegmentFamily::kZeroLength, SegmentFamily::kNearParallel};

inline std::string_view Name(SegmentFamily f) {
  switch (f) {
    case SegmentFamily::kGeneral: return "general";
    case SegmentFamily::kParallel: return "parallel";
    case SegmentFamily::kCollinear: return "collinear";
    case SegmentFamily::kCrossing: return "crossing";
    case SegmentFamily::kZeroLength: return "zero_length";
    case SegmentFamily::kNearParallel: return "near_parallel";
  }
  return "?";
}

class SegmentPairGenerator {
 public:
  explicit SegmentPairGenerator(std::uint64_t seed) : rng_(seed) {}

  std::pair<Segment, Segment> Next(SegmentFamily family) {
    switch (family) {
      case SegmentFamily::kGeneral:
        return {{Point(), Point()}, {Point(), Point()}};
      case SegmentFamily::kParallel: {
        const Vec3 a = Point();
        const Vec3 d = UnitVector() * Uniform(0.001, 0.15);
        const Vec3 c = Point();
        return {{a, a + d}, {c, c + Uniform(-2.0, 2.0) * d}};
      }
      case SegmentFamily::kCollinear: {
        const Vec3 o = Point();
        const Vec3 u = UnitVector();
        return {{o + Uniform(-0.1, 0.1) * u, o + Uniform(-0.1, 0.1) * u},
                {o + Uniform(-0.1, 0.1) * u, o + Uniform(-0.1, 0.1) * u}};
      }
      case SegmentFamily::kCrossing: {
        const Vec3 x = Point();
        const Vec3 u = UnitVector() * Uniform(0.001, 0.15);
        const Vec3 v = UnitVector() * Uniform(0.001, 0.15);
        const double s = Uniform(0.0, 1.0), t = Uniform(0.0, 1.0);
        return {{x - s * u, x + (1.0 - s) * u}, {x - t * v, x + (1.0 - t) * v}};
      }
      case SegmentFamily::kZeroLength: {
        const Vec3 a = Point(), c = Point();
        const int which = static_cast<int>(rng_() % 3);
        if (which == 0) return {{a, a}, {c, Point()}};
        if (which == 1) return {{a, Point()}, {c, c}};
        return {{a, a}, {c, c}};
      }
      case SegmentFamily::kNearParallel: {
        const Vec3 a = Point();
        const Vec3 u = UnitVector();
        const double angle = std::pow(10.0, Uniform(-12.0, -3.0));
        const Vec3 w = u.cross(UnitVector()).normalized();
        const Vec3 v = std::cos(angle) * u + std::sin(angle) * w;
        const Vec3 c = a + Point() * Uniform(0.0, 0.5);
        return {{a, a + u * Uniform(0.001, 0.15)}, {c, c + v * Uniform(-0.15, 0.15)}};
      }
    }
    return {};
  }

  double Uniform(double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng_); }
  Vec3 Point() { return {Uniform(-0.1, 0.1), Uniform(-0.1, 0.1), Uniform(-0.1, 0.1)}; }
  Vec3 UnitVector() { return RandomUnitVector(rng_); }
  std::mt19937_64& rng() { return rng_; }

 private:
  std::mt19937_64 rng_;
};

}  // namespace trocar::test
