#include "trocar/control/task_controller.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <utility>

#include "trocar/common/assert.hpp"
#include "trocar/common/rcm.hpp"

namespace trocar::control {
namespace {

constexpr double kGlobalDt = 0.01;  // 100 Hz
constexpr double kLocalDt = 0.005;  // 200 Hz

}  // namespace

TaskController::TaskController(const TaskControllerParams& p, ArmPort* arm, const WorldMailbox* world)
    : params_(p), arm_(arm), world_(world), fsm_(p.fsm), dtr_(p.dtr), probe_(p.dtr), local_(p.local), ds_out_(local_.MakeOutput()) {
  if (arm == nullptr || world == nullptr) throw ConfigError("TaskController: needs an arm and a world mailbox");
  const auto positive = [](double v) { return v > 0.0 && std::isfinite(v); };
  TROCAR_PARAM_UNLESS(p.goal_W.allFinite(), "TaskControllerParams.goal_W", p.goal_W, "must be finite");
  TROCAR_PARAM_UNLESS(p.goal_normal_W.allFinite() && p.goal_normal_W.norm() > 0.0, "TaskControllerParams.goal_normal_W",
                      p.goal_normal_W, "must be a finite, non-zero vector");
  TROCAR_PARAM_UNLESS(p.safe_W.allFinite(), "TaskControllerParams.safe_W", p.safe_W, "must be finite");
  TROCAR_PARAM_UNLESS(p.push_depth_m >= 0.0 && std::isfinite(p.push_depth_m), "TaskControllerParams.push_depth_m",
                      p.push_depth_m, "must be >= 0");
  TROCAR_PARAM_UNLESS(positive(p.appro_s), "TaskControllerParams.appro_s", p.appro_s, "must be > 0");
  TROCAR_PARAM_UNLESS(positive(p.push_s), "TaskControllerParams.push_s", p.push_s, "must be > 0");
  TROCAR_PARAM_UNLESS(positive(p.release_s), "TaskControllerParams.release_s", p.release_s, "must be > 0");
  TROCAR_PARAM_UNLESS(positive(p.depart_s), "TaskControllerParams.depart_s", p.depart_s, "must be > 0");
  TROCAR_PARAM_UNLESS(p.approach_standoff_m > p.local.ds.tool_radius_m && std::isfinite(p.approach_standoff_m),
                      "TaskControllerParams.approach_standoff_m", p.approach_standoff_m,
                      "must exceed the tool radius (local.ds.tool_radius_m)");
  TROCAR_PARAM_UNLESS(p.approach_rod_gap_m >= 0.0 && std::isfinite(p.approach_rod_gap_m),
                      "TaskControllerParams.approach_rod_gap_m", p.approach_rod_gap_m, "must be >= 0");
  TROCAR_PARAM_UNLESS(p.max_approach_standoff_m >= p.approach_standoff_m && std::isfinite(p.max_approach_standoff_m),
                      "TaskControllerParams.max_approach_standoff_m", p.max_approach_standoff_m,
                      "must be >= approach_standoff_m");
  TROCAR_PARAM_UNLESS(positive(p.free_speed_mps) && p.free_speed_mps <= p.local.ds.max_tip_speed_mps,
                      "TaskControllerParams.free_speed_mps", p.free_speed_mps, "must be in (0, local.ds.max_tip_speed_mps]");
  TROCAR_PARAM_UNLESS(positive(p.contact_speed_mps) && p.contact_speed_mps <= p.free_speed_mps,
                      "TaskControllerParams.contact_speed_mps", p.contact_speed_mps, "must be in (0, free_speed_mps]");
  TROCAR_PARAM_UNLESS(p.near_tissue_m >= 0.0 && std::isfinite(p.near_tissue_m), "TaskControllerParams.near_tissue_m",
                      p.near_tissue_m, "must be >= 0");
  TROCAR_PARAM_UNLESS(positive(p.approach_decel_mps2), "TaskControllerParams.approach_decel_mps2", p.approach_decel_mps2,
                      "must be > 0");
  TROCAR_PARAM_UNLESS(positive(p.goal_tolerance_m), "TaskControllerParams.goal_tolerance_m", p.goal_tolerance_m,
                      "must be > 0");
  TROCAR_PARAM_UNLESS(positive(p.settle_speed_mps), "TaskControllerParams.settle_speed_mps", p.settle_speed_mps,
                      "must be > 0");
  TROCAR_PARAM_UNLESS(positive(p.retract_speed_mps), "TaskControllerParams.retract_speed_mps", p.retract_speed_mps,
                      "must be > 0");
  TROCAR_PARAM_UNLESS(positive(p.retract_distance_m), "TaskControllerParams.retract_distance_m", p.retract_distance_m,
                      "must be > 0");
  TROCAR_PARAM_UNLESS(p.yield_withdraw_m >= 0.0 && std::isfinite(p.yield_withdraw_m), "TaskControllerParams.yield_withdraw_m",
                      p.yield_withdraw_m, "must be >= 0");
  TROCAR_PARAM_UNLESS(positive(p.tissue_influence_m), "TaskControllerParams.tissue_influence_m", p.tissue_influence_m,
                      "must be > 0");
  TROCAR_PARAM_UNLESS(p.rcm_exclusion_m >= 0.0 && std::isfinite(p.rcm_exclusion_m), "TaskControllerParams.rcm_exclusion_m",
                      p.rcm_exclusion_m, "must be >= 0");
  rcm_W_ = arm->rcm_W();
  normal_W_ = p.goal_normal_W.normalized();
  standoff_m_ = p.approach_standoff_m;
  approach_W_ = p.goal_W + standoff_m_ * normal_W_;
  push_W_ = p.goal_W - p.push_depth_m * normal_W_;
  params_.map.rcm_W = rcm_W_;
  params_.map.axis_W = (p.goal_W - rcm_W_).normalized();
  params_.map.r_tool_m = p.local.ds.tool_radius_m;
  params_.map.Validate();
  segments_.reserve(p.dtr.max_cps);
  shared_path_.resize(std::max<std::size_t>(p.dtr.max_cps, 2));
  shared_approach_W_ = approach_W_;
  dtr_obstacles_.resize(p.dtr.max_obstacles);
  shared_obstacles_.resize(p.dtr.max_obstacles);
  ds_obstacles_.resize(p.local.ds.max_obstacles);
  shared_ds_.resize(p.local.ds.max_obstacles);
  planned_.reserve(p.max_samples);
  executed_.reserve(p.max_samples / 10 + 1);
  phase_error_.fill(NAN);
  CartesianState m;
  if (arm->measured_cp(0.0, &m)) {
    local_tip_ = reference_.tip_W = measured_tip_ = m.T_W_tip.translation();
    measured_R_ = m.T_W_tip.linear();
    measured_stamp_s_ = m.stamp_s;
  }
}

TaskState TaskController::state() const noexcept {
  std::lock_guard<PiMutex> lock(mu_);
  return command_.state;
}

bool TaskController::completed() const noexcept {
  std::lock_guard<PiMutex> lock(mu_);
  return completed_flag_;
}

bool TaskController::finished() const noexcept {
  std::lock_guard<PiMutex> lock(mu_);
  // An aborted task is over once the arm has been told to hold where it was measured.
  return (completed_flag_ || IsSafetyState(command_.state)) &&
         (!aborted_.load(std::memory_order_acquire) || hold_sent_.load(std::memory_order_acquire));
}

std::shared_ptr<const mapping::DepthMap> TaskController::depth_map() const {
  std::lock_guard<PiMutex> lock(mu_);
  return map_;
}

void TaskController::ControlPoints(std::vector<Vec3>* cps, std::vector<Vec3>* original) const {
  *cps = dtr_.cps();
  *original = dtr_.original_cps();
}

void TaskController::CurrentPlan(PlanView* view) const {
  std::lock_guard<PiMutex> lock(mu_);
  view->state = command_.state;
  view->path_W.assign(shared_path_.begin(), shared_path_.begin() + static_cast<std::ptrdiff_t>(shared_path_count_));
  view->approach_W = shared_approach_W_;
  view->push_W = push_W_;
  view->safe_W = params_.safe_W;
  view->reference_tip_W = reference_.tip_W;
}

double TaskController::phase_goal_error_m(TaskState s) const noexcept {
  return phase_error_[static_cast<std::size_t>(s)];
}

Vec3 TaskController::PhaseGoal(TaskState s, const Vec3& tip_ref) const noexcept {
  switch (s) {
    case TaskState::kAppro: return approach_W_;
    case TaskState::kPush:
    case TaskState::kHold: return push_W_;
    case TaskState::kRelease: return approach_W_;
    case TaskState::kDepart: return params_.safe_W;
    default: return tip_ref;  // Idle and the safety states hold where they are
  }
}

bool TaskController::AdmitApproach(const WorldSnapshot& w, double from_standoff_m, Reachability* why) noexcept {
  if (!w.scene) return true;  // nothing perceived yet: the FSM waits for a map anyway
  double best_gap = -INFINITY, best_from_rcm = 0.0, best_standoff = 0.0;
  for (double standoff = std::max(params_.approach_standoff_m, from_standoff_m);
       standoff <= params_.max_approach_standoff_m + 1e-9; standoff += 0.001) {
    const Vec3 approach = params_.goal_W + standoff * normal_W_;
    if (!((approach - rcm_W_).norm() > params_.rcm_exclusion_m)) break;
    std::optional<mapping::TissueDistance> td;
    if (RodKeepsApproachGap(w, approach, &td)) {
      standoff_m_ = standoff;
      approach_W_ = approach;
      return true;
    }
    if (td->distance_m > best_gap) {
      best_gap = td->distance_m;
      best_from_rcm = (td->axis_point_W - rcm_W_).norm();
      best_standoff = standoff;
    }
  }
  if (!std::isfinite(best_gap)) {
    std::snprintf(why->reason.data(), why->reason.size(), "approach pose not admissible: already at its bound, %.0f mm above the goal",
                  1e3 * params_.max_approach_standoff_m);
    why->ok = false;
    return false;
  }
  std::snprintf(why->reason.data(), why->reason.size(),
                "approach pose not admissible up to %.0f mm above the goal: at best (%.0f mm) tissue %.1f mm from the "
                "rod %.0f mm from the RCM, needs %.1f mm",
                1e3 * params_.max_approach_standoff_m, 1e3 * best_standoff, 1e3 * best_gap, 1e3 * best_from_rcm,
                1e3 * params_.approach_rod_gap_m);
  why->ok = false;
  return false;
}

bool TaskController::RodKeepsApproachGap(const WorldSnapshot& w, const Vec3& tip,
                                         std::optional<mapping::TissueDistance>* nearest) const noexcept {
  const Vec3 d = tip - rcm_W_;
  const Vec3 from = rcm_W_ + d * (params_.rcm_exclusion_m / d.norm());
  *nearest = w.scene->DistanceToTissue({{from, tip}, params_.local.ds.tool_radius_m}, params_.approach_rod_gap_m + 0.01);
  return !*nearest || (*nearest)->distance_m >= params_.approach_rod_gap_m;
}

void TaskController::StepMaps(double t_s) noexcept {
  (void)t_s;
  const std::shared_ptr<const WorldSnapshot> w = world_->Latest();
  if (!w || !w->scene) return;
  {
    std::lock_guard<PiMutex> lock(mu_);
    if (w->version == maps_version_) return;
  }
  // The depth map of the commanded tool's RCM (DESIGN.md), r_tool = the tool radius: the DTR's
  // collision test of its CPs (§II-A) and the DM^k windows.
  std::shared_ptr<const mapping::DepthMap> map;
  try {
    map = std::make_shared<const mapping::DepthMap>(w->scene->ComputeDepthMap(params_.map));
  } catch (...) {
    map = nullptr;  // an allocation failure: the planners keep the previous map (and its age)
  }
  // The replaced map stays alive until the next replacement: a planner thread holding a copy for
  // its step never drops the last reference (never frees inside the 100 / 200 Hz loops).
  std::shared_ptr<const mapping::DepthMap> dropped;  // destroyed here, after the lock is released
  std::lock_guard<PiMutex> lock(mu_);
  if (map) {
    dropped = std::exchange(previous_map_, std::move(map_));
    map_ = std::move(map);
  }
  maps_version_ = w->version;
  world_stamp_s_ = w->stamp_s;
  const std::size_t n = std::min({w->instruments.size(), shared_obstacles_.size(), shared_ds_.size()});
  for (std::size_t i = 0; i < n; ++i) {
    const mapping::InstrumentTrack& tr = w->instruments[i];
    shared_obstacles_[i] = {tr.capsule(), Vec3::Zero(), tr.tip_velocity_W};
    planning::DsObstacle& o = shared_ds_[i];
    o.capsule = tr.capsule();
    o.motion = planning::DsObstacle::Motion::kPivot;  // axis.a is its RCM
    o.velocity_a = Vec3::Zero();
    o.velocity_b = tr.tip_velocity_W;
  }
  shared_obstacle_count_ = shared_ds_count_ = n;
}

void TaskController::EnterPhase(TaskState s, double t_s, const Vec3& tip_ref) noexcept {
  Command c;
  {
    std::lock_guard<PiMutex> lock(mu_);
    c = command_;
  }
  ++c.phase;
  c.state = s;
  c.tissue_is_obstacle = true;
  c.yielding = false;
  dtr_active_ = false;
  plan_held_ = false;
  plan_held_s_ = 0.0;
  last_tip_ref_W_ = tip_ref;
  const auto plan = [&](const planning::TrajectoryGoal& goal, const Vec3& start_dir, double duration) {
    if (dtr_.Plan(rcm_W_, tip_ref, start_dir, goal) != Status::kOk) return false;
    dtr_active_ = true;
    plan_goal_ = goal;
    plan_t0_s_ = t_s;
    plan_duration_s_ = duration;
    c.mode = Mode::kSpline;
    return true;
  };
  bool ok = true;
  switch (s) {
    case TaskState::kAppro: {
      const Vec3 d = approach_W_ - tip_ref;
      ok = plan({approach_W_, -normal_W_, true}, d.norm() > 0 ? Vec3(d.normalized()) : -normal_W_, params_.appro_s);
      break;
    }
    case TaskState::kDepart: {
      const Vec3 d = params_.safe_W - tip_ref;
      ok = d.norm() > 0 && plan({params_.safe_W, d.normalized(), false}, normal_W_, params_.depart_s);
      break;
    }
    case TaskState::kPush:
      c.mode = Mode::kStraight;
      c.tissue_is_obstacle = false;  // contact is the task; instruments still modulate
      c.target = {t_s + params_.push_s, push_W_, Vec3::Zero()};
      break;
    case TaskState::kHold:
      c.mode = Mode::kStraight;
      c.tissue_is_obstacle = false;
      c.target = {t_s, push_W_, Vec3::Zero()};
      break;
    case TaskState::kRelease:
      c.mode = Mode::kStraight;
      c.tissue_is_obstacle = false;
      c.target = {t_s + params_.release_s, approach_W_, Vec3::Zero()};
      break;
    case TaskState::kZEmergency: c.mode = Mode::kRetract; break;
    case TaskState::kIdle:
    case TaskState::kNoSolution: c.mode = Mode::kStill; break;
  }
  if (IsContactState(s) && fsm_.yielding()) {
    // Yield: out of the tissue along the shaft, to the approach pose's height above the goal
    // surface (the contact released) and at least yield_withdraw_m, never nearer the RCM than
    // retract_distance_m.
    const Vec3 up = (rcm_W_ - tip_ref).normalized();
    const double rise = standoff_m_ + (params_.goal_W - tip_ref).dot(normal_W_);
    const double cos_up = up.dot(normal_W_);
    const double room = std::max(0.0, (rcm_W_ - tip_ref).norm() - params_.retract_distance_m);
    const double along = std::min(room, std::max(params_.yield_withdraw_m, cos_up > 0.1 ? std::max(0.0, rise) / cos_up : room));
    c.mode = Mode::kStraight;
    c.tissue_is_obstacle = false;
    c.yielding = true;
    c.target = {t_s + std::max(0.2, along / params_.free_speed_mps), tip_ref + along * up, Vec3::Zero()};
  }
  if (!ok) {
    fsm_.Enter(TaskState::kNoSolution, t_s, "global planner cannot plan the phase (start at its goal, or too many control points)");
    c.state = TaskState::kNoSolution;
    c.mode = Mode::kStill;
  }
  if (dtr_active_) {
    c.target = {t_s + plan_duration_s_, dtr_.cps().back(), Vec3::Zero()};
  }
  std::lock_guard<PiMutex> lock(mu_);
  command_ = c;
  shared_approach_W_ = approach_W_;
  if (dtr_active_) {
    shared_path_count_ = std::min(dtr_.cps().size(), shared_path_.size());
    std::copy_n(dtr_.cps().begin(), shared_path_count_, shared_path_.begin());
  } else if (c.mode == Mode::kStraight && (s != TaskState::kHold || c.yielding)) {
    shared_path_[0] = tip_ref;
    shared_path_[1] = c.target.position;
    shared_path_count_ = 2;
  } else {
    shared_path_count_ = 0;
  }
}

void TaskController::UpdateGlobalPlan(double t_s, const Vec3& tip_ref) noexcept {
  std::shared_ptr<const mapping::DepthMap> map;
  std::size_t n_obs;
  {
    std::lock_guard<PiMutex> lock(mu_);
    map = map_;
    n_obs = shared_obstacle_count_;
    std::copy_n(shared_obstacles_.begin(), n_obs, dtr_obstacles_.begin());
  }
  dtr_report_ = dtr_.Step(tip_ref, std::span(dtr_obstacles_.data(), n_obs), map.get(), kGlobalDt);
  // The control point to steer to: the next one after the plan's clock (CP i at t0 + i·knot).
  const auto next_cp = [&] {
    const double knot = plan_duration_s_ / static_cast<double>(dtr_.cps().size() - 1);
    return std::min(dtr_.cps().size() - 1, static_cast<std::size_t>(std::max(0.0, std::floor((t_s - plan_t0_s_) / knot))) + 1);
  };
  if (params_.wait_for_instruments) WaitForInstruments(t_s, tip_ref, next_cp(), n_obs);
  last_tip_ref_W_ = tip_ref;
  const std::size_t n = dtr_.cps().size();
  const double knot = plan_duration_s_ / static_cast<double>(n - 1);
  // The spline of eqs. (1)–(3): CP i at t0 + i·knot, interior velocities (CP_{i+1} − CP_{i−1}) / (2 knot),
  // at rest at both ends (the task starts and stops each phase at rest).
  dtr_.Spline(plan_t0_s_, knot, 0.5 / knot, Vec3::Zero(), Vec3::Zero(), &segments_);
  const std::size_t k = next_cp();
  const double t_k = plan_t0_s_ + static_cast<double>(k) * knot;
  const Vec3 v_k = k + 1 < n ? segments_[k - 1].Velocity(t_k) : Vec3::Zero();
  std::lock_guard<PiMutex> lock(mu_);
  command_.target = plan_held_ ? planning::ControlPointTarget{hold_until_s_, hold_point_W_, Vec3::Zero()}
                               : planning::ControlPointTarget{t_k, dtr_.cps()[k], v_k};
  shared_path_count_ = std::min(n, shared_path_.size());
  std::copy_n(dtr_.cps().begin(), shared_path_count_, shared_path_.begin());
}

double TaskController::PlanClearance(const planning::DtrPlanner& plan, std::size_t from, std::size_t n_obs) noexcept {
  // The DTR's own collision risk (§II-B): CR[k · n_obs + j], the rod RCM → CP_k against obstacle j.
  const std::vector<planning::CollisionRisk>& risk = plan.collision_risk();
  double least = INFINITY;
  for (std::size_t i = from * n_obs; i < risk.size(); ++i) least = std::min(least, risk[i].distance_m);
  return least;
}

void TaskController::WaitForInstruments(double t_s, const Vec3& tip_ref, std::size_t k, std::size_t n_obs) noexcept {
  if (!plan_held_) {
    // The plan ahead passes through an instrument: stop, braking at a constant deceleration from
    // the reference's velocity (a monotone stop: the Hermite from v to tip + v·T/2 at rest in T).
    if (n_obs > 0 && plan_held_s_ < params_.fsm.max_yield_s && PlanClearance(dtr_, k, n_obs) < 0.0) {
      plan_held_ = true;
      const Vec3 v = (tip_ref - last_tip_ref_W_) / kGlobalDt;
      hold_point_W_ = tip_ref + 0.5 * params_.plan_hold_stop_s * v;
      hold_until_s_ = t_s + params_.plan_hold_stop_s;
    }
    return;
  }
  plan_held_s_ += kGlobalDt;
  plan_t0_s_ += kGlobalDt;  // the plan's clock stands still
  if (plan_held_s_ >= params_.fsm.max_yield_s || PlanClearance(dtr_, k, n_obs) >= 0.0) {
    plan_held_ = false;  // the way round was found, or waited long enough: the plan goes on
    return;
  }
  // The instrument moved on: a fresh plan from here is clear and replaces the way round.
  const Vec3 d = plan_goal_.position_W - tip_ref;
  if (!(d.norm() > 0.0) || probe_.Plan(rcm_W_, tip_ref, d.normalized(), plan_goal_) != Status::kOk) return;
  planning::DtrStepReport fresh;
  probe_.UpdateCollisionRisk(std::span(dtr_obstacles_.data(), n_obs), kGlobalDt, &fresh);
  if (PlanClearance(probe_, 1, n_obs) < 0.0) return;
  const double remaining = std::max(plan_t0_s_ + plan_duration_s_ - t_s, d.norm() / (0.5 * params_.free_speed_mps));
  if (dtr_.Plan(rcm_W_, tip_ref, d.normalized(), plan_goal_) != Status::kOk) return;
  plan_t0_s_ = t_s;
  plan_duration_s_ = remaining;
  plan_held_ = false;
}

void TaskController::StepGlobal(double t_s) noexcept {
  Reference ref;
  Vec3 measured;
  double speed, world_stamp;
  bool fault;
  {
    std::lock_guard<PiMutex> lock(mu_);
    ref = reference_;
    measured = measured_tip_;
    speed = measured_speed_;
    world_stamp = world_stamp_s_;
    fault = arm_fault_;
  }
  FsmInputs in;
  in.t_s = t_s;
  in.start = start_.load(std::memory_order_acquire);
  if (abort_.load(std::memory_order_acquire) && !aborted_.load(std::memory_order_relaxed)) {
    // A task already over (Depart reached, or a safety state retracting) is not aborted: its
    // safety state keeps its own motion.
    const TaskState was = fsm_.state();
    if (!IsSafetyState(was) && !fsm_.completed()) {
      aborted_.store(true, std::memory_order_release);
      char why[96];
      const std::string_view name = ToString(was);
      std::snprintf(why, sizeof why, "aborted: by the operator in %.*s", static_cast<int>(name.size()), name.data());
      fsm_.Enter(TaskState::kNoSolution, t_s, why);
      EnterPhase(TaskState::kNoSolution, t_s, ref.tip_W);  // stand still; finished() from now on
      dtr_active_ = false;
      std::lock_guard<PiMutex> lock(mu_);
      command_phase_seen_ = command_.phase;
      return;
    }
  }
  const TaskState s = fsm_.state();
  if (s == TaskState::kIdle && in.start) {
    // The arm must be enabled and homed before anything is sent to it (CRTK operating_state).
    const OperatingState os = arm_->operating_state();
    if (os != OperatingState::kEnabled || !arm_->homed()) {
      in.arm.ok = false;
      std::snprintf(in.arm.reason.data(), in.arm.reason.size(), "%s",
                    os == OperatingState::kFault      ? "operating_state FAULT"
                    : os == OperatingState::kDisabled ? "operating_state DISABLED (enable it on the console)"
                                                      : "enabled but not homed (home it on the console)");
    }
    // Every goal of the task must be reachable before it starts (paper: No solution otherwise), and
    // the approach pose admissible for the local planner against what perception sees (a fresh
    // map), backed off along the normal if need be (then reachable again).
    const char* names[3] = {"approach pose", "push point", "safe pose"};
    const auto reachable = [&] {
      const Vec3 goals[3] = {approach_W_, push_W_, params_.safe_W};
      for (int g = 0; g < 3 && in.goals.ok; ++g) {
        const Reachability r = arm_->Reachable(goals[g]);
        if (!r.ok) {
          in.goals.ok = false;
          std::snprintf(in.goals.reason.data(), in.goals.reason.size(), "%s: %.140s", names[g], r.reason.data());
        }
      }
    };
    reachable();
    const std::shared_ptr<const WorldSnapshot> w = world_->Latest();
    if (in.goals.ok && w && world_stamp >= 0.0 && t_s - world_stamp <= params_.fsm.perception_timeout_s &&
        AdmitApproach(*w, 0.0, &in.goals) && standoff_m_ > params_.approach_standoff_m) {
      reachable();
    }
  }
  const Vec3 goal = PhaseGoal(s, ref.tip_W);
  in.motion_done = (measured - goal).norm() <= params_.goal_tolerance_m && speed <= params_.settle_speed_mps &&
                   (ref.tip_W - goal).norm() <= 0.5 * params_.goal_tolerance_m;
  in.dtr_status = dtr_active_ ? dtr_report_.status : Status::kOk;
  in.dtr_blocked_cp = dtr_report_.blocked_cp;
  in.ds_status = ref.phase == command_phase_seen_ ? ref.status : Status::kOk;
  in.ds_obstacle_is_tissue = ref.critical_is_tissue;
  in.ds_gap_m = ref.critical_gap_m;
  in.map_age_s = world_stamp >= 0.0 ? t_s - world_stamp : INFINITY;
  in.contact_depth_m = (params_.goal_W - measured).dot(normal_W_);
  in.push_depth_m = params_.push_depth_m;
  in.arm_fault = fault;
  in.goal_distance_m = (measured - goal).norm();
  const Vec3 from_approach = measured - approach_W_;
  in.approach_height_m = from_approach.dot(normal_W_);
  in.approach_lateral_m = (from_approach - in.approach_height_m * normal_W_).norm();
  if (s == TaskState::kRelease && fsm_.yielding()) {
    // Out of the tissue: the measured rod keeps the approach pose's tissue gap from the newest
    // perceived tissue, as the approach pose does (only a yielding Release asks).
    const std::shared_ptr<const WorldSnapshot> w = world_->Latest();
    std::optional<mapping::TissueDistance> ignored;
    in.clear_of_tissue = w && w->scene && world_stamp >= 0.0 && t_s - world_stamp <= params_.fsm.perception_timeout_s &&
                         (measured - rcm_W_).norm() > params_.rcm_exclusion_m && RodKeepsApproachGap(*w, measured, &ignored);
  }
  in.plan_waits_for_instrument = dtr_active_ && plan_held_;
  const bool was_completed = fsm_.completed();
  if (fsm_.Evaluate(in)) {
    if (!IsSafetyState(fsm_.state())) phase_error_[static_cast<std::size_t>(s)] = in.goal_distance_m;
    if (s == TaskState::kAppro && fsm_.state() == TaskState::kAppro) {
      // A re-plan of the approach: the tool could not settle at its approach pose, and the map has
      // seen more since the start (and the tissue breathes). The pose backs off to the lowest one at
      // least 2 mm higher that is admissible on the newest map; none: AdmitApproach leaves it where
      // it is (the guard's second stall ends the phase, naming what blocks it).
      const std::shared_ptr<const WorldSnapshot> w = world_->Latest();
      Reachability ignored;
      if (w) (void)AdmitApproach(*w, standoff_m_ + 0.002, &ignored);
    }
    EnterPhase(fsm_.state(), t_s, ref.tip_W);
    std::lock_guard<PiMutex> lock(mu_);
    command_phase_seen_ = command_.phase;
  } else if (!was_completed && fsm_.completed()) {
    phase_error_[static_cast<std::size_t>(s)] = in.goal_distance_m;
    dtr_active_ = false;
    std::lock_guard<PiMutex> lock(mu_);
    completed_flag_ = true;
    command_.mode = Mode::kStill;
    shared_path_count_ = 0;
    ++command_.phase;
    command_phase_seen_ = command_.phase;
  }
  if (dtr_active_) UpdateGlobalPlan(t_s, ref.tip_W);
}

double ApproachSpeedLimit(double tissue_gap_m, const TaskControllerParams& p) noexcept {
  const double brake = std::max(tissue_gap_m - 0.5 * p.near_tissue_m, 0.0), v_c = p.contact_speed_mps;
  return std::min(p.free_speed_mps, std::sqrt(v_c * v_c + 2.0 * p.approach_decel_mps2 * brake));
}

void TaskController::StepLocal(double t_s) noexcept {
  Command c;
  std::size_t n_obs;
  {
    std::lock_guard<PiMutex> lock(mu_);
    c = command_;
    n_obs = shared_ds_count_;
    std::copy_n(shared_ds_.begin(), n_obs, ds_obstacles_.begin());
  }
  shared_count_at_step_ = n_obs;  // obstacles past these are tissue
  Status status = Status::kOk;
  bool critical_is_tissue = false;
  double critical_gap = INFINITY;
  if (c.phase != local_phase_) {
    local_phase_ = c.phase;
    if (c.mode == Mode::kSpline || c.mode == Mode::kStraight) local_.Reset(t_s, local_tip_, Vec3::Zero(), c.target);
    // Withdrawing for an instrument (yield) leaves the contact speed once out of the tissue (below).
    local_.SetSpeedLimit(IsContactState(c.state) ? params_.contact_speed_mps : params_.free_speed_mps);
    // In contact (Push, Hold, Release) the push depth bounds the tip, evasions included.
    if (IsContactState(c.state)) {
      local_.SetDepthLimit(params_.goal_W, normal_W_, params_.push_depth_m);
    } else {
      local_.ClearDepthLimit();
    }
  }
  switch (c.mode) {
    case Mode::kStill:
      local_.Stop();  // the reference holds: shaping restarts from rest
      break;
    case Mode::kRetract: {
      local_.Stop();
      // Z-emergency: along the tool axis towards the RCM, never past retract_distance_m from it.
      const Vec3 d = local_tip_ - rcm_W_;
      const double len = d.norm();
      if (len > params_.retract_distance_m) {
        local_tip_ = rcm_W_ + d * (std::max(params_.retract_distance_m, len - params_.retract_speed_mps * kLocalDt) / len);
      }
      break;
    }
    case Mode::kSpline:
    case Mode::kStraight: {
      const planning::ControlPointTarget& cur = local_.target();
      if (cur.time_s != c.target.time_s || cur.position != c.target.position || cur.velocity != c.target.velocity) {
        local_.SetTarget(c.target);
      }
      // Tissue enters the DS layer as its closest point to the rod (a zero-size capsule). A yield's
      // withdrawal is in the tissue (no obstacle there) but keeps its speed limit: the contact
      // speed until it is out, then the same braking curve (the DS barrier may exceed it for an
      // instrument closing faster).
      if ((c.tissue_is_obstacle || c.yielding) && n_obs < ds_obstacles_.size()) {
        const std::shared_ptr<const WorldSnapshot> w = world_->Latest();
        if (w && w->scene) {
          const Vec3 d = local_tip_ - rcm_W_;
          const double len = d.norm();
          const Vec3 from = len > params_.rcm_exclusion_m ? Vec3(rcm_W_ + d * (params_.rcm_exclusion_m / len)) : local_tip_;
          const Capsule rod{{from, local_tip_}, 0.0};
          const std::optional<mapping::TissueDistance> td = w->scene->DistanceToTissue(rod, params_.tissue_influence_m);
          // Near the tissue the contact speed, and a braking curve to it (TaskControllerParams).
          const double gap = td ? td->distance_m - params_.local.ds.tool_radius_m : INFINITY;  // (rod of radius 0)
          local_.SetSpeedLimit(ApproachSpeedLimit(gap, params_));
          if (td && c.tissue_is_obstacle) {
            planning::DsObstacle& o = ds_obstacles_[n_obs++];
            o.capsule = {{td->tissue_point_W, td->tissue_point_W}, 0.0};
            o.motion = planning::DsObstacle::Motion::kEndpoints;
            o.velocity_a = o.velocity_b = Vec3::Zero();
          }
        }
      }
      status = local_.Step(rcm_W_, std::span<const planning::DsObstacle>(ds_obstacles_.data(), n_obs), kLocalDt, &ds_out_);
      local_tip_ = local_.tip();
      if (ds_out_.closest_obstacle >= 0 && static_cast<std::size_t>(ds_out_.closest_obstacle) < ds_out_.obstacles.size()) {
        critical_is_tissue = static_cast<std::size_t>(ds_out_.closest_obstacle) >= shared_count_at_step_;
        critical_gap = ds_out_.obstacles[static_cast<std::size_t>(ds_out_.closest_obstacle)].gap_m;
      }
      break;
    }
  }
  if (planned_.size() < planned_.capacity()) planned_.push_back({t_s, local_tip_, c.state, status});
  std::lock_guard<PiMutex> lock(mu_);
  reference_ = {local_tip_, status, c.phase, critical_is_tissue, critical_gap};
}

void TaskController::StepArm(double t_s) noexcept {
  Vec3 tip;
  TaskState s;
  Mat3 R_measured;
  {
    std::lock_guard<PiMutex> lock(mu_);
    tip = reference_.tip_W;
    s = command_.state;
    R_measured = measured_R_;
  }
  // Set-points flow once the task has left Idle with a ready arm (a refused task sends none).
  if (s != TaskState::kIdle && s != TaskState::kNoSolution) commanding_ = true;
  Status cmd = Status::kOk;
  if (aborted_.load(std::memory_order_acquire)) {
    // After an abort the arm is sent the pose it was measured at then, and nothing else.
    if (!holding_) {
      holding_ = true;
      CartesianState m0;
      if (arm_->measured_cp(t_s, &m0)) {
        hold_pose_ = m0.T_W_tip;
        hold_pose_.linear() = ShaftOrientation(rcm_W_, hold_pose_.translation(), hold_pose_.linear());
      } else {
        commanding_ = false;  // no measurement to hold: send nothing, the arm keeps its own set-point
      }
    }
    if (commanding_) cmd = arm_->servo_cp(t_s, hold_pose_);
    hold_sent_.store(true, std::memory_order_release);
  } else if (commanding_) {
    // A full pose (CRTK): z along the shaft, RCM → tip, the roll held or set by the task.
    Pose3 goal = Pose3::Identity();
    goal.translation() = tip;
    goal.linear() = params_.roll_rad ? ShaftOrientationWithRoll(rcm_W_, tip, *params_.roll_rad)
                                     : ShaftOrientation(rcm_W_, tip, R_measured);
    cmd = arm_->servo_cp(t_s, goal);
  }
  CartesianState m;
  const bool ok = arm_->measured_cp(t_s, &m);
  const bool fault = !ok || arm_->operating_state() == OperatingState::kFault;
  if (executed_.size() < executed_.capacity()) {
    executed_.push_back({t_s, ok ? Vec3(m.T_W_tip.translation()) : Vec3::Constant(NAN), s, cmd});
  }
  std::lock_guard<PiMutex> lock(mu_);
  if (ok) {
    const Vec3 p = m.T_W_tip.translation();
    const double dt = m.stamp_s - measured_stamp_s_;
    measured_speed_ = dt > 0.0 ? (p - measured_tip_).norm() / dt : measured_speed_;
    measured_tip_ = p;
    measured_R_ = m.T_W_tip.linear();
    measured_stamp_s_ = m.stamp_s;
  }
  arm_fault_ = fault;
}

}  // namespace trocar::control
