#pragma once

#include "trocar/common/types.hpp"

namespace trocar::planning {

/// A cubic Hermite segment in time: position p0 with velocity v0 at t0, p1 with velocity v1 at t1
/// (C¹ at both ends). The building block of the DTR spline of eqs. (1)–(3), and the segment the
/// local planner rebuilds from its new position to the next control point (paper §III, last
/// paragraph). Units: m, m/s, s. Outside [t0, t1] the segment is held at the nearer end: position
/// and velocity of that end, zero acceleration.
class HermiteSegment {
 public:
  HermiteSegment() = default;
  /// Requires t1 > t0 (throws trocar::Error otherwise, naming both).
  HermiteSegment(double t0_s, const Vec3& p0, const Vec3& v0, double t1_s, const Vec3& p1,
                 const Vec3& v1);

  [[nodiscard]] Vec3 Position(double t_s) const noexcept;
  [[nodiscard]] Vec3 Velocity(double t_s) const noexcept;
  [[nodiscard]] Vec3 Acceleration(double t_s) const noexcept;

  [[nodiscard]] double t0_s() const { return t0_; }
  [[nodiscard]] double t1_s() const { return t1_; }
  /// Power-basis coefficients in τ = (t − t0) / (t1 − t0): p(τ) = c0 + c1 τ + c2 τ² + c3 τ³.
  [[nodiscard]] const Vec3& coefficient(int i) const { return c_[i]; }

 private:
  double t0_ = 0.0;
  double t1_ = 1.0;
  Vec3 c_[4] = {Vec3::Zero(), Vec3::Zero(), Vec3::Zero(), Vec3::Zero()};
};

}  // namespace trocar::planning
