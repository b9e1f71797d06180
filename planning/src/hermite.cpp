#include "trocar/planning/hermite.hpp"

#include <algorithm>

#include "trocar/common/assert.hpp"

namespace trocar::planning {

HermiteSegment::HermiteSegment(double t0_s, const Vec3& p0, const Vec3& v0, double t1_s,
                               const Vec3& p1, const Vec3& v1)
    : t0_(t0_s), t1_(t1_s) {
  TROCAR_THROW_UNLESS(t1_s > t0_s, "t0_s=", t0_s, " t1_s=", t1_s);
  const double T = t1_s - t0_s;
  c_[0] = p0;
  c_[1] = T * v0;
  c_[2] = 3.0 * (p1 - p0) - T * (2.0 * v0 + v1);
  c_[3] = 2.0 * (p0 - p1) + T * (v0 + v1);
}

Vec3 HermiteSegment::Position(double t_s) const noexcept {
  const double tau = std::clamp((t_s - t0_) / (t1_ - t0_), 0.0, 1.0);
  return c_[0] + tau * (c_[1] + tau * (c_[2] + tau * c_[3]));
}

Vec3 HermiteSegment::Velocity(double t_s) const noexcept {
  const double tau = std::clamp((t_s - t0_) / (t1_ - t0_), 0.0, 1.0);
  return (c_[1] + tau * (2.0 * c_[2] + 3.0 * tau * c_[3])) / (t1_ - t0_);
}

Vec3 HermiteSegment::Acceleration(double t_s) const noexcept {
  if (t_s < t0_ || t_s > t1_) return Vec3::Zero();
  const double T = t1_ - t0_;
  const double tau = (t_s - t0_) / T;
  return (2.0 * c_[2] + 6.0 * tau * c_[3]) / (T * T);
}

}  // namespace trocar::planning
