#pragma once

#include <opencv2/core.hpp>

#include <cmath>
#include <limits>
#include <optional>
#include <random>

#include "trocar/common/types.hpp"

/// A rendered test fixture for segmentation (until the synthetic-scene renderer exists): an
/// analytic laparoscopic view in the left camera frame C — a tilted abdominal wall (plane), a
/// bladder (sphere) in front of it, and an instrument shaft (capsule) entering from the image
/// border — ray-cast exactly per pixel, shaded (Lambert + Phong from a light at the lens), with
/// seeded texture and depth noise. Ground truth: per-pixel labels and the shaft's axis.
namespace trocar::test {

struct SyntheticFrame {
  cv::Mat points_C;  ///< CV_32FC3
  cv::Mat colour;    ///< CV_8UC3 BGR
  cv::Mat truth;     ///< CV_8UC1: 0 wall, 1 bladder, 2 instrument, 255 nothing
  Vec3 shaft_base, shaft_tip;
  double shaft_radius = 0.0;
};

struct Hit {
  double t;
  Vec3 n;
  int what;
};

inline std::optional<Hit> RayPlane(const Vec3& d, const Vec3& n, double offset) {  // n·x = offset
  const double den = n.dot(d);
  if (std::abs(den) < 1e-12) return std::nullopt;
  const double t = offset / den;
  if (t <= 0) return std::nullopt;
  return Hit{t, den < 0 ? n : -n, 0};
}

inline std::optional<Hit> RaySphere(const Vec3& d, const Vec3& c, double r) {
  const double b = d.dot(c), disc = b * b - (c.squaredNorm() - r * r);
  if (disc < 0) return std::nullopt;
  const double t = b - std::sqrt(disc);
  if (t <= 0) return std::nullopt;
  return Hit{t, (t * d - c).normalized(), 1};
}

inline std::optional<Hit> RayCapsule(const Vec3& d, const Vec3& a, const Vec3& b, double r) {
  // Infinite cylinder about a + s·w, clipped to s ∈ [0, |b − a|], plus the sphere cap at b.
  const Vec3 w = (b - a).normalized();
  const double len = (b - a).norm();
  std::optional<Hit> best;
  const Vec3 dp = d - d.dot(w) * w, ap = -a - (-a).dot(w) * w;  // ray origin 0
  const double A = dp.squaredNorm(), B = 2 * dp.dot(ap), C = ap.squaredNorm() - r * r;
  const double disc = B * B - 4 * A * C;
  if (A > 1e-15 && disc >= 0) {
    const double t = (-B - std::sqrt(disc)) / (2 * A);
    const double s = (t * d - a).dot(w);
    if (t > 0 && s >= 0 && s <= len) {
      const Vec3 p = t * d;
      best = Hit{t, (p - a - s * w).normalized(), 2};
    }
  }
  if (auto cap = RaySphere(d, b, r); cap && (!best || cap->t < best->t)) best = Hit{cap->t, cap->n, 2};
  return best;
}

/// The random scene of one frame: wall, bladder and one shaft (capsule from base to tip).
struct SyntheticScene {
  Vec3 wall_n, bladder_c, shaft_base, shaft_tip;
  double wall_off = 0.0, bladder_r = 0.022, shaft_radius = 0.003;
};

/// A seeded scene: the shaft enters from the left or right border at a random angle, its tip near
/// the image centre 6.5–8.5 cm from the lens, 5–8 mm in diameter.
inline SyntheticScene RandomSyntheticScene(std::mt19937& rng) {
  std::uniform_real_distribution<double> U(0.0, 1.0);
  SyntheticScene sc;
  sc.wall_n = Vec3(0.15 * (U(rng) - 0.5), 0.3 + 0.2 * U(rng), -1.0).normalized();
  sc.wall_off = sc.wall_n.dot(Vec3(0, 0, 0.12));
  sc.bladder_c = Vec3(0.015 * (U(rng) - 0.5) + 0.012, 0.01 + 0.01 * U(rng), 0.095);
  const bool from_left = U(rng) < 0.5;
  sc.shaft_radius = 0.0025 + 0.0015 * U(rng);
  sc.shaft_tip = Vec3(0.01 * (U(rng) - 0.5), 0.01 * (U(rng) - 0.5), 0.065 + 0.02 * U(rng));
  const double ang = (U(rng) - 0.5) * 0.8;
  const Vec3 out_dir = Vec3((from_left ? -1.0 : 1.0) * std::cos(ang), std::sin(ang), -0.25 - 0.25 * U(rng)).normalized();
  sc.shaft_base = sc.shaft_tip + 0.12 * out_dir;  // beyond the image border
  return sc;
}

/// Renders a 640×512 frame of `sc` (f = 517 px: SCARED at half resolution); `depth_noise_m` is
/// the σ of the range noise.
inline SyntheticFrame RenderSyntheticScene(const SyntheticScene& sc, std::mt19937& rng,
                                           double depth_noise_m = 0.0002) {
  const int w = 640, h = 512;
  const double f = 517.0, cx = 319.5, cy = 255.5;
  SyntheticFrame out;
  out.points_C = cv::Mat(h, w, CV_32FC3);
  out.colour = cv::Mat(h, w, CV_8UC3);
  out.truth = cv::Mat(h, w, CV_8UC1);
  out.shaft_base = sc.shaft_base;
  out.shaft_tip = sc.shaft_tip;
  out.shaft_radius = sc.shaft_radius;
  const Vec3 wall_n = sc.wall_n, bladder_c = sc.bladder_c;
  const double wall_off = sc.wall_off, bladder_r = sc.bladder_r;
  std::normal_distribution<double> noise(0.0, depth_noise_m);
  cv::Mat tex(h / 4 + 1, w / 4 + 1, CV_32F);
  cv::theRNG().state = rng();
  cv::randu(tex, 0.75, 1.0);
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) {
      const Vec3 d = Vec3((u - cx) / f, (v - cy) / f, 1.0).normalized();
      std::optional<Hit> hit = RayPlane(d, wall_n, wall_off);
      if (auto s = RaySphere(d, bladder_c, bladder_r); s && (!hit || s->t < hit->t)) hit = s;
      if (auto c = RayCapsule(d, out.shaft_tip, out.shaft_base, out.shaft_radius); c && (!hit || c->t < hit->t)) hit = c;
      if (!hit) {
        out.points_C.at<cv::Vec3f>(v, u) = cv::Vec3f::all(std::numeric_limits<float>::quiet_NaN());
        out.colour.at<cv::Vec3b>(v, u) = cv::Vec3b(0, 0, 0);
        out.truth.at<unsigned char>(v, u) = 255;
        continue;
      }
      const Vec3 p = (hit->t + noise(rng)) * d;
      out.points_C.at<cv::Vec3f>(v, u) = cv::Vec3f(float(p.x()), float(p.y()), float(p.z()));
      out.truth.at<unsigned char>(v, u) = static_cast<unsigned char>(hit->what);
      // Light at the lens: Lambert + Phong (view and light directions coincide).
      const double lambert = std::max(0.0, -hit->n.dot(d));
      const double fall = std::min(1.0, 0.09 * 0.09 / (hit->t * hit->t));
      cv::Vec3d rgb;
      if (hit->what == 2) {
        const double spec = std::pow(lambert, 40.0);
        const double g = 40 + 150 * lambert * fall + 60 * spec;
        rgb = cv::Vec3d(g, g * 0.98, g * 1.02);  // steel: nearly neutral
      } else {
        const double t = tex.at<float>(v / 4, u / 4);
        const cv::Vec3d base = hit->what == 0 ? cv::Vec3d(200, 90, 95) : cv::Vec3d(210, 120, 150);
        rgb = base * (0.35 + 0.65 * lambert * fall) * t + cv::Vec3d::all(40 * std::pow(lambert, 60.0));
      }
      out.colour.at<cv::Vec3b>(v, u) = cv::Vec3b(cv::saturate_cast<unsigned char>(rgb[2]),
                                                  cv::saturate_cast<unsigned char>(rgb[1]),
                                                  cv::saturate_cast<unsigned char>(rgb[0]));
    }
  return out;
}

/// A random scene, rendered.
inline SyntheticFrame RenderSyntheticFrame(std::mt19937& rng, double depth_noise_m = 0.0002) {
  const SyntheticScene sc = RandomSyntheticScene(rng);
  return RenderSyntheticScene(sc, rng, depth_noise_m);
}

}  // namespace trocar::test
