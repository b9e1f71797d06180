#pragma once

#include "trocar/common/status.hpp"
#include "trocar/common/types.hpp"

namespace trocar {

/// The orientation of a tool tip on a rod through an RCM, as CRTK's `*_cp` poses carry it (the
/// dVRK PSM's tip frame with its wrist straight): z along the shaft, from the RCM to the tip; x the
/// reference's x axis projected onto the plane normal to z (the roll held: the least rotation
/// about z that brings the reference's z onto the shaft), its y axis projected where x is
/// parallel to the shaft; y = z × x. A proper rotation (det +1). With the tip within
/// kMinInsertionDepthM of the RCM (no shaft direction) the reference is returned as it is.
[[nodiscard]] Mat3 ShaftOrientation(const Vec3& rcm_W, const Vec3& tip_W, const Mat3& R_W_reference) noexcept;

/// The same with a roll set outright: x the RCM frame's x axis (DESIGN.md: world x projected, or
/// world y) of the shaft direction, turned by `roll_rad` about the shaft.
[[nodiscard]] Mat3 ShaftOrientationWithRoll(const Vec3& rcm_W, const Vec3& tip_W, double roll_rad) noexcept;

/// The angle between a pose's z axis and the shaft from `rcm_W` to its origin [rad] (π when the
/// origin is at the RCM): how far a commanded tip orientation is from one the rod can take.
[[nodiscard]] double ShaftMisalignmentRad(const Vec3& rcm_W, const Pose3& T_W_tip) noexcept;

/// Configuration of a rod through an RCM in its frame R (DESIGN.md): polar angle θ from the R z axis,
/// azimuth φ about it in [0, 2π), and insertion depth d (distance from the RCM to the tip).
struct RodConfig {
  double theta_rad = 0.0;
  double phi_rad = 0.0;
  double depth_m = 0.0;
};

/// Insertion depths below this are "tip at the RCM": the rod direction is undefined there.
inline constexpr double kMinInsertionDepthM = 1e-9;

/// The RCM frame R of an instrument, `T_W_R`, with DESIGN.md's axis convention:
/// origin at the trocar point; z along the nominal insertion axis, into the body; x the world x
/// axis projected onto the plane normal to z (the world y axis projected, when z is parallel to
/// world x, i.e. when the projection of world x is shorter than 1e-6); y = z × x.
/// Immutable after construction, so safe to share between threads.
class RcmFrame {
 public:
  /// Builds R from the trocar point and the insertion axis, both in W.
  /// Throws trocar::Error if the axis is zero or not finite, or the point is not finite.
  RcmFrame(const Vec3& rcm_W, const Vec3& insertion_axis_W);

  [[nodiscard]] const Pose3& T_W_R() const { return T_W_R_; }
  [[nodiscard]] Vec3 origin_W() const { return T_W_R_.translation(); }
  [[nodiscard]] Mat3 R_W_R() const { return T_W_R_.linear(); }

  /// Unit direction u(θ, φ) = R · [sinθ cosφ, sinθ sinφ, cosθ] in W (DESIGN.md depth-map grid).
  [[nodiscard]] Vec3 Direction_W(double theta_rad, double phi_rad) const noexcept;

  /// (θ, φ, d) of a tip given in W. Returns kInvalidInput (and leaves *config untouched) when the
  /// tip is within kMinInsertionDepthM of the RCM or not finite.
  [[nodiscard]] Status TipToConfig(const Vec3& tip_W, RodConfig* config) const noexcept;

  /// The tip in W of a configuration: origin + d · u(θ, φ).
  [[nodiscard]] Vec3 ConfigToTip_W(const RodConfig& config) const noexcept;

 private:
  Pose3 T_W_R_ = Pose3::Identity();
};

/// The unit direction of the rod from the RCM to the tip. kInvalidInput when the tip is at the RCM
/// (closer than kMinInsertionDepthM) or an input is not finite.
[[nodiscard]] Status RodDirection(const Vec3& rcm, const Vec3& tip, Vec3* direction) noexcept;

/// The point of the rod at distance `distance_m` from the RCM along the unit `direction`.
[[nodiscard]] inline Vec3 PointOnRod(const Vec3& rcm, const Vec3& direction, double distance_m) {
  return rcm + distance_m * direction;
}

/// Eqs. (4)–(6): the velocity of the rod point at distance s = `point_distance_m` from the RCM,
/// given the tip velocity. With m = tip − rcm, the component of the tip velocity along m is shared
/// by every point of the rod (insertion, eq. (4)); the perpendicular component (eq. (5)) is a
/// rotation about the RCM and scales by s / ‖m‖ (eq. (6); the paper's p_t is the trocar point).
/// kInvalidInput when the tip is at the RCM, s < 0 or an input is not finite.
[[nodiscard]] Status TipToPointVelocity(const Vec3& rcm, const Vec3& tip, const Vec3& tip_velocity,
                                        double point_distance_m, Vec3* point_velocity) noexcept;

/// The inverse of eqs. (4)–(6), honouring the RCM constraint: the tip velocity that moves the rod
/// point at distance s from the RCM with `point_velocity` (axial part unchanged, perpendicular part
/// scaled by ‖m‖ / s). Every point velocity is reachable for s > 0; kInvalidInput when the tip is at
/// the RCM, s < kMinInsertionDepthM (the point at the RCM cannot move sideways) or an input is not
/// finite.
[[nodiscard]] Status PointToTipVelocity(const Vec3& rcm, const Vec3& tip, const Vec3& point_velocity,
                                        double point_distance_m, Vec3* tip_velocity) noexcept;

}  // namespace trocar
