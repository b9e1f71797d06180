#pragma once

#include <cstddef>
#include <optional>
#include <span>
#include <vector>

#include "trocar/common/segment.hpp"
#include "trocar/common/status.hpp"
#include "trocar/common/types.hpp"
#include "trocar/planning/hermite.hpp"

namespace trocar::mapping {
class DepthMap;
}

namespace trocar::planning {

/// The goal of a trajectory: a point and how to arrive there.
struct TrajectoryGoal {
  Vec3 position_W = Vec3::Zero();
  /// Unit arrival direction. On a surface it is the inward normal (−n, n the outward surface
  /// normal); in free space, any given direction.
  Vec3 arrival_direction_W = -Vec3::UnitZ();
  /// On a surface the initial cubic also has zero second derivative at the goal (paper §II-A).
  bool on_surface = true;
};

/// The initial C¹ cubic of paper §II-A, p(τ) for τ ∈ [0, 1], from the tip to the goal.
/// Surface goal: p(0) = tip, p(1) = goal, p'(1) = L·a, p''(1) = 0 (L = ‖goal − tip‖, a the arrival
/// direction): four conditions fix the cubic. Free-space goal: the Hermite cubic with p'(0) =
/// L·g0 (the current direction of motion, `start_direction`) and p'(1) = L·a.
class InitialCubic {
 public:
  InitialCubic(const Vec3& tip_W, const TrajectoryGoal& goal, const Vec3& start_direction_W);
  [[nodiscard]] Vec3 Position(double tau) const;
  [[nodiscard]] Vec3 Derivative(double tau) const;
  [[nodiscard]] Vec3 SecondDerivative(double tau) const;
  /// Points equally spaced in arc length (accurate to 1e-6 of the length): the first at the tip,
  /// the last at the goal; their number is ⌈length / spacing⌉ + 1, at least 3.
  [[nodiscard]] std::vector<Vec3> EquallySpaced(double spacing_m) const;
  /// The same into caller-owned buffers (`arc` holds the arc-length table): returns the number of
  /// points, and writes them to *out only when it is at most max_points (no allocation when the
  /// buffers' capacities suffice).
  std::size_t EquallySpacedInto(double spacing_m, std::vector<double>* arc, std::vector<Vec3>* out,
                                std::size_t max_points) const;
  [[nodiscard]] double Length() const;

 private:
  Vec3 c_[4];
};

/// Parameters of the Dynamic Trajectory Reconfiguration (paper §II-A). Lengths m, times s.
struct DtrParams {
  double cp_spacing_m = 0.01;         ///< Arc length between initial CPs. > 0.
  double tool_radius_m = 0.0025;      ///< Commanded instrument. ≥ 0.
  double safety_margin_m = 0.002;     ///< Clearance kept beyond the sum of radii. ≥ 0.
  double influence_m = 0.015;         ///< Repulsion acts within this surface gap. > 0.
  double k_repulsion = 2e-4;          ///< Repulsion gain: F = k (1/g_eff − 1/influence) / g_eff² [N·m²·…]
  double k_origin = 40.0;             ///< Attraction to the original position [1/s²]. ≥ 0.
  double k_neighbour = 10.0;          ///< Attraction to the farther neighbour [1/s²]. ≥ 0.
  double k_rcm = 2.0;                 ///< Pull towards the RCM when in collision [m/s²]. ≥ 0.
  double damping = 15.0;              ///< Velocity damping [1/s]. ≥ 0.
  double max_cp_speed_mps = 0.1;      ///< Bound on every CP's speed. > 0.
  double max_force = 50.0;            ///< Bound on every CP's acceleration [m/s²]. > 0.
  int window_half_rows = 1;           ///< DM^k window: (2h + 1) rows ...
  int window_half_cols = 1;           ///< ... × (2h + 1) columns.
  double emergency_horizon_s = 0.3;   ///< A predicted collision sooner than this: kEmergency.
  std::size_t max_cps = 64;           ///< Capacity reserved at construction.
  std::size_t max_obstacles = 16;     ///< Capacity reserved at construction.

  /// Throws trocar::ConfigError naming the first field out of range and its value (the planner's
  /// constructor calls it).
  void Validate() const;
};

/// An obstacle of the global planner: a capsule and the velocities of its end points.
struct DtrObstacle {
  Capsule capsule;
  Vec3 velocity_a = Vec3::Zero();
  Vec3 velocity_b = Vec3::Zero();
};

/// CR_ijk of paper §II-B for one obstacle j and CP k of the commanded tool i.
struct CollisionRisk {
  double distance_m = 0.0;          ///< Surface gap, tool at CP k (rod RCM → CP_k) vs obstacle j.
  Vec3 vector_W = Vec3::Zero();     ///< Minimum distance vector, tool surface → obstacle surface.
  Vec3 direction_W = Vec3::UnitX(); ///< Its unit direction (defined even at contact).
  double rate_mps = 0.0;            ///< d(distance)/dt from the previous evaluation (0 at first).
  double time_to_collision_s = INFINITY;  ///< distance / −rate when closing, else +inf.
};

/// The global planner's state machine-facing outcome of one step.
struct DtrStepReport {
  Status status = Status::kOk;
  int blocked_cp = -1;          ///< With kNoSolution: the CP whose whole DM^k window is blocked.
  double min_clearance_m = INFINITY;  ///< Least surface gap over CPs and obstacles.
  double min_time_to_collision_s = INFINITY;
};

/// Dynamic Trajectory Reconfiguration (paper §II-A) with the collision-risk estimator (§II-B).
///
/// Every CP (but the first, the current tip, and the last, the goal) is a unit mass moved each
/// step by: repulsion from each obstacle along the minimum distance vector of the tool rod at
/// that CP, projected onto the plane perpendicular to the trajectory's gradient there; attraction
/// to its original position when no repulsion acts; attraction to the farther of its two direct
/// neighbours; and a pull towards the RCM when the depth map says the CP is in collision. The
/// coherence force acts on displacements from the original CPs (a CP follows the neighbour that
/// moved most), so an undisturbed chain rests exactly on its original positions; repulsion is
/// k (1/g − 1/influence) / g² in the gap g beyond the margin (Khatib's potential), bounded below
/// g = 0.1 mm.
/// Integration: semi-implicit Euler, v ← (1 − c dt) v + dt F, x ← x + dt v, with accelerations
/// clipped to max_force and speeds to max_cp_speed_mps. On the linear part ẍ = −K x − c ẋ
/// (K = k_origin + k_neighbour) its step matrix has determinant 1 − c dt and trace
/// 2 − c dt − K dt², so by Jury's test it is stable iff c dt < 2 and K dt² < 4 − 2 c dt: at the
/// defaults (K = 50 s⁻², c = 15 s⁻¹) for dt up to 0.11 s, eleven times the 100 Hz step. The
/// repulsion's stiffness is bounded by the force clip.
/// No allocation after construction; deterministic (bit-identical for identical inputs).
class DtrPlanner {
 public:
  explicit DtrPlanner(const DtrParams& params);

  /// Starts a trajectory: the initial cubic, its CPs (originals and current), zero CP velocities.
  /// Allocation-free (a task plans each phase from its control thread).
  /// Returns kInvalidInput (and keeps the previous plan) if the tip equals the goal, or the cubic
  /// needs more CPs than max_cps.
  [[nodiscard]] Status Plan(const Vec3& rcm_W, const Vec3& tip_W, const Vec3& start_direction_W,
                            const TrajectoryGoal& goal);

  /// One reconfiguration step of dt (100 Hz): CP_0 follows the current tip; the obstacles and the
  /// optional depth map (of this tool's RCM) act on the others. Also evaluates the collision
  /// risk CR for every CP and obstacle.
  [[nodiscard]] DtrStepReport Step(const Vec3& tip_W, std::span<const DtrObstacle> obstacles,
                                   const mapping::DepthMap* depth_map, double dt_s) noexcept;

  /// The collision risk CR_ijk for the current CPs (the 20 Hz estimator, §II-B); Step calls it.
  /// Rates are finite differences against the previous evaluation (dt apart). Fills *report's
  /// clearance and time-to-collision.
  void UpdateCollisionRisk(std::span<const DtrObstacle> obstacles, double dt_s,
                           DtrStepReport* report) noexcept;

  /// The spline of eqs. (1)–(3) through the current CPs, CP_i reached at t0 + i·knot_interval:
  /// interior velocities α (CP_{i+1} − CP_{i−1}), first g0 (current velocity), last g_n (the
  /// goal's arrival velocity). Segments are written into *segments (reserved by the caller).
  void Spline(double t0_s, double knot_interval_s, double alpha_per_s, const Vec3& g0,
              const Vec3& gn, std::vector<HermiteSegment>* segments) const;

  [[nodiscard]] const std::vector<Vec3>& cps() const { return cps_; }
  [[nodiscard]] const std::vector<Vec3>& original_cps() const { return original_; }
  /// CR[k * num_obstacles + j] of the last step.
  [[nodiscard]] const std::vector<CollisionRisk>& collision_risk() const { return risk_; }
  /// The unit trajectory gradient at CP k (the chain's direction there).
  [[nodiscard]] Vec3 Gradient(std::size_t k) const;
  /// The repulsion acting on CP k in the last step (for tests: it has no component along the
  /// gradient).
  [[nodiscard]] const std::vector<Vec3>& last_repulsion() const { return repulsion_; }

 private:
  DtrParams params_;
  Vec3 rcm_ = Vec3::Zero();
  TrajectoryGoal goal_;
  std::vector<Vec3> cps_, original_, velocity_, repulsion_, force_, scratch_;
  std::vector<double> arc_;
  std::vector<CollisionRisk> risk_;
  std::vector<float> window_;
  std::size_t num_obstacles_ = 0;
  bool have_risk_ = false;
};

}  // namespace trocar::planning
