#pragma once

#include <algorithm>
#include <cmath>
#include <limits>

#include "trocar/common/segment.hpp"

/// Brute-force oracle for the closest distance between two segments, written independently of
/// trocar::ClosestPoints (no shared code).
///
/// f(s) = min_t ‖P(s) − Q(t)‖ is convex in s (partial minimisation of a jointly convex function)
/// and |d1|-Lipschitz; the inner minimum over t is the clamped projection of P(s) on Q. The oracle
/// samples s densely, then, because the minimiser of a convex function lies within one sample of
/// the best sample, brackets it there and shrinks the bracket by golden-section search. Every value
/// it reports is the distance of a feasible pair, so it is never below the true minimum; after the
/// refinement it exceeds it by at most |d1| · bracket width (< 1e-15 · |d1|).
namespace trocar::test {

inline double PointSegmentDistance(const Vec3& x, const Vec3& a, const Vec3& b) {
  const Vec3 d = b - a;
  const double dd = d.dot(d);
  double t = 0.0;
  if (dd > 0.0) t = std::min(1.0, std::max(0.0, (x - a).dot(d) / dd));
  return (a + t * d - x).norm();
}

struct BruteForceResult {
  double distance_m = std::numeric_limits<double>::infinity();
  double s = 0.0;
};

inline BruteForceResult BruteForceSegmentDistance(const Segment& P, const Segment& Q,
                                                  int samples = 256) {
  const auto f = [&](double s) { return PointSegmentDistance(P.a + s * (P.b - P.a), Q.a, Q.b); };
  BruteForceResult best;
  int best_k = 0;
  for (int k = 0; k <= samples; ++k) {
    const double s = static_cast<double>(k) / samples;
    const double d = f(s);
    if (d < best.distance_m) best = {d, s}, best_k = k;
  }
  double lo = static_cast<double>(std::max(best_k - 1, 0)) / samples;
  double hi = static_cast<double>(std::min(best_k + 1, samples)) / samples;
  const double g = (std::sqrt(5.0) - 1.0) / 2.0;
  double x1 = hi - g * (hi - lo), x2 = lo + g * (hi - lo);
  double f1 = f(x1), f2 = f(x2);
  for (int it = 0; it < 80; ++it) {
    if (f1 <= f2) {
      hi = x2, x2 = x1, f2 = f1, x1 = hi - g * (hi - lo), f1 = f(x1);
    } else {
      lo = x1, x1 = x2, f1 = f2, x2 = lo + g * (hi - lo), f2 = f(x2);
    }
  }
  for (double s : {x1, x2, lo, hi}) {
    const double d = f(s);
    if (d < best.distance_m) best = {d, s};
  }
  return best;
}

}  // namespace trocar::test
