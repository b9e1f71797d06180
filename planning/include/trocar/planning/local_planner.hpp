#pragma once

#include <cmath>
#include <cstdint>
#include <optional>
#include <span>

#include "trocar/common/status.hpp"
#include "trocar/planning/ds_modulation.hpp"
#include "trocar/planning/hermite.hpp"

namespace trocar::planning {

/// The next control point the local planner steers to, with the spline's velocity there.
struct ControlPointTarget {
  double time_s = 0.0;  ///< When the spline reaches it.
  Vec3 position = Vec3::Zero();
  Vec3 velocity = Vec3::Zero();  ///< Zero for the goal.
};

struct LocalPlannerParams {
  DsParams ds;
  /// Shortest duration of a rebuilt segment: once the control point's time is (nearly) reached,
  /// the segment still ends this far in the future, so a tip that was held up by an obstacle
  /// approaches at bounded speed instead of an ever-steeper one. > 0.
  double min_segment_duration_s = 0.5;
  /// The reference's acceleration and jerk bounds (DsInput::shaper: applied to the modulated
  /// velocity before the barrier, which may override them to stay safe). Unset: no shaping.
  std::optional<JerkLimits> jerk_limits;
  /// Retract-pivot-insert when the modulation rests short of its control point (an obstacle
  /// between the rod and its target: a rod through a fixed RCM cannot slide round it, and the DS
  /// flow has an equilibrium there). Once the control point's time has passed and the tip has not
  /// come `stall_progress_m` closer to it for `stall_s` while farther than `stall_distance_m`,
  /// the tip withdraws along its own shaft (always free: the rod only shortens) to an insertion l,
  /// pivots at that insertion to the control point's direction and inserts along it, at
  /// `retract_speed_mps`: l the deepest (tried every 5 mm down to `min_insertion_m`) for which the
  /// pivot and the insertion keep `path_clearance_m` outside every obstacle's Γ = 1 surface (rods
  /// sampled every 1 mm along them).
  /// The insertion runs along the target's own rod, clear when the target is admissible; a short
  /// rod pivots clear of everything but what lies within l of the RCM. No such l: it stays (the
  /// caller's progress guard decides). A stall on the way in starts it again. Off unless set.
  struct RetractEscape {
    double stall_s = 0.5;
    double stall_progress_m = 0.001;
    double stall_distance_m = 0.002;
    double min_insertion_m = 0.02;
    double retract_speed_mps = 0.05;
    /// The manoeuvre's paths keep this much beyond the Γ = 1 surface (the modulation slows and
    /// deflects the tip near Γ = 1, and would stall it on a path that only just clears).
    double path_clearance_m = 0.003;
  };
  std::optional<RetractEscape> retract_escape;
};

/// The local planner of paper §III at its 200 Hz rate: the desired tip velocity from the current
/// C¹ segment, DS modulation (DsModulator), the next position, and the segment rebuilt from that
/// position to the next control point (§III, last paragraph).
///
/// The rebuilt segment starts with the *nominal* velocity (the previous segment's velocity at the
/// new time), not with the modulated one: modulating an already modulated velocity would compound
/// the tangential gain λ_e at every step, whereas Khansari-Zadeh & Billard modulate the nominal
/// flow afresh at each state. The segment is therefore C¹ in time, and its position follows the
/// modulated motion. Not thread-safe; allocation-free after construction.
class LocalPlanner {
 public:
  explicit LocalPlanner(const LocalPlannerParams& params);

  /// Starts from tip position and nominal velocity at time t towards `target`.
  void Reset(double t_s, const Vec3& tip, const Vec3& nominal_velocity,
             const ControlPointTarget& target) noexcept;

  /// Replaces the target (the DTR moved the control point), keeping the current state. Ends a
  /// retract-pivot-insert manoeuvre.
  void SetTarget(const ControlPointTarget& target) noexcept;

  /// One step at time t (the time of the last Reset or Step): modulates, integrates to t + dt,
  /// rebuilds the segment. `out` must come from MakeOutput(). The returned status is the DS step's;
  /// the state advances in every case (on kEmergency along the escape direction) except kInvalidInput.
  [[nodiscard]] Status Step(const Vec3& rcm, std::span<const DsObstacle> obstacles, double dt_s,
                            DsOutput* out) noexcept;

  /// In contact (pushing tissue, where the tissue is no obstacle) the tip may not go deeper than
  /// `max_depth_m` below the surface point along the outward normal, whatever the modulation asks
  /// (an evasion from an instrument must not push the tissue further): after each step the tip is
  /// projected back onto that plane. The push depth is a limit, not only a goal.
  void SetDepthLimit(const Vec3& surface_point, const Vec3& outward_normal, double max_depth_m) noexcept;
  void ClearDepthLimit() noexcept { depth_limit_ = false; }

  /// The reference is at rest (its holder kept it still): the shaper starts from zero velocity and
  /// acceleration at the next Step.
  void Stop() noexcept {
    if (shaper_) shaper_->Reset(Vec3::Zero());
  }
  /// The shaper's state (null without jerk limits).
  [[nodiscard]] const JerkLimitedFilter* shaper() const noexcept { return shaper_ ? &*shaper_ : nullptr; }

  /// The DS layer's output speed bound from now on (DsModulator::SetSpeedLimit).
  void SetSpeedLimit(double max_tip_speed_mps) noexcept { ds_.SetSpeedLimit(max_tip_speed_mps); }
  [[nodiscard]] DsOutput MakeOutput() const { return ds_.MakeOutput(); }
  [[nodiscard]] double time_s() const { return t_; }
  [[nodiscard]] const Vec3& tip() const { return tip_; }
  [[nodiscard]] const HermiteSegment& segment() const { return segment_; }
  [[nodiscard]] const ControlPointTarget& target() const { return target_; }
  /// Retract-pivot-insert manoeuvres started since construction (RetractEscape).
  [[nodiscard]] long retractions() const { return retractions_; }

 private:
  enum class Escape : std::uint8_t { kNone, kRetracting, kPivoting, kInserting };
  void Rebuild(const Vec3& nominal_velocity) noexcept;
  /// The stall check starts afresh from now (a new target or waypoint).
  void RestartProgress() noexcept {
    best_distance_m_ = INFINITY;
    best_at_s_ = t_;
  }
  /// The stall check and the manoeuvre's phases (RetractEscape), after a step.
  void Unstall(const Vec3& rcm, std::span<const DsObstacle> obstacles) noexcept;
  /// Whether every rod (rcm → a point of the straight path from `from` to `to`, every 1 mm) keeps
  /// `clearance_m` outside every obstacle's Γ = 1 surface.
  bool StraightPathClear(const Vec3& rcm, const Vec3& from, const Vec3& to, std::span<const DsObstacle> obstacles,
                         double clearance_m) const noexcept;

  LocalPlannerParams params_;
  DsModulator ds_;
  std::optional<JerkLimitedFilter> shaper_;
  double t_ = 0.0;
  Vec3 tip_ = Vec3::Zero();
  ControlPointTarget target_;
  HermiteSegment segment_;
  bool depth_limit_ = false;
  Vec3 limit_point_ = Vec3::Zero(), limit_normal_ = Vec3::UnitZ();
  double limit_depth_m_ = 0.0;
  // RetractEscape's state: the best distance to the control point and when it was reached; the
  // manoeuvre's phase and the control point it resumes towards.
  double best_distance_m_ = INFINITY, best_at_s_ = 0.0;
  Escape escape_ = Escape::kNone;
  ControlPointTarget resume_;
  Vec3 pivot_to_ = Vec3::Zero();
  long retractions_ = 0;
};

}  // namespace trocar::planning
