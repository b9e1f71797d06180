#pragma once

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>
#include <vector>

#include "random_vectors.hpp"
#include "trocar/common/segment.hpp"
#include "trocar/planning/ds_modulation.hpp"

/// Seeded random scenes for the local planner: a commanded instrument through its RCM at the
/// origin (inserted along +z), a start tip and a control point, and 1–5 obstacles: static capsules
/// near the straight path, and laparoscopic instruments pivoting about their own trocars (4–8 cm
/// from ours, on the abdominal wall z = 0) with tip speeds up to 5 cm/s until they come to rest.
namespace trocar::test {

struct ScriptedObstacle {
  bool pivoting = false;
  Capsule capsule;        ///< Static pose, or the pose at t = 0 (axis.a = its RCM).
  Vec3 pivot_axis = Vec3::UnitX();  ///< Unit rotation axis through its RCM.
  double amplitude_rad = 0.0;       ///< angle(t) = A sin(2π f t) while t < stop_s.
  double frequency_hz = 0.0;
  double stop_s = 0.0;

  double Angle(double t) const {
    const double tt = std::min(t, stop_s);
    return amplitude_rad * std::sin(2 * std::numbers::pi * frequency_hz * tt);
  }
  double AngularRate(double t) const {
    if (!pivoting || t >= stop_s) return 0.0;
    return amplitude_rad * 2 * std::numbers::pi * frequency_hz *
           std::cos(2 * std::numbers::pi * frequency_hz * t);
  }
  /// The obstacle as the DS layer sees it at time t (exact pose and velocity).
  planning::DsObstacle At(double t) const {
    planning::DsObstacle o;
    o.capsule = capsule;
    if (!pivoting) return o;
    const Eigen::AngleAxisd rot(Angle(t), pivot_axis);
    const Vec3 rcm = capsule.axis.a;
    o.capsule.axis.b = rcm + rot * (capsule.axis.b - rcm);
    o.motion = planning::DsObstacle::Motion::kPivot;
    o.velocity_b = AngularRate(t) * pivot_axis.cross(o.capsule.axis.b - rcm);
    return o;
  }
};

struct DsScene {
  Vec3 rcm = Vec3::Zero();
  Vec3 start = Vec3::Zero();
  Vec3 goal = Vec3::Zero();
  double goal_time_s = 0.0;
  std::vector<ScriptedObstacle> obstacles;
  double last_stop_s = 0.0;  ///< When the last obstacle stops.
};

/// Γ of obstacle `o` against the tool rod [rcm, tip], as the DS layer defines it.
inline double Gamma(const Vec3& rcm, const Vec3& tip, const planning::DsObstacle& o,
                    const planning::DsParams& p) {
  const double d = ClosestPoints({rcm, tip}, o.capsule.axis).distance_m();
  const double r = p.tool_radius_m + o.capsule.radius_m + p.safety_margin_m;
  return (d / r) * (d / r);
}

class DsSceneGenerator {
 public:
  DsSceneGenerator(std::uint64_t seed, const planning::DsParams& params)
      : rng_(seed), params_(params) {}

  /// A scene in which avoidance is possible for some planner:
  /// - it starts collision-free (Γ ≥ 1.2 for every obstacle);
  /// - no obstacle comes within 2 cm of the commanded tool's RCM, where a rod cannot move sideways;
  /// - no two obstacles ever come closer than the tool's diameter plus twice the margin plus 2 mm:
  ///   a narrower gap is a wall the tool cannot pass, and a tool caught between two closing walls
  ///   has no escape whatever the planner does.
  DsScene Next() {
    for (;;) {
      DsScene s = Draw();
      if (Acceptable(s)) return s;
    }
  }

 private:
  double U(double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng_); }
  Vec3 Unit() { return RandomUnitVector(rng_); }
  Vec3 InCone(double depth, double max_angle) {
    const double th = max_angle * std::sqrt(U(0, 1)), ph = U(0, 2 * std::numbers::pi);
    return depth * Vec3(std::sin(th) * std::cos(ph), std::sin(th) * std::sin(ph), std::cos(th));
  }

  DsScene Draw() {
    DsScene s;
    s.start = InCone(U(0.08, 0.12), 0.45);
    do s.goal = InCone(U(0.08, 0.14), 0.45);
    while ((s.goal - s.start).norm() < 0.02);
    s.goal_time_s = U(3.0, 6.0);
    const int n = 1 + static_cast<int>(rng_() % 5);
    for (int k = 0; k < n; ++k) {
      ScriptedObstacle o;
      const Vec3 on_path = s.start + U(0.1, 0.9) * (s.goal - s.start);
      if (rng_() % 2 == 0) {
        const Vec3 c = on_path + U(0.006, 0.02) * Unit();
        const Vec3 half = U(0.005, 0.03) * Unit();
        o.capsule = {{c - half, c + half}, U(0.001, 0.004)};
      } else {
        o.pivoting = true;
        const double ang = U(0, 2 * std::numbers::pi), dist = U(0.04, 0.08);
        const Vec3 rcm(dist * std::cos(ang), dist * std::sin(ang), 0.0);
        const Vec3 tip = on_path + U(0.005, 0.03) * Unit();
        o.capsule = {{rcm, tip}, U(0.0025, 0.004)};
        const Vec3 axis = (tip - rcm).normalized();
        o.pivot_axis = axis.cross(Unit()).normalized();
        const double length = (tip - rcm).norm();
        o.frequency_hz = U(0.1, 0.5);
        // Tip speed A 2π f L ≤ 5 cm/s.
        o.amplitude_rad = std::min(0.5, 0.05 / (2 * std::numbers::pi * o.frequency_hz * length)) *
                          U(0.3, 1.0);
        // They come to rest at a turning point of the sinusoid (zero velocity), some time in
        // [1, 6] s: real instruments decelerate; an instantaneous stop at 5 cm/s is a velocity
        // error of 5 cm/s within one 5 ms step, more than any 200 Hz planner can absorb.
        const double quarter = 1.0 / (4.0 * o.frequency_hz);
        const int k_min = static_cast<int>(std::ceil((1.0 / quarter - 1.0) / 2.0));
        const int k_max = static_cast<int>(std::floor((6.0 / quarter - 1.0) / 2.0));
        const int turn = std::max(0, k_min) + static_cast<int>(rng_() % static_cast<std::uint64_t>(
                                                std::max(1, k_max - std::max(0, k_min) + 1)));
        o.stop_s = (2 * turn + 1) * quarter;
        s.last_stop_s = std::max(s.last_stop_s, o.stop_s);
      }
      s.obstacles.push_back(o);
    }
    return s;
  }

  bool Acceptable(const DsScene& s) const {
    const double min_separation = 2.0 * (params_.tool_radius_m + params_.safety_margin_m) + 0.002;
    for (double t = 0.0; t <= s.last_stop_s + 0.05; t += 0.05) {
      for (std::size_t i = 0; i < s.obstacles.size(); ++i) {
        for (std::size_t j = i + 1; j < s.obstacles.size(); ++j) {
          if (Distance(s.obstacles[i].At(t).capsule, s.obstacles[j].At(t).capsule).distance_m <
              min_separation) {
            return false;
          }
        }
      }
    }
    for (const auto& o : s.obstacles) {
      if (Gamma(s.rcm, s.start, o.At(0.0), params_) < 1.2) return false;
      for (double t = 0.0; t <= o.stop_s + 0.05; t += 0.05) {
        const auto at = o.At(t);
        if (ClosestPoints({s.rcm, s.rcm}, at.capsule.axis).distance_m() - at.capsule.radius_m <
            0.02) {
          return false;
        }
      }
    }
    return true;
  }

  std::mt19937_64 rng_;
  planning::DsParams params_;
};

}  // namespace trocar::test
