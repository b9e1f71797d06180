#include "trocar/common/rcm.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "trocar/common/assert.hpp"

namespace trocar {
namespace {

// Below this the projection of world x onto the plane normal to z is taken as degenerate (z is
// parallel to world x) and world y is projected instead (DESIGN.md).
constexpr double kDegenerateProjection = 1e-6;

Vec3 ProjectOnPlane(const Vec3& v, const Vec3& unit_normal) {
  return v - v.dot(unit_normal) * unit_normal;
}

}  // namespace

RcmFrame::RcmFrame(const Vec3& rcm_W, const Vec3& insertion_axis_W) {
  TROCAR_THROW_UNLESS(rcm_W.allFinite(), "rcm=", rcm_W.transpose());
  const double norm = insertion_axis_W.norm();
  TROCAR_THROW_UNLESS(std::isfinite(norm) && norm > 0.0,
                      "insertion axis must be finite and non-zero, axis=",
                      insertion_axis_W.transpose());
  const Vec3 z = insertion_axis_W / norm;
  Vec3 x = ProjectOnPlane(Vec3::UnitX(), z);
  if (x.norm() < kDegenerateProjection) x = ProjectOnPlane(Vec3::UnitY(), z);
  x.normalize();
  const Vec3 y = z.cross(x);
  Mat3 R;
  R.col(0) = x;
  R.col(1) = y;
  R.col(2) = z;
  T_W_R_.linear() = R;
  T_W_R_.translation() = rcm_W;
}

Vec3 RcmFrame::Direction_W(double theta_rad, double phi_rad) const noexcept {
  const double st = std::sin(theta_rad);
  const Vec3 u_R(st * std::cos(phi_rad), st * std::sin(phi_rad), std::cos(theta_rad));
  return T_W_R_.linear() * u_R;
}

Status RcmFrame::TipToConfig(const Vec3& tip_W, RodConfig* config) const noexcept {
  if (!tip_W.allFinite()) return Status::kInvalidInput;
  const Vec3 tip_R = T_W_R_.inverse(Eigen::Isometry) * tip_W;
  const double depth = tip_R.norm();
  if (!(depth >= kMinInsertionDepthM)) return Status::kInvalidInput;
  // atan2 of (ρ, z) keeps full precision near θ = 0 and θ = π, where acos(z / d) does not.
  const double rho = std::hypot(tip_R.x(), tip_R.y());
  double phi = std::atan2(tip_R.y(), tip_R.x());
  if (phi < 0.0) phi += 2.0 * std::numbers::pi;
  if (phi >= 2.0 * std::numbers::pi) phi = 0.0;  // -0 rounding up to 2π
  config->theta_rad = std::atan2(rho, tip_R.z());
  config->phi_rad = phi;
  config->depth_m = depth;
  return Status::kOk;
}

Vec3 RcmFrame::ConfigToTip_W(const RodConfig& config) const noexcept {
  return origin_W() + config.depth_m * Direction_W(config.theta_rad, config.phi_rad);
}

Status RodDirection(const Vec3& rcm, const Vec3& tip, Vec3* direction) noexcept {
  const Vec3 m = tip - rcm;
  const double length = m.norm();
  if (!std::isfinite(length) || length < kMinInsertionDepthM) return Status::kInvalidInput;
  *direction = m / length;
  return Status::kOk;
}

Status TipToPointVelocity(const Vec3& rcm, const Vec3& tip, const Vec3& tip_velocity,
                          double point_distance_m, Vec3* point_velocity) noexcept {
  Vec3 u;
  if (RodDirection(rcm, tip, &u) != Status::kOk || !tip_velocity.allFinite() ||
      !(point_distance_m >= 0.0) || !std::isfinite(point_distance_m)) {
    return Status::kInvalidInput;
  }
  const double length = (tip - rcm).norm();
  const Vec3 v_proj = tip_velocity.dot(u) * u;                         // eq. (4)
  const Vec3 v_res = tip_velocity - v_proj;                            // eq. (5)
  *point_velocity = (point_distance_m / length) * v_res + v_proj;      // eq. (6)
  return Status::kOk;
}

Status PointToTipVelocity(const Vec3& rcm, const Vec3& tip, const Vec3& point_velocity,
                          double point_distance_m, Vec3* tip_velocity) noexcept {
  Vec3 u;
  if (RodDirection(rcm, tip, &u) != Status::kOk || !point_velocity.allFinite() ||
      !(point_distance_m >= kMinInsertionDepthM) || !std::isfinite(point_distance_m)) {
    return Status::kInvalidInput;
  }
  const double length = (tip - rcm).norm();
  const Vec3 v_proj = point_velocity.dot(u) * u;
  const Vec3 v_res = point_velocity - v_proj;
  *tip_velocity = (length / point_distance_m) * v_res + v_proj;  // eq. (6) solved for the tip
  return Status::kOk;
}

Mat3 ShaftOrientation(const Vec3& rcm_W, const Vec3& tip_W, const Mat3& R_ref) noexcept {
  const Vec3 d = tip_W - rcm_W;
  const double len = d.norm();
  if (!(len > kMinInsertionDepthM) || !d.allFinite()) return R_ref;
  const Vec3 z = d / len;
  Vec3 x = ProjectOnPlane(R_ref.col(0), z);
  if (x.norm() < kDegenerateProjection) x = ProjectOnPlane(R_ref.col(1), z);
  if (x.norm() < kDegenerateProjection) x = ProjectOnPlane(Vec3::UnitX(), z);
  if (x.norm() < kDegenerateProjection) x = ProjectOnPlane(Vec3::UnitY(), z);
  x.normalize();
  Mat3 R;
  R.col(0) = x;
  R.col(1) = z.cross(x);
  R.col(2) = z;
  return R;
}

Mat3 ShaftOrientationWithRoll(const Vec3& rcm_W, const Vec3& tip_W, double roll_rad) noexcept {
  const Mat3 R0 = ShaftOrientation(rcm_W, tip_W, Mat3::Identity());
  const Vec3 z = R0.col(2);
  Vec3 x = ProjectOnPlane(Vec3::UnitX(), z);
  if (x.norm() < kDegenerateProjection) x = ProjectOnPlane(Vec3::UnitY(), z);
  x.normalize();
  Mat3 R;
  R.col(0) = std::cos(roll_rad) * x + std::sin(roll_rad) * z.cross(x);
  R.col(2) = z;
  R.col(1) = z.cross(R.col(0));
  return R;
}

double ShaftMisalignmentRad(const Vec3& rcm_W, const Pose3& T) noexcept {
  const Vec3 d = T.translation() - rcm_W;
  const double len = d.norm();
  if (!(len > kMinInsertionDepthM)) return M_PI;
  // atan2 of the sine and cosine: exact near 0, where acos of a dot product loses half the digits.
  const Vec3 z = T.linear().col(2).normalized(), u = d / len;
  return std::atan2(z.cross(u).norm(), z.dot(u));
}

}  // namespace trocar
