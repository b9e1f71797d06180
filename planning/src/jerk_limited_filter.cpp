#include "trocar/planning/jerk_limited_filter.hpp"

#include <algorithm>
#include <cmath>

#include "trocar/common/assert.hpp"

namespace trocar::planning {
namespace {

// Scales x into the ball of radius r (the nearest point of the ball: never farther from a point
// inside it than x was).
Vec3 ClipNorm(const Vec3& x, double r) {
  const double n = x.norm();
  return n > r ? Vec3(x * (r / n)) : x;
}

}  // namespace

void JerkLimits::Validate() const {
  TROCAR_PARAM_UNLESS(max_acceleration_mps2 > 0.0 && std::isfinite(max_acceleration_mps2),
                      "JerkLimits.max_acceleration_mps2", max_acceleration_mps2, "must be > 0 and finite");
  TROCAR_PARAM_UNLESS(max_jerk_mps3 > 0.0 && std::isfinite(max_jerk_mps3), "JerkLimits.max_jerk_mps3",
                      max_jerk_mps3, "must be > 0 and finite");
}

JerkLimitedFilter::JerkLimitedFilter(const JerkLimits& limits) : limits_(limits) { limits_.Validate(); }

void JerkLimitedFilter::Reset(const Vec3& velocity, const Vec3& acceleration) noexcept {
  if (!velocity.allFinite() || !acceleration.allFinite()) return;
  v_ = velocity;
  a_ = ClipNorm(acceleration, limits_.max_acceleration_mps2);
}

void JerkLimitedFilter::Override(const Vec3& imposed_velocity, const Vec3& velocity_before, double dt_s) noexcept {
  if (!(dt_s > 0.0) || !imposed_velocity.allFinite() || !velocity_before.allFinite()) return;
  const Vec3 dv = ClipNorm(imposed_velocity - velocity_before, limits_.max_acceleration_mps2 * dt_s);
  v_ = velocity_before + dv;
  a_ = dv / dt_s;
}

Vec3 JerkLimitedFilter::Step(const Vec3& target_velocity, double dt_s) noexcept {
  if (!(dt_s > 0.0) || !std::isfinite(dt_s) || !target_velocity.allFinite()) return v_;
  const double A = limits_.max_acceleration_mps2, J = limits_.max_jerk_mps3, dj = J * dt_s;
  const Vec3 e = target_velocity - v_;
  const double e_norm = e.norm();
  // The direction the error is closed along; at zero error, against the acceleration (which must
  // be ramped out).
  Vec3 u;
  if (e_norm > 0.0) {
    u = e / e_norm;
  } else if (a_.squaredNorm() > 0.0) {
    u = -a_.normalized();
  } else {
    return v_;  // at the target, at rest in acceleration
  }
  const double a_e = a_.dot(u);
  // The error left after this step at zero acceleration change: c = |e| − a_e dt / 2.
  const double c = e_norm - 0.5 * a_e * dt_s;
  Vec3 a_next;
  // Landing: the a⁺ that closes the error over this step and the next (with a⁺⁺ = 0), if the
  // bounds allow it: e − (a + a⁺) dt/2 = a⁺ dt/2.
  const Vec3 landing = (e - 0.5 * dt_s * a_) / dt_s;
  if ((landing - a_).norm() <= dj && landing.norm() <= std::min(dj, A)) {
    a_next = landing;
  } else {
    // The largest recoverable a⁺ along e (header). Ramping an acceleration x to zero in whole steps
    // gains up to J dt²/8 more velocity than x²/(2J) (the last, partial step): it is reserved.
    const double cc = std::max(std::abs(c) - 0.125 * J * dt_s * dt_s, 0.0);
    const double x = std::copysign(J * (std::sqrt(0.25 * dt_s * dt_s + 2.0 * cc / J) - 0.5 * dt_s), c);
    const Vec3 a_wanted = std::clamp(x, -A, A) * u;  // and nothing across e
    a_next = ClipNorm(a_ + ClipNorm(a_wanted - a_, dj), A);
  }
  v_ += 0.5 * dt_s * (a_ + a_next);
  a_ = a_next;
  return v_;
}

}  // namespace trocar::planning
