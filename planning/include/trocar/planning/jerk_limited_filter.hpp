#pragma once

#include "trocar/common/types.hpp"

namespace trocar::planning {

/// Bounds of a jerk-limited velocity reference. SI units.
struct JerkLimits {
  /// ‖a‖ ≤ this [m/s²]. > 0 and finite.
  double max_acceleration_mps2 = 1.0;
  /// ‖ȧ‖ ≤ this [m/s³]. > 0 and finite.
  double max_jerk_mps3 = 10.0;

  /// Throws trocar::ConfigError naming the field and its value.
  void Validate() const;
};

/// Online jerk-limited tracking of a velocity target in R³ (an S-curve in velocity).
///
/// State (v, a). Each step of length dt picks the next acceleration a⁺ with ‖a⁺ − a‖ ≤ J dt and
/// ‖a⁺‖ ≤ A, integrates v⁺ = v + (a + a⁺) dt / 2 (exact for the piecewise-linear acceleration a
/// piecewise-constant jerk gives), and returns v⁺. Along the error e = v* − v, a⁺ is the largest
/// acceleration from which the error can still be closed with no overshoot by ramping the
/// acceleration back to zero at the jerk bound:
///
///   c = |e| − a_e dt / 2,   a⁺_e = sign(c) · J (√(dt²/4 + 2|c|/J) − dt/2),
///
/// (the root of |e| − (a_e + x) dt/2 − x|x|/(2J) = 0, a_e the acceleration along e), clipped to
/// the jerk and acceleration bounds; the acceleration across e is ramped to zero at the jerk bound
/// in the same vector step. In one dimension from rest this is bang-bang in jerk: the time-optimal
/// S-curve (ramp up at J, cruise at A, ramp down at J; T = Δv/A + A/J, or 2√(Δv/J) when
/// Δv < A²/J), reached to within one step, and it ends exactly at the target with zero
/// acceleration (a discrete landing: the last steps solve for it).
///
/// Never allocates, never throws after construction; non-finite inputs leave the state unchanged.
class JerkLimitedFilter {
 public:
  /// Validates the limits (throws trocar::ConfigError).
  explicit JerkLimitedFilter(const JerkLimits& limits);

  /// One step towards `target_velocity` over dt_s > 0; returns the new velocity.
  Vec3 Step(const Vec3& target_velocity, double dt_s) noexcept;
  /// Sets the state (e.g. at rest, or after something else decided the velocity).
  void Reset(const Vec3& velocity, const Vec3& acceleration = Vec3::Zero()) noexcept;
  /// Something else decided the velocity over the last step (a safety override of the filter's
  /// output): the state follows the imposed velocity within the acceleration bound,
  /// v ← v_before + clip(v_imposed − v_before, A dt), a ← (v − v_before) / dt, v_before the
  /// velocity before that step. Not all the way: a brief override (a barrier step, an escape)
  /// leaves a bounded trace in the reference, instead of a fast state the filter must then brake
  /// from over centimetres; the override itself is re-imposed by its owner at every step it binds.
  void Override(const Vec3& imposed_velocity, const Vec3& velocity_before, double dt_s) noexcept;

  [[nodiscard]] const Vec3& velocity() const noexcept { return v_; }
  [[nodiscard]] const Vec3& acceleration() const noexcept { return a_; }
  [[nodiscard]] const JerkLimits& limits() const noexcept { return limits_; }

 private:
  JerkLimits limits_;
  Vec3 v_ = Vec3::Zero();
  Vec3 a_ = Vec3::Zero();
};

}  // namespace trocar::planning
