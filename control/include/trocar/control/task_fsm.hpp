#pragma once

#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "trocar/common/status.hpp"

/// The task state machine of the bladder-pushing phase (paper §IV-B, Fig. 4).
namespace trocar::control {

enum class TaskState : std::uint8_t {
  kIdle,        ///< Waiting for the start of the manipulation.
  kAppro,       ///< Approach along a smooth trajectory, arriving along the surface normal.
  kPush,        ///< Straight push into the surface to the pre-defined depth.
  kHold,        ///< Keep pushing for the hold time.
  kRelease,     ///< Straight back out (antagonist of Push).
  kDepart,      ///< Smooth trajectory to the safe pose (antagonist of Appro).
  kZEmergency,  ///< Safety state: retract along the tool axis out of the workspace, alert.
  kNoSolution,  ///< Safety state: stop, report, wait for an external solution.
};
inline constexpr int kNumTaskStates = 8;

[[nodiscard]] std::string_view ToString(TaskState s) noexcept;
[[nodiscard]] constexpr bool IsSafetyState(TaskState s) noexcept {
  return s == TaskState::kZEmergency || s == TaskState::kNoSolution;
}
/// The states in contact with the tissue (the task's goal): tissue is no obstacle there.
[[nodiscard]] constexpr bool IsContactState(TaskState s) noexcept {
  return s == TaskState::kPush || s == TaskState::kHold || s == TaskState::kRelease;
}

/// The phases that move the tool to a goal (the progress guard watches them).
[[nodiscard]] constexpr bool IsMotionState(TaskState s) noexcept {
  return s == TaskState::kAppro || s == TaskState::kPush || s == TaskState::kRelease || s == TaskState::kDepart;
}

/// The ground truth's accounting of tissue contact (the demo's and the simulated endoscope's): a
/// frame belongs to the task's contact while the FSM is in a contact phase and, after a safety
/// state interrupts one, until the tool has cleared the tissue (its true gap positive again) — the
/// retraction from contact is part of the contact, not a penetration outside it. Feed the frames
/// in order; returns whether this one counts as contact.
class ContactEpisode {
 public:
  bool Update(TaskState s, double tissue_gap_m) noexcept {
    if (IsContactState(s)) return active_ = true;
    if (active_ && IsSafetyState(s) && !(tissue_gap_m > 0.0)) return true;
    return active_ = false;
  }

 private:
  bool active_ = false;
};

/// Why a goal of the task cannot be reached (the arm's reachability check).
struct Reachability {
  bool ok = true;
  std::array<char, 160> reason{};  ///< NUL-terminated; empty when ok.
};

struct TaskFsmParams {
  /// No fresh tissue map for this long while moving: Z-emergency. > 0.
  double perception_timeout_s = 0.5;
  /// The global planner's No-solution (a CP whose whole DM window is blocked) must last this long
  /// before the task gives up (an instrument crossing the path blocks it for a moment). ≥ 0.
  double no_solution_persist_s = 1.0;
  /// The local planner's emergency (Γ ≤ 1, or no admissible velocity) must last this long: the DS
  /// layer itself escapes along its escape direction, and a moment of it is its normal work; an
  /// emergency it cannot resolve within this time ends in Z-emergency. ≥ 0.
  double ds_emergency_persist_s = 0.25;
  /// Contact deeper than the push depth plus this is an over-push: Z-emergency. > 0.
  double over_push_m = 0.003;
  double hold_s = 2.0;  ///< Time in Hold. ≥ 0.
  /// A started task leaves Idle only with a fresh map (nothing moves on a world it has not seen);
  /// no fresh map this long after the start: No-solution. > 0.
  double start_wait_s = 10.0;
  /// Progress guard: a motion phase (Appro, Push, Release, Depart) whose measured tip has not come
  /// `progress_m` closer to the phase's goal than it ever was for `stall_s` is re-planned once (a
  /// self-transition, logged); stalled that long again, it ends in No-solution naming the nearest
  /// obstacle. 3 s is longer than the planners' own waits (an instrument crossing the path blocks
  /// it for about 1 s; no_solution_persist_s is 1 s) and far shorter than a phase. 0.5 mm per 3 s
  /// (0.17 mm/s) is slow but moving: a tip creeping on is not stalled. > 0.
  /// While an instrument holds the tool (the local planner's most critical obstacle is an
  /// instrument within resume_gap_m of its margin) the clock stops, for at most max_yield_s per
  /// phase: waiting for an instrument to pass is no stall (one that lingers beside the approach
  /// pose for 5 s is a normal surgical scene), waiting for ever is.
  double stall_s = 3.0;
  double progress_m = 0.0005;
  /// A motion phase stalled within this of its goal has reached it: near breathing tissue the
  /// local planner re-modulates the reference at every 20 Hz map, so the tool can hover a fraction
  /// of a millimetre outside the goal tolerance (TaskControllerParams::goal_tolerance_m, 0.5 mm,
  /// at the settle speed) for ever; twice that tolerance is still far below the task's precision
  /// (the push depth is 8 mm, its over-push margin 3 mm). A re-plan there would back the approach
  /// pose off, away from its goal. ≥ 0 (0: never).
  double stall_reach_m = 0.001;
  /// An Appro stalled because the tissue's safety margin holds the tool (the local planner's most
  /// critical obstacle is tissue, within tissue_hold_gap_m of its margin), after it came within
  /// appro_tissue_accept_m of the approach pose, or while it is on the approach axis (the line
  /// through the pose along the goal's normal: within appro_tissue_accept_m of it, and between
  /// appro_tissue_accept_m below and appro_tissue_above_m above the pose), has reached its pose
  /// as closely as the tissue allows: Push starts from there (its target,
  /// the push depth below the goal surface, is unchanged, and so is its direction, the normal;
  /// the tissue is no obstacle in Push) instead of a re-plan that backs the pose off. The tissue
  /// breathes (its rise is what holds the tool above the pose) and the map's voxels lie up to one
  /// voxel in front of the surface, so an admissible pose can still come to sit inside the
  /// margin. 2 mm off the axis is a quarter of the approach standoff's slack; 10 mm above it,
  /// one default standoff (TaskControllerParams::approach_standoff_m): the push then starts at
  /// most twice as high, 0.5 s longer at the contact speed. ≥ 0 (0: never).
  double appro_tissue_accept_m = 0.002;
  double appro_tissue_above_m = 0.01;
  double tissue_hold_gap_m = 0.001;
  /// Yield in contact: in Push, Hold and Release an instrument within `yield_gap_m` of its safety
  /// margin (the local planner's most critical obstacle there: the tissue is none in contact)
  /// makes the task withdraw along the shaft, out of the tissue (a logged self-transition,
  /// "yield in ..."); once the nearest instrument has stayed farther than `resume_gap_m` for
  /// `resume_s`, Push and Hold resume (Push again: the contact was released). Release departs
  /// as soon as the withdrawal has brought the tip to the approach height (within
  /// `withdrawn_height_m`) or the rod out of the tissue by the approach pose's own tissue gap
  /// (FsmInputs::clear_of_tissue: the DS layer turns the withdrawal aside when the instrument
  /// comes along the shaft, and the tip can end centimetres sideways, below the approach height
  /// but as clear of the tissue as the approach pose), whatever the instrument: the withdrawal has done its work
  /// (out of the tissue, at the approach height), and Depart's planners avoid the instrument as
  /// in any free-space phase; going on to the approach pose took the tool back beside an
  /// instrument that lingers there, and 2 of the 50 generated scenes of seed 9090 ended in
  /// No-solution after 4 yields, the true instrument 9 mm away (waiting for it to clear instead:
  /// No-solution after 10 s, the same two). No phase progress is judged while yielding; yielding
  /// longer than `max_yield_s`
  /// is No-solution naming the instrument. 4 mm: two DS margins, so that the withdrawal starts
  /// before the barrier has to act (an instrument at 8 cm/s covers it in 50 ms, a perception
  /// frame); resume at 8 mm, twice that, so the task does not chatter between the two. 0
  /// `yield_gap_m`: never yield (the DS layer alone keeps the tool clear in contact).
  double yield_gap_m = 0.004;
  double resume_gap_m = 0.008;
  double resume_s = 0.5;
  double max_yield_s = 10.0;
  /// How far below the approach height (FsmInputs::approach_height_m) a Release's withdrawal may
  /// end and count as done: the DS layer keeps modulating it against the instrument, so the tip
  /// settles within millimetres of its target, and 2 mm above the goal's 1.4 cm standoff is far
  /// out of the tissue (a breath moves the surface ±2 mm). ≥ 0.
  double withdrawn_height_m = 0.002;
  /// An instrument that keeps coming back: the (max_yields + 1)-th yield of a task is
  /// No-solution naming it (an instrument lingering beside the push pose otherwise makes Push
  /// yield, resume and yield again until the run's time limit). ≥ 1.
  int max_yields = 3;
};

/// What the guards look at, once per evaluation (the 100 Hz thread).
struct FsmInputs {
  double t_s = 0.0;
  bool start = false;              ///< Idle → Appro when the task's goals are reachable.
  Reachability goals;              ///< Every goal of the task (approach, push, safe pose).
  Reachability arm;                ///< The arm enabled and homed (CRTK operating_state), else why not.
  bool motion_done = false;        ///< The current phase's motion reached its goal, settled.
  Status dtr_status = Status::kOk; ///< Last global-planner step (Appro, Depart).
  int dtr_blocked_cp = -1;
  Status ds_status = Status::kOk;  ///< Last local-planner step.
  bool ds_obstacle_is_tissue = false;  ///< Its most critical obstacle (for the log) ...
  double ds_gap_m = INFINITY;          ///< ... and that obstacle's gap to the Γ = 1 surface.
  double map_age_s = 0.0;          ///< Now − stamp of the newest tissue map.
  double contact_depth_m = 0.0;    ///< Tip below the goal surface along −n (≤ 0: not touching).
  double push_depth_m = 0.0;       ///< Target contact depth of Push.
  bool arm_fault = false;          ///< The arm reports a fault or stopped answering.
  double goal_distance_m = INFINITY;  ///< Measured tip to the current phase's goal (progress guard).
  /// Measured tip against the approach pose: its distance from the approach axis (the line
  /// through the pose along the goal's normal) and its height along the normal above the pose.
  double approach_lateral_m = INFINITY;
  double approach_height_m = 0.0;
  /// While a Release yields: the measured rod keeps the approach pose's tissue gap
  /// (TaskControllerParams::approach_rod_gap_m) from the newest perceived tissue (false without a
  /// fresh map; the controller leaves it false otherwise). A Release's withdrawal that the DS
  /// layer turned aside from the shaft ends there.
  bool clear_of_tissue = false;
  /// The global plan waits for an instrument that lies across it (TaskControllerParams::
  /// wait_for_instruments): like an instrument that holds the tool, no stall.
  bool plan_waits_for_instrument = false;
};

/// One logged transition.
struct Transition {
  double t_s = 0.0;
  TaskState from = TaskState::kIdle, to = TaskState::kIdle;
  std::array<char, 200> reason{};  ///< NUL-terminated.
};

/// The FSM: guards from the planners' statuses, the contact depth, the hold time, the age of the
/// perception and the progress of the motion; every transition logged with its reason (a re-plan
/// is a logged transition of a state to itself). The safety states are terminal (they
/// wait for the operator). Depart ends the task when its motion is done (`completed()`).
/// No allocation, never throws (the transition log has a fixed capacity; transitions beyond it
/// are counted, not logged).
class TaskFsm {
 public:
  static constexpr std::size_t kLogCapacity = 64;

  explicit TaskFsm(const TaskFsmParams& params = {});

  /// Evaluates the guards once; returns true when the state changed.
  bool Evaluate(const FsmInputs& in) noexcept;
  /// Forces a safety state (or any state) with a reason, e.g. from a fault handler.
  void Enter(TaskState to, double t_s, std::string_view reason) noexcept;

  [[nodiscard]] TaskState state() const noexcept { return state_; }
  [[nodiscard]] double entered_at_s() const noexcept { return entered_s_; }
  [[nodiscard]] bool completed() const noexcept { return completed_; }
  /// States entered so far (bit i: TaskState i), Idle included.
  [[nodiscard]] std::uint32_t visited() const noexcept { return visited_; }
  [[nodiscard]] std::size_t num_transitions() const noexcept { return count_; }
  /// The logged transitions, oldest first (min(num_transitions, kLogCapacity) of them).
  [[nodiscard]] const Transition& transition(std::size_t i) const noexcept { return log_[i]; }
  [[nodiscard]] std::size_t num_logged() const noexcept {
    return count_ < kLogCapacity ? count_ : kLogCapacity;
  }
  [[nodiscard]] const TaskFsmParams& params() const noexcept { return params_; }
  /// In a contact state, withdrawn along the shaft for an instrument (TaskFsmParams::yield_gap_m).
  [[nodiscard]] bool yielding() const noexcept { return yielding_; }

 private:
  // The phase's goal reached (motion done, or the stall rule): its transition, `how` appended to
  // the reason (Depart: completed, no transition).
  bool Reached(TaskState s, const FsmInputs& in, const char* how) noexcept;

  TaskFsmParams params_;
  TaskState state_ = TaskState::kIdle;
  double entered_s_ = 0.0;
  double no_solution_since_s_ = -1.0;
  double start_requested_s_ = -1.0;
  double ds_emergency_since_s_ = -1.0;
  double best_distance_m_ = INFINITY;  // progress guard: the closest the tip came in this phase
  double progress_at_s_ = 0.0;         // ... and when it last came progress_m closer
  double instrument_wait_s_ = 0.0;     // the clock stopped for an instrument in this phase
  double last_eval_s_ = -1.0;          // the previous evaluation's time
  bool replanned_ = false;             // the phase was re-planned once already
  bool yielding_ = false;              // withdrawn for an instrument in contact ...
  double yield_since_s_ = -1.0;        // ... since
  double clear_since_s_ = -1.0;        // the instrument farther than resume_gap_m since
  int yields_ = 0;                     // yields so far in the task
  bool completed_ = false;
  std::uint32_t visited_ = 1u;
  std::array<Transition, kLogCapacity> log_{};
  std::size_t count_ = 0;
};

}  // namespace trocar::control
