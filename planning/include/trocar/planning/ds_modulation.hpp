#pragma once

#include <cstddef>
#include <span>
#include <vector>

#include "trocar/common/segment.hpp"
#include "trocar/common/status.hpp"
#include "trocar/common/types.hpp"
#include "trocar/planning/jerk_limited_filter.hpp"

namespace trocar::planning {

/// Whether an obstacle still modulates the velocity when the tool moves away from it.
enum class TailEffect {
  kOff,  ///< No modulation (M^k = I) when the relative velocity points away from obstacle k.
  kOn,   ///< Modulate always, as eq. (14) is printed (the "tail" bends the flow behind obstacles).
};

/// The discrete-time barrier that keeps Γ > 1 between the 200 Hz samples (see DsModulator).
enum class SafetyFilter { kOn, kOff };

/// Parameters of the DS modulation (paper §III). Lengths m, speeds m/s, times s.
struct DsParams {
  /// ρ of eq. (17), > 0: the modulation is felt from farther away as ρ grows.
  double reactivity_rho = 1.0;
  /// Added to the sum of radii in Γ: Γ = 1 is `safety_margin_m` from contact. ≥ 0.
  double safety_margin_m = 0.002;
  /// Shaft radius of the commanded instrument (a 5 mm instrument: 2.5 mm). ≥ 0.
  double tool_radius_m = 0.0025;
  TailEffect tail_effect = TailEffect::kOff;
  /// Bound on the output tip speed. > 0.
  double max_tip_speed_mps = 0.25;
  SafetyFilter safety_filter = SafetyFilter::kOn;
  /// κ in (0, 1]: the largest fraction of its remaining gap (to the Γ = 1 surface, less the buffer)
  /// that one step may close.
  double barrier_rate = 0.5;
  /// The gap inside which the filter pushes back out, absorbing the first-order prediction error
  /// of one step (obstacle curvature, rod rotation). ≥ 0, below the margin.
  double barrier_buffer_m = 1e-4;
  /// Time headway to moving obstacles: the buffer grows by this times the obstacle point's speed,
  /// so the tool keeps room to react to an instrument that turns towards it (a following distance).
  /// ≥ 0.
  double barrier_headway_s = 0.05;
  /// Tip speed along the escape direction when the status is kEmergency. > 0.
  double escape_speed_mps = 0.02;
  /// Smallest distance from the RCM at which a rod-point velocity is mapped back to the tip
  /// (the inverse of eq. (6) divides by it). > 0.
  double min_lever_m = 0.001;
  /// Obstacle capacity reserved by MakeOutput(); more obstacles in one step is kInvalidInput.
  std::size_t max_obstacles = 16;

  /// Throws trocar::ConfigError naming the first field out of range and its value (the modulator's
  /// constructor calls it).
  void Validate() const;
};

/// An obstacle of the DS layer: a capsule and how its points move.
struct DsObstacle {
  enum class Motion {
    kEndpoints,  ///< Rigid: the axis point at parameter t moves with (1−t) v_a + t v_b.
    kPivot,      ///< A laparoscopic instrument: axis.a is its (fixed) RCM, axis.b its tip moving with
                 ///< velocity_b; the closest point moves as eqs. (4)–(6) say for that rod.
  };
  Capsule capsule;
  Motion motion = Motion::kEndpoints;
  Vec3 velocity_a = Vec3::Zero();
  Vec3 velocity_b = Vec3::Zero();
};

/// One step's input (ruckig-style: state, target, environment).
struct DsInput {
  Vec3 rcm = Vec3::Zero();                   ///< Trocar point of the commanded tool, W.
  Vec3 tip = Vec3::Zero();                   ///< Its tip, W.
  Vec3 desired_tip_velocity = Vec3::Zero();  ///< ṗ from the spline, W.
  std::span<const DsObstacle> obstacles;     ///< Capsules; tissue enters as its closest point
                                             ///< (a zero-length, zero-radius capsule).
  double dt_s = 0.005;                       ///< Step (200 Hz).
  /// Optional reference shaping (its state is the caller's): the modulated, speed-limited velocity
  /// is passed through this jerk-limited filter before the barrier, so the reference's acceleration
  /// and jerk stay within the filter's bounds. The barrier and the escape are not bound by it (a
  /// safety override): whatever the step outputs other than the filter's own velocity is fed back to
  /// it (JerkLimitedFilter::Override: followed within its acceleration bound); an invalid input
  /// resets it to rest.
  JerkLimitedFilter* shaper = nullptr;
};

/// Per-obstacle quantities of eqs. (7)–(18), for diagnostics and for comparing implementations.
struct DsObstacleReport {
  double gamma = 0.0;   ///< Γ^k = (d / r)², r = r_tool + r_k + margin (DESIGN.md's eq. (10)).
  double weight = 0.0;  ///< w^k, eq. (9).
  double gap_m = 0.0;   ///< d − r: distance to the Γ = 1 surface.
  Vec3 tool_point = Vec3::Zero();      ///< p_a: the tool-axis point closest to the obstacle.
  double tool_point_distance_m = 0.0;  ///< ‖p_a − rcm‖.
  Vec3 obstacle_point = Vec3::Zero();  ///< p_c: the obstacle-axis point closest to the tool.
  Vec3 obstacle_point_velocity = Vec3::Zero();  ///< ṗ^{o,k}.
  /// E^k = [n, e1, e2], orthonormal; n is eq. (18)'s normal p_c − p_a, normalised.
  Mat3 E = Mat3::Identity();
  Vec3 D = Vec3::Ones();  ///< diag(D^k) of eq. (17): (λ_n, λ_e, λ_e); ones when not modulated.
  bool modulated = false;  ///< False when the tail-effect rule left this obstacle out.
};

/// One step's output. Create it with DsModulator::MakeOutput() so Update never allocates.
struct DsOutput {
  Vec3 tip_velocity = Vec3::Zero();      ///< The modulated tip velocity.
  Vec3 next_tip = Vec3::Zero();          ///< tip + dt · tip_velocity.
  Vec3 escape_direction = Vec3::Zero();  ///< Unit; set when the status is kEmergency.
  int closest_obstacle = -1;             ///< Index of the obstacle with the least Γ, −1 if none.
  Vec3 control_point = Vec3::Zero();     ///< p̄_c: rod point closest to the closest obstacle.
  Vec3 point_velocity = Vec3::Zero();    ///< ṗ_c, eq. (6).
  Vec3 obstacle_velocity = Vec3::Zero();             ///< ṗ_obs, eq. (8).
  Vec3 relative_velocity = Vec3::Zero();             ///< ṗ_rel, eq. (7).
  Vec3 modulated_relative_velocity = Vec3::Zero();   ///< ṗ*_c = M̄ ṗ_rel, eq. (11).
  Mat3 modulation = Mat3::Identity();                ///< M̄, eq. (13).
  bool filter_active = false;  ///< The barrier changed the modulated velocity this step.
  bool speed_limited = false;  ///< The tip speed was clipped to max_tip_speed_mps.
  bool shaping_overridden = false;  ///< A shaper was given and the output is not its velocity.
  std::vector<DsObstacleReport> obstacles;  ///< One per input obstacle, in input order.
};

/// Dynamical-System modulation of a rod through an RCM (paper §III, eqs. (4)–(18); Khansari-Zadeh
/// & Billard 2012; Sozzi et al. 2019).
///
/// One step: the desired tip velocity is moved to the rod point closest to the closest obstacle
/// (eqs. (4)–(6)), made relative to the obstacles' weighted velocity (eqs. (7)–(9)), modulated by
/// the product of the obstacles' matrices (eqs. (11), (13)–(18)), taken back to the robot frame
/// (eq. (12)) and to the tip. Γ uses DESIGN.md's capsule form (Γ = 1 on the margin surface).
///
/// Since both tangential eigenvalues of D^k are equal, M^k = E^k D^k (E^k)⁻¹ is the same for every
/// basis of the tangent plane: M^k = λ_e I + (λ_n − λ_e) n nᵀ. We build it in that form, which is
/// exactly eq. (14) with eq. (16)'s tangents wherever those span the plane, and stays defined where
/// eq. (16) degenerates (∂Γ/∂ξ₁ = 0).
///
/// The modulation is impenetrable in continuous time; at 200 Hz, moving obstacles and the rotation
/// of the rod make a first-order step overshoot by O(dt²). With SafetyFilter::kOn the step is then
/// corrected by a discrete barrier: for every obstacle j with gap h_j, the rate of change of h_j at
/// its own closest rod point must satisfy ḣ_j ≥ −κ (h_j − h_buffer − τ ‖ṗ^{o,j}‖) / dt, τ the
/// headway. The smallest change of the
/// tip velocity that meets all of them is found exactly (a 3-D QP with at most six relevant half
/// spaces, solved by enumerating active sets). The filter is inactive whenever the modulated
/// velocity already meets the barrier, which is nearly always.
///
/// Statuses: kOk; kEmergency when some Γ ≤ 1, when no velocity within the speed limit meets the
/// barrier, or when the filter's velocity is clipped by it (tip_velocity then moves along
/// escape_direction at escape_speed_mps: away from the most critical obstacle at its closest rod
/// point, or out along the tool axis when that point is at the RCM); kInvalidInput when the tip is
/// at the RCM, an input is not finite, or there are more obstacles than the output can hold (zero
/// velocity then). Never NaN, never throws, no allocation. Not thread-safe: one instance per thread.
class DsModulator {
 public:
  /// Validates the parameters (throws trocar::ConfigError naming the bad one and its value).
  explicit DsModulator(const DsParams& params);

  /// An output with room for params().max_obstacles reports.
  [[nodiscard]] DsOutput MakeOutput() const;

  [[nodiscard]] Status Update(const DsInput& input, DsOutput* output) const noexcept;

  [[nodiscard]] const DsParams& params() const { return params_; }
  /// Lowers (or restores) the bound on the modulated velocity for the steps that follow, within
  /// (0, params().max_tip_speed_mps]: a phase's limit (the task's contact speed in Push, Hold and
  /// Release). The safety filter and the escape are not bound by it (only by max_tip_speed_mps):
  /// an obstacle closing faster than the phase's limit is still given way to. Not thread-safe, no
  /// allocation.
  void SetSpeedLimit(double max_tip_speed_mps) noexcept {
    if (max_tip_speed_mps > 0.0) limit_mps_ = std::min(max_tip_speed_mps, params_.max_tip_speed_mps);
  }
  [[nodiscard]] double speed_limit() const noexcept { return limit_mps_; }

 private:
  [[nodiscard]] Status Modulate(const DsInput& input, DsOutput* output) const noexcept;

  DsParams params_;
  double limit_mps_ = 0.0;  // the current output speed bound (set from params_ at construction)
};

}  // namespace trocar::planning
