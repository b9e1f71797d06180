#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <vector>

#include "trocar/control/arm.hpp"
#include "trocar/control/task_fsm.hpp"
#include "trocar/control/world.hpp"
#include "trocar/mapping/depth_map.hpp"
#include "trocar/planning/dtr.hpp"
#include "trocar/planning/local_planner.hpp"

namespace trocar::control {

/// The bladder-pushing task (paper §IV-B) in W: approach a pose `approach_standoff_m` above the
/// goal along its outward normal, push straight to `push_depth_m` below the goal surface, hold,
/// release straight back to the approach pose, depart to the safe pose. Lengths m, times s.
struct TaskControllerParams {
  Vec3 goal_W = Vec3::Zero();
  Vec3 goal_normal_W = Vec3::UnitZ();  ///< Outward surface normal at the goal (normalised here).
  double push_depth_m = 0.008;
  Vec3 safe_W = Vec3::Zero();
  double appro_s = 6.0, push_s = 2.0, release_s = 2.0, depart_s = 6.0;
  /// Appro ends this far above the goal along the normal (out of contact; Push closes it). The
  /// rod keeps `approach_standoff_m − tool radius` from the goal's surface there. > tool radius.
  double approach_standoff_m = 0.012;
  /// The approach pose must be admissible for the local planner: at it, the whole rod beyond the
  /// cannula keeps this surface gap from the perceived tissue (Γ > 1 with the margins, and the
  /// slack the standoff keeps at the tip; the rod is slanted, so its tissue gap can be smaller than
  /// the tip's). Where it does not, the pose backs off along the normal in 1 mm steps up to
  /// max_approach_standoff_m; none admissible: No-solution naming the tissue that blocks it. ≥ 0.
  double approach_rod_gap_m = 0.009;
  /// Speed limits of the reference [m/s] (the DS layer's output bound, DsModulator::SetSpeedLimit):
  /// free space, and contact (Push, Hold, Release); in Appro and Depart the contact speed holds
  /// within near_tissue_m / 2 of the rod's tissue gap, and beyond it the limit is the speed from
  /// which the tool brakes to the contact speed at approach_decel_mps2 by then:
  /// v = min(free, √(v_contact² + 2 a (gap − near_tissue_m / 2))) (a braking curve: the limit
  /// falls no faster along the path than the reference can follow at that deceleration).
  /// 0 < contact ≤ free ≤ local.ds.max_tip_speed_mps; approach_decel_mps2 > 0 (with jerk-limited
  /// shaping, below its acceleration bound: half of it leaves the jerk ramps their time).
  double free_speed_mps = 0.25;
  double contact_speed_mps = 0.02;
  double near_tissue_m = 0.01;
  double approach_decel_mps2 = 0.5;
  double max_approach_standoff_m = 0.03;
  /// The tool's roll about its shaft in every set-point [rad], from the RCM frame's x axis
  /// (DESIGN.md); unset: the measured roll is held.
  std::optional<double> roll_rad;
  /// A motion is done when the measured tip is within this of its goal and slower than
  /// settle_speed_mps. > 0.
  double goal_tolerance_m = 0.0005;
  double settle_speed_mps = 0.003;
  /// Z-emergency: the tip retracts along the tool axis at this speed until it is
  /// retract_distance_m from the RCM (inside the cannula, out of the workspace).
  double retract_speed_mps = 0.03;
  double retract_distance_m = 0.02;
  /// A yield (TaskFsmParams::yield_gap_m) withdraws along the shaft out of the tissue to the
  /// approach pose's height, and at least this far: a Release that yields at that height already
  /// used to stay where it was while the instrument drifted in (a generated scene: true gap
  /// −1.9 mm, the DS barrier alone kicking the tool away frame after frame). 2 cm: the distal
  /// part of the rod where instruments meet at the work site (wrist and jaws, about 2 cm;
  /// SegmentationParams::tip_extension_m); never nearer the RCM than retract_distance_m. ≥ 0.
  double yield_withdraw_m = 0.02;
  /// Wait rather than go round (Appro, Depart): while the reconfigured DTR plan ahead of the tool
  /// (the rods RCM → CP_i of the control points still to come) still passes through an
  /// instrument's capsule, the DTR has not found a way round it yet and the way round an
  /// instrument lying across the path goes beyond its tip, centimetres off the path (the lever of
  /// a rod through a fixed RCM). The tool then stops (braking in `plan_hold_stop_s` to where it
  /// stops at a constant deceleration), the plan's clock stands still, and the DS layer keeps
  /// evading; the wait ends when the plan ahead is clear (it continues), when a fresh plan from
  /// where the tool is is clear (it replaces the reconfigured one: the instrument has moved away),
  /// or after TaskFsmParams::max_yield_s in the phase, the FSM's bound on waiting for an instrument
  /// (the reconfigured plan then goes round). The FSM counts the wait as waiting for an
  /// instrument (FsmInputs::plan_waits_for_instrument), not as a stall.
  bool wait_for_instruments = true;
  double plan_hold_stop_s = 0.25;
  planning::DtrParams dtr;
  planning::LocalPlannerParams local;
  TaskFsmParams fsm;
  /// The 20 Hz depth map of the commanded tool (rcm, axis and r_tool are set by the controller:
  /// the arm's RCM, the direction to the goal, the DS tool radius).
  mapping::DepthMapSpec map;
  /// Tissue points farther than this from the rod are not DS obstacles. > 0.
  double tissue_influence_m = 0.05;
  /// The first rcm_exclusion_m of the rod from the RCM lies in the cannula through the abdominal
  /// wall: tissue is measured from the rest of the rod (the port itself is not an obstacle). ≥ 0.
  double rcm_exclusion_m = 0.015;
  /// Capacity of the recorded trajectories (samples at 200 Hz). The controller stops recording
  /// (never allocates) beyond it.
  std::size_t max_samples = 200 * 120;
};

/// The reference's speed limit in Appro and Depart at a rod-to-tissue gap (TaskControllerParams:
/// the contact speed within near_tissue_m / 2, a braking curve beyond, the free speed at most;
/// an infinite gap gives the free speed).
[[nodiscard]] double ApproachSpeedLimit(double tissue_gap_m, const TaskControllerParams& params) noexcept;

/// One 200 Hz sample of the planned (reference) tip, and the arm's measured tip at 20 Hz.
struct TrajectorySample {
  double t_s = 0.0;
  Vec3 tip_W = Vec3::Zero();
  TaskState state = TaskState::kIdle;
  Status status = Status::kOk;
};

/// The planner threads of paper §IV-C around one commanded RCM tool and its arm:
///  - StepMaps (20 Hz): collision risk inputs and the depth map DM of the tool's RCM from the
///    newest world snapshot;
///  - StepGlobal (100 Hz): the FSM's guards, then in Appro and Depart one DTR step
///    (reconfigured CPs, the spline of eqs. (1)–(3)) and the next control point for the local
///    planner;
///  - StepLocal (200 Hz): DS modulation of the spline's velocity (eqs. (4)–(18)), the next tip
///    reference; straight segments in Push and Release, the hold point in Hold, the retraction
///    along the tool axis in Z-emergency, standstill in No-solution;
///  - StepArm (20 Hz): servo_cp of the newest reference, measured_cp recorded.
/// The loops share state through short critical sections (copies of a few vectors); none waits on
/// another's computation. No allocation and no exceptions after construction: every input problem
/// ends in a status and, through the FSM, in a defined state.
class TaskController {
 public:
  /// Throws trocar::ConfigError naming the parameter for an invalid one.
  TaskController(const TaskControllerParams& params, ArmPort* arm, const WorldMailbox* world);

  /// Requests the start of the task (Idle → Appro at the next StepGlobal).
  void Start() noexcept { start_.store(true, std::memory_order_release); }
  /// Aborts the task (an operator's cancel): at the next StepGlobal the FSM ends in No-solution
  /// with reason "aborted" and from the next StepArm on the arm is sent only the pose it was
  /// measured at (the hold pose). No effect once the task is over (Depart reached, or a safety
  /// state: Z-emergency keeps retracting).
  void Abort() noexcept { abort_.store(true, std::memory_order_release); }

  void StepMaps(double t_s) noexcept;
  void StepGlobal(double t_s) noexcept;
  void StepLocal(double t_s) noexcept;
  void StepArm(double t_s) noexcept;

  /// Thread-safe reads.
  [[nodiscard]] TaskState state() const noexcept;
  [[nodiscard]] bool completed() const noexcept;
  /// True once the task is over: completed, or in a safety state.
  [[nodiscard]] bool finished() const noexcept;
  /// The FSM (read it when the loops are stopped).
  [[nodiscard]] const TaskFsm& fsm() const noexcept { return fsm_; }
  [[nodiscard]] const std::vector<TrajectorySample>& planned() const noexcept { return planned_; }
  [[nodiscard]] const std::vector<TrajectorySample>& executed() const noexcept { return executed_; }
  /// The newest depth map (null before the first world snapshot).
  [[nodiscard]] std::shared_ptr<const mapping::DepthMap> depth_map() const;
  /// The DTR's current and original CPs, copied (for reports; allocates). Read it when the loops
  /// are stopped (the DTR is StepGlobal's own).
  void ControlPoints(std::vector<Vec3>* cps, std::vector<Vec3>* original) const;
  /// What the tip is planned to do now, for display while the loops run (thread-safe; fills the
  /// caller's vectors, so it allocates there, never in the loops).
  struct PlanView {
    TaskState state = TaskState::kIdle;
    /// The global plan of the phase: the DTR's control points in Appro and Depart (reconfigured
    /// as they run, from the reference tip, which CP_0 follows, to the goal), the straight segment's two
    /// ends in Push and Release and while yielding in contact; empty while the tip holds still or
    /// retracts.
    std::vector<Vec3> path_W;
    Vec3 approach_W = Vec3::Zero(), push_W = Vec3::Zero(), safe_W = Vec3::Zero();  ///< the phase goals
    Vec3 reference_tip_W = Vec3::Zero();  ///< the newest 200 Hz reference
  };
  void CurrentPlan(PlanView* view) const;
  /// The phase goals: approach pose (backed off along the normal if the configured one is not
  /// admissible; final once Appro has started), push point, safe pose.
  [[nodiscard]] Vec3 approach_W() const noexcept { return approach_W_; }
  [[nodiscard]] Vec3 push_W() const noexcept { return push_W_; }
  [[nodiscard]] const TaskControllerParams& params() const noexcept { return params_; }
  /// Goal error at the end of each finished motion phase (Appro, Push, Release, Depart): the
  /// measured tip's distance from the phase goal when the FSM left the phase; NaN if not reached.
  [[nodiscard]] double phase_goal_error_m(TaskState s) const noexcept;

 private:
  enum class Mode : std::uint8_t { kStill, kSpline, kStraight, kRetract };
  /// What StepGlobal tells StepLocal (under mu_).
  struct Command {
    std::uint64_t phase = 0;  ///< Incremented at every phase change: StepLocal resets.
    TaskState state = TaskState::kIdle;
    Mode mode = Mode::kStill;
    planning::ControlPointTarget target;
    bool tissue_is_obstacle = true;
    bool yielding = false;  ///< Withdrawn along the shaft for an instrument (TaskFsm::yielding).
  };
  /// What StepLocal tells StepGlobal and StepArm (under mu_).
  struct Reference {
    Vec3 tip_W = Vec3::Zero();
    Status status = Status::kOk;
    std::uint64_t phase = 0;
    bool critical_is_tissue = false;  ///< The DS step's most critical obstacle
    double critical_gap_m = INFINITY;
  };

  void EnterPhase(TaskState s, double t_s, const Vec3& tip_ref) noexcept;
  void UpdateGlobalPlan(double t_s, const Vec3& tip_ref) noexcept;
  void GatherObstacles(const WorldSnapshot& w, double t_s) noexcept;
  /// Backs the approach pose off along the normal until the rod there keeps approach_rod_gap_m from
  /// the perceived tissue; false (why says what blocks it, the pose left as it was) when no standoff
  /// up to the bound does.
  /// The search starts at `from_standoff_m` (at least approach_standoff_m).
  bool AdmitApproach(const WorldSnapshot& w, double from_standoff_m, Reachability* why) noexcept;
  /// Whether the rod through the RCM to `tip` (outside the cannula, the tool's radius) keeps
  /// approach_rod_gap_m from the tissue of `w` (which it has); `nearest` gets the nearest tissue
  /// within 1 cm more. Requires the tip farther than rcm_exclusion_m from the RCM.
  bool RodKeepsApproachGap(const WorldSnapshot& w, const Vec3& tip,
                           std::optional<mapping::TissueDistance>* nearest) const noexcept;
  /// The least surface gap between the rods RCM → CP_i, i ≥ from, of `plan` and its n_obs
  /// obstacles, from the plan's last collision-risk evaluation (DtrPlanner::collision_risk).
  static double PlanClearance(const planning::DtrPlanner& plan, std::size_t from, std::size_t n_obs) noexcept;
  /// TaskControllerParams::wait_for_instruments, once per DTR step before the control point is
  /// chosen: starts, keeps (the plan's clock stands still) or ends the wait; may re-plan.
  void WaitForInstruments(double t_s, const Vec3& tip_ref, std::size_t k, std::size_t n_obs) noexcept;
  /// The goal of a state's motion (`tip_ref` for the states that hold still).
  Vec3 PhaseGoal(TaskState s, const Vec3& tip_ref) const noexcept;

  TaskControllerParams params_;
  ArmPort* arm_;
  const WorldMailbox* world_;
  Vec3 rcm_W_, normal_W_, approach_W_, push_W_;
  double standoff_m_ = 0.0;  // the approach pose's standoff (StepGlobal's own)
  std::atomic<bool> start_{false};
  std::atomic<bool> abort_{false};
  std::atomic<bool> aborted_{false};  // the FSM took the abort (StepArm then holds)
  std::atomic<bool> hold_sent_{false};  // the hold pose went to the arm: an aborted task is over

  // StepGlobal's own.
  TaskFsm fsm_;
  planning::DtrPlanner dtr_;
  bool dtr_active_ = false;
  double plan_t0_s_ = 0.0, plan_duration_s_ = 1.0;
  std::vector<planning::HermiteSegment> segments_;
  std::vector<planning::DtrObstacle> dtr_obstacles_;
  planning::DtrStepReport dtr_report_;
  planning::DtrPlanner probe_;  // a fresh plan from where the tool waits (its clearance only)
  planning::TrajectoryGoal plan_goal_;  // the phase's DTR goal
  bool plan_held_ = false;      // the plan's clock stands still: the tool waits for an instrument
  double plan_held_s_ = 0.0;    // how long it waited in this phase
  Vec3 hold_point_W_ = Vec3::Zero(), last_tip_ref_W_ = Vec3::Zero();
  double hold_until_s_ = 0.0;
  TaskState last_state_ = TaskState::kIdle;
  std::array<double, kNumTaskStates> phase_error_{};

  // StepLocal's own.
  planning::LocalPlanner local_;
  planning::DsOutput ds_out_;
  std::vector<planning::DsObstacle> ds_obstacles_;
  std::uint64_t local_phase_ = 0;
  Vec3 local_tip_ = Vec3::Zero();
  std::size_t shared_count_at_step_ = 0;

  // Shared, under mu_ (short copies only).
  mutable PiMutex mu_;
  Command command_;
  Reference reference_;
  std::shared_ptr<const mapping::DepthMap> map_;
  std::shared_ptr<const mapping::DepthMap> previous_map_;  // kept alive one more map period
  Vec3 measured_tip_ = Vec3::Zero();
  Mat3 measured_R_ = Mat3::Identity();  // the measured tip orientation (its roll is held)
  bool commanding_ = false;             // (the arm thread's own) the task started: set-points flow
  bool holding_ = false;                // (the arm thread's own) aborted: the hold pose only
  Pose3 hold_pose_ = Pose3::Identity(); // (the arm thread's own) the measured pose at the abort
  double measured_speed_ = 0.0;
  double measured_stamp_s_ = -1.0;
  bool arm_fault_ = false;
  bool completed_flag_ = false;
  std::uint64_t command_phase_seen_ = 0;  // the phase whose local status the FSM may act on
  std::vector<planning::DtrObstacle> shared_obstacles_;  // instruments, from StepMaps
  std::size_t shared_obstacle_count_ = 0;
  std::vector<planning::DsObstacle> shared_ds_;          // instruments as DS obstacles
  std::size_t shared_ds_count_ = 0;
  std::uint64_t maps_version_ = 0;
  double world_stamp_s_ = -1.0;
  std::vector<Vec3> shared_path_;  // the plan for display (CurrentPlan), capacity dtr.max_cps
  std::size_t shared_path_count_ = 0;
  Vec3 shared_approach_W_ = Vec3::Zero();

  std::vector<TrajectorySample> planned_, executed_;
};

}  // namespace trocar::control
