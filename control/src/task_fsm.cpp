#include "trocar/control/task_fsm.hpp"

#include <cmath>
#include <cstdio>

#include "trocar/common/assert.hpp"

namespace trocar::control {

std::string_view ToString(TaskState s) noexcept {
  switch (s) {
    case TaskState::kIdle: return "Idle";
    case TaskState::kAppro: return "Appro";
    case TaskState::kPush: return "Push";
    case TaskState::kHold: return "Hold";
    case TaskState::kRelease: return "Release";
    case TaskState::kDepart: return "Depart";
    case TaskState::kZEmergency: return "Z-emergency";
    case TaskState::kNoSolution: return "No-solution";
  }
  return "?";
}

TaskFsm::TaskFsm(const TaskFsmParams& p) : params_(p) {
  const auto positive = [](double v) { return v > 0.0 && std::isfinite(v); };
  const auto nonneg = [](double v) { return v >= 0.0 && std::isfinite(v); };
  TROCAR_PARAM_UNLESS(positive(p.perception_timeout_s), "TaskFsmParams.perception_timeout_s", p.perception_timeout_s,
                      "must be > 0");
  TROCAR_PARAM_UNLESS(nonneg(p.no_solution_persist_s), "TaskFsmParams.no_solution_persist_s",
                      p.no_solution_persist_s, "must be >= 0");
  TROCAR_PARAM_UNLESS(nonneg(p.ds_emergency_persist_s), "TaskFsmParams.ds_emergency_persist_s",
                      p.ds_emergency_persist_s, "must be >= 0");
  TROCAR_PARAM_UNLESS(positive(p.over_push_m), "TaskFsmParams.over_push_m", p.over_push_m, "must be > 0");
  TROCAR_PARAM_UNLESS(nonneg(p.hold_s), "TaskFsmParams.hold_s", p.hold_s, "must be >= 0");
  TROCAR_PARAM_UNLESS(positive(p.start_wait_s), "TaskFsmParams.start_wait_s", p.start_wait_s, "must be > 0");
  TROCAR_PARAM_UNLESS(positive(p.stall_s), "TaskFsmParams.stall_s", p.stall_s, "must be > 0");
  TROCAR_PARAM_UNLESS(positive(p.progress_m), "TaskFsmParams.progress_m", p.progress_m, "must be > 0");
  TROCAR_PARAM_UNLESS(p.appro_tissue_accept_m >= 0.0 && std::isfinite(p.appro_tissue_accept_m),
                      "TaskFsmParams.appro_tissue_accept_m", p.appro_tissue_accept_m, "must be >= 0 and finite");
  TROCAR_PARAM_UNLESS(p.tissue_hold_gap_m >= 0.0 && std::isfinite(p.tissue_hold_gap_m), "TaskFsmParams.tissue_hold_gap_m",
                      p.tissue_hold_gap_m, "must be >= 0 and finite");
  TROCAR_PARAM_UNLESS(nonneg(p.stall_reach_m), "TaskFsmParams.stall_reach_m", p.stall_reach_m, "must be >= 0 and finite");
  TROCAR_PARAM_UNLESS(nonneg(p.appro_tissue_above_m), "TaskFsmParams.appro_tissue_above_m", p.appro_tissue_above_m,
                      "must be >= 0 and finite");
  TROCAR_PARAM_UNLESS(nonneg(p.yield_gap_m), "TaskFsmParams.yield_gap_m", p.yield_gap_m, "must be >= 0 and finite");
  TROCAR_PARAM_UNLESS(nonneg(p.resume_gap_m) && p.resume_gap_m >= p.yield_gap_m, "TaskFsmParams.resume_gap_m",
                      p.resume_gap_m, "must be >= yield_gap_m and finite");
  TROCAR_PARAM_UNLESS(nonneg(p.resume_s), "TaskFsmParams.resume_s", p.resume_s, "must be >= 0");
  TROCAR_PARAM_UNLESS(positive(p.max_yield_s), "TaskFsmParams.max_yield_s", p.max_yield_s, "must be > 0");
  TROCAR_PARAM_UNLESS(nonneg(p.withdrawn_height_m), "TaskFsmParams.withdrawn_height_m", p.withdrawn_height_m,
                      "must be >= 0 and finite");
  TROCAR_PARAM_UNLESS(p.max_yields >= 1, "TaskFsmParams.max_yields", p.max_yields, "must be >= 1");
}

void TaskFsm::Enter(TaskState to, double t_s, std::string_view reason) noexcept {
  if (count_ < kLogCapacity) {
    Transition& tr = log_[count_];
    tr.t_s = t_s;
    tr.from = state_;
    tr.to = to;
    const std::size_t n = reason.size() < tr.reason.size() - 1 ? reason.size() : tr.reason.size() - 1;
    for (std::size_t i = 0; i < n; ++i) tr.reason[i] = reason[i];
    tr.reason[n] = '\0';
  }
  ++count_;
  if (to != state_) replanned_ = false;
  if (!IsContactState(to)) yielding_ = false;
  state_ = to;
  entered_s_ = t_s;
  no_solution_since_s_ = -1.0;
  ds_emergency_since_s_ = -1.0;
  best_distance_m_ = INFINITY;
  progress_at_s_ = t_s;
  instrument_wait_s_ = 0.0;
  visited_ |= 1u << static_cast<unsigned>(to);
}

bool TaskFsm::Evaluate(const FsmInputs& in) noexcept {
  char why[200];
  const TaskState s = state_;
  const double dt = last_eval_s_ >= 0.0 ? in.t_s - last_eval_s_ : 0.0;
  last_eval_s_ = in.t_s;
  if (IsSafetyState(s)) return false;  // terminal: the operator takes over
  if (s == TaskState::kDepart && completed_) return false;
  const bool moving = s != TaskState::kIdle;
  // Safety guards first, in order of severity.
  if (moving && in.arm_fault) {
    Enter(TaskState::kZEmergency, in.t_s, "arm fault: the arm reports a fault or stopped answering");
    return true;
  }
  if (moving && !(in.map_age_s <= params_.perception_timeout_s)) {
    std::snprintf(why, sizeof why, "stale perception: no fresh map for %.3f s (timeout %.3f s)", in.map_age_s,
                  params_.perception_timeout_s);
    Enter(TaskState::kZEmergency, in.t_s, why);
    return true;
  }
  if (moving && in.ds_status == Status::kEmergency) {
    if (ds_emergency_since_s_ < 0.0) ds_emergency_since_s_ = in.t_s;
  } else {
    ds_emergency_since_s_ = -1.0;
  }
  if (ds_emergency_since_s_ >= 0.0 && in.t_s - ds_emergency_since_s_ >= params_.ds_emergency_persist_s) {
    std::snprintf(why, sizeof why,
                  "local planner emergency for %.2f s: %s %.4f m from its safety margin (inside it, or no admissible "
                  "velocity keeps it out)",
                  in.t_s - ds_emergency_since_s_, in.ds_obstacle_is_tissue ? "tissue" : "an instrument", in.ds_gap_m);
    Enter(TaskState::kZEmergency, in.t_s, why);
    return true;
  }
  if ((s == TaskState::kPush || s == TaskState::kHold) &&
      in.contact_depth_m > in.push_depth_m + params_.over_push_m) {
    std::snprintf(why, sizeof why, "over-push: contact depth %.4f m exceeds push depth %.4f m + %.4f m",
                  in.contact_depth_m, in.push_depth_m, params_.over_push_m);
    Enter(TaskState::kZEmergency, in.t_s, why);
    return true;
  }
  if (IsContactState(s) && params_.yield_gap_m > 0.0) {
    // Yield in contact: withdraw along the shaft while an instrument is near, resume when clear.
    const double gap = in.ds_obstacle_is_tissue ? INFINITY : in.ds_gap_m;
    const std::string_view name = ToString(s);
    if (!yielding_ && gap < params_.yield_gap_m) {
      if (yields_ >= params_.max_yields) {
        std::snprintf(why, sizeof why, "no solution in %.*s: an instrument came within %.4f m of the tool's safety margin again (%d yields)",
                      static_cast<int>(name.size()), name.data(), params_.yield_gap_m, yields_ + 1);
        Enter(TaskState::kNoSolution, in.t_s, why);
        return true;
      }
      ++yields_;
      std::snprintf(why, sizeof why, "yield in %.*s: an instrument %.4f m from its safety margin; withdrawing along the shaft",
                    static_cast<int>(name.size()), name.data(), gap);
      Enter(s, in.t_s, why);
      yielding_ = true;
      yield_since_s_ = in.t_s;
      clear_since_s_ = -1.0;
      return true;
    }
    if (yielding_ && s == TaskState::kRelease) {
      // Release's work is done by the withdrawal (out of the tissue, to the approach height): it
      // departs from there, rather than wait beside the instrument or go back to the approach
      // pose by it; Depart's planners avoid it as in any free-space phase.
      if (in.approach_height_m < -params_.withdrawn_height_m && !in.clear_of_tissue) {
        if (in.t_s - yield_since_s_ < params_.max_yield_s) return false;
        std::snprintf(why, sizeof why, "no solution in Release: withdrawn along the shaft for %.1f s, still %.4f m below the approach height and nearer the tissue than the approach pose",
                      in.t_s - yield_since_s_, -in.approach_height_m);
        Enter(TaskState::kNoSolution, in.t_s, why);
        return true;
      }
      const char* where = in.approach_height_m >= -params_.withdrawn_height_m ? "at the approach height" : "clear of the tissue";
      if (std::isfinite(gap)) {
        std::snprintf(why, sizeof why, "released by the withdrawal after %.1f s (%s): depart, the nearest instrument %.4f m from the safety margin",
                      in.t_s - yield_since_s_, where, gap);
      } else {
        std::snprintf(why, sizeof why, "released by the withdrawal after %.1f s (%s): depart", in.t_s - yield_since_s_, where);
      }
      yielding_ = false;
      Enter(TaskState::kDepart, in.t_s, why);
      return true;
    }
    if (yielding_) {
      if (in.t_s - yield_since_s_ >= params_.max_yield_s) {
        std::snprintf(why, sizeof why, "no solution in %.*s: an instrument stayed within %.4f m of the tool's safety margin for %.1f s",
                      static_cast<int>(name.size()), name.data(), params_.resume_gap_m, in.t_s - yield_since_s_);
        Enter(TaskState::kNoSolution, in.t_s, why);
        return true;
      }
      if (gap < params_.resume_gap_m) {
        clear_since_s_ = -1.0;
        return false;
      }
      if (clear_since_s_ < 0.0) clear_since_s_ = in.t_s;
      if (in.t_s - clear_since_s_ < params_.resume_s) return false;
      if (std::isfinite(gap)) {
        std::snprintf(why, sizeof why, "resume after %.1f s: the nearest instrument %.4f m from the safety margin for %.2f s",
                      in.t_s - yield_since_s_, gap, in.t_s - clear_since_s_);
      } else {
        std::snprintf(why, sizeof why, "resume after %.1f s: no instrument near the tool for %.2f s", in.t_s - yield_since_s_,
                      in.t_s - clear_since_s_);
      }
      yielding_ = false;
      Enter(TaskState::kPush, in.t_s, why);  // from Push and Hold: the contact was released
      return true;
    }
  }
  if (s == TaskState::kAppro || s == TaskState::kDepart) {
    if (in.dtr_status == Status::kNoSolution) {
      if (no_solution_since_s_ < 0.0) no_solution_since_s_ = in.t_s;
      if (in.t_s - no_solution_since_s_ >= params_.no_solution_persist_s) {
        std::snprintf(why, sizeof why, "global planner: control point %d blocked in its whole depth-map window for %.2f s",
                      in.dtr_blocked_cp, in.t_s - no_solution_since_s_);
        Enter(TaskState::kNoSolution, in.t_s, why);
        return true;
      }
    } else {
      no_solution_since_s_ = -1.0;
    }
  }
  if (IsMotionState(s) && !in.motion_done) {
    // Progress guard: the closest approach to the phase's goal must improve by progress_m every
    // stall_s. An instrument that holds the tool (the local planner's most critical obstacle,
    // within resume_gap_m of its margin) stops the clock, for at most max_yield_s per phase:
    // waiting for an instrument to pass is no stall.
    const bool instrument_holds =
        (!in.ds_obstacle_is_tissue && in.ds_gap_m < params_.resume_gap_m) || in.plan_waits_for_instrument;
    if (instrument_holds && dt > 0.0 && instrument_wait_s_ < params_.max_yield_s) {
      instrument_wait_s_ += dt;
      progress_at_s_ += dt;
    }
    const bool stalled = in.t_s - progress_at_s_ >= params_.stall_s;
    // Appro held by the tissue: it came close to its pose, or sits on the approach axis.
    const bool near_pose = best_distance_m_ <= params_.appro_tissue_accept_m;
    const bool on_axis = in.approach_lateral_m <= params_.appro_tissue_accept_m &&
                         in.approach_height_m >= -params_.appro_tissue_accept_m && in.approach_height_m <= params_.appro_tissue_above_m;
    if (in.goal_distance_m < best_distance_m_ - params_.progress_m || !std::isfinite(best_distance_m_)) {
      best_distance_m_ = in.goal_distance_m;
      progress_at_s_ = in.t_s;
    } else if (stalled && best_distance_m_ <= params_.stall_reach_m) {
      std::snprintf(why, sizeof why, "within %.4f m of its goal for %.1f s (not settled within the goal tolerance)",
                    best_distance_m_, in.t_s - progress_at_s_);
      return Reached(s, in, why);
    } else if (stalled && s == TaskState::kAppro && in.ds_obstacle_is_tissue && in.ds_gap_m <= params_.tissue_hold_gap_m &&
               (near_pose || on_axis)) {
      if (near_pose) {
        std::snprintf(why, sizeof why, "approach pose reached within %.4f m: the tissue's safety margin holds the tool (gap %.4f m)",
                      best_distance_m_, in.ds_gap_m);
      } else {
        std::snprintf(why, sizeof why,
                      "approach pose reached within %.4f m of its axis, %.4f m above it: the tissue's safety margin holds the "
                      "tool (gap %.4f m)",
                      in.approach_lateral_m, in.approach_height_m, in.ds_gap_m);
      }
      Enter(TaskState::kPush, in.t_s, why);
      return true;
    } else if (stalled) {
      char blocker[96];
      if (std::isfinite(in.ds_gap_m)) {
        std::snprintf(blocker, sizeof blocker, "nearest obstacle %s, %.4f m from its safety margin",
                      in.ds_obstacle_is_tissue ? "tissue" : "an instrument", in.ds_gap_m);
      } else if (in.dtr_status == Status::kNoSolution) {
        std::snprintf(blocker, sizeof blocker, "global planner: control point %d blocked", in.dtr_blocked_cp);
      } else {
        std::snprintf(blocker, sizeof blocker, "no obstacle within the planners' reach");
      }
      const std::string_view name = ToString(s);
      std::snprintf(why, sizeof why, "%s %.*s: no progress for %.1f s, %.4f m from its goal; %s",
                    replanned_ ? "no solution in" : "re-plan", static_cast<int>(name.size()), name.data(),
                    in.t_s - progress_at_s_, best_distance_m_, blocker);
      if (replanned_) {
        Enter(TaskState::kNoSolution, in.t_s, why);
      } else {
        Enter(s, in.t_s, why);  // the same phase, planned afresh from where the tool is
        replanned_ = true;
      }
      return true;
    }
  }
  switch (s) {
    case TaskState::kIdle:
      if (!in.start) return false;
      if (!in.arm.ok) {  // nothing has been sent to it
        std::snprintf(why, sizeof why, "arm not ready: %.160s", in.arm.reason.data());
        Enter(TaskState::kNoSolution, in.t_s, why);
        return true;
      }
      if (start_requested_s_ < 0.0) start_requested_s_ = in.t_s;
      if (!(in.map_age_s <= params_.perception_timeout_s)) {  // wait for perception's first map
        if (in.t_s - start_requested_s_ < params_.start_wait_s) return false;
        std::snprintf(why, sizeof why, "no perception: no fresh map %.1f s after the start (timeout %.3f s)",
                      in.t_s - start_requested_s_, params_.perception_timeout_s);
        Enter(TaskState::kNoSolution, in.t_s, why);
        return true;
      }
      if (!in.goals.ok) {
        std::snprintf(why, sizeof why, "unreachable goal: %.160s", in.goals.reason.data());
        Enter(TaskState::kNoSolution, in.t_s, why);
        return true;
      }
      Enter(TaskState::kAppro, in.t_s, "start: goals reachable");
      return true;
    case TaskState::kHold:
      if (in.t_s - entered_s_ < params_.hold_s) return false;
      std::snprintf(why, sizeof why, "held %.2f s", in.t_s - entered_s_);
      Enter(TaskState::kRelease, in.t_s, why);
      return true;
    case TaskState::kAppro:
    case TaskState::kPush:
    case TaskState::kRelease:
    case TaskState::kDepart:
      return in.motion_done && Reached(s, in, "");
    case TaskState::kZEmergency:
    case TaskState::kNoSolution:
      return false;
  }
  return false;
}

bool TaskFsm::Reached(TaskState s, const FsmInputs& in, const char* how) noexcept {
  char why[200];
  const char* sep = how[0] != '\0' ? ", " : "";
  switch (s) {
    case TaskState::kAppro:
      std::snprintf(why, sizeof why, "approach pose reached along the surface normal%s%s", sep, how);
      Enter(TaskState::kPush, in.t_s, why);
      return true;
    case TaskState::kPush:
      std::snprintf(why, sizeof why, "push depth reached: contact %.4f m%s%s", in.contact_depth_m, sep, how);
      Enter(TaskState::kHold, in.t_s, why);
      return true;
    case TaskState::kRelease:
      std::snprintf(why, sizeof why, "released: back at the approach pose%s%s", sep, how);
      Enter(TaskState::kDepart, in.t_s, why);
      return true;
    case TaskState::kDepart:
      completed_ = true;  // not a transition: reported by completed()
      return false;
    default:
      return false;
  }
}

}  // namespace trocar::control
