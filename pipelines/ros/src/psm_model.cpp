#include "psm_model.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <optional>

#include "node_parts.hpp"

#include "trocar/datasets/simulated_endoscope.hpp"
#include "trocar/datasets/synthetic_scene.hpp"
#include "trocar/runtime/closed_loop.hpp"
#include "trocar/runtime/psm.hpp"
#include "trocar/runtime/run_record.hpp"
#include "trocar/runtime/scenario_yaml.hpp"
#include "trocar/runtime/simulated_run.hpp"
#include "trocar/runtime/task.hpp"

namespace trocar::roslink {

std::string DefaultArmFile() { return runtime::DefaultArmFile().string(); }
std::string DefaultToolFile() { return runtime::DefaultToolFile().string(); }

Vec3 ScenarioTrocar() {
  const datasets::Scenario sc = datasets::DefaultScenario();
  return sc.instruments[datasets::CommandedIndex(sc, "scenario")].trocar_W;
}
Vec3 ScenarioGoal() { return datasets::DefaultScenario().task.goal_W; }
Pose3 ScenarioCameraPose() { return datasets::SyntheticRenderer(datasets::DefaultScenario()).T_W_C(); }

std::unique_ptr<control::SimulatedRcmArm> MakePsm(const std::string& arm_file, const std::string& tool_file,
                                                  Vec3 trocar_W, Vec3 goal_W, Vec3 tip0_W, double latency_s,
                                                  const std::string& who) {
  const datasets::Scenario sc = datasets::DefaultScenario();
  if (!trocar_W.allFinite()) trocar_W = ScenarioTrocar();
  if (!goal_W.allFinite()) goal_W = sc.task.goal_W;
  if (!tip0_W.allFinite()) tip0_W = datasets::SimulatedEndoscope(sc).first_tip_W();
  return runtime::MakeSimulatedPsm(arm_file, tool_file, trocar_W, goal_W, tip0_W, latency_s, who);
}

namespace {

// The planner node's loop: the built-in scenario's task on the wall clock (a real arm on a shared
// machine: waits behind the surgeon's tool are longer than the demo's 15 s of slack).
runtime::LoopSettings PlannerSettings(double max_duration_s) {
  runtime::LoopSettings s;
  s.clock = control::ClockMode::kWall;
  s.max_duration_s = max_duration_s;
  s.slack_s = 60.0;
  return s;
}

// The display of the plan and the tool (the measured tip `tip_W`), its trail grown in `view`.
void Display(const runtime::CommandedTask& task, const control::TaskController& c, const Vec3& tip_W,
             PlanDisplay* view, const std::function<void(const PlanDisplay&)>& show) {
  constexpr std::size_t kTrail = 5 * 60 * 5;  // 5 min at 5 Hz
  control::TaskController::PlanView plan;
  c.CurrentPlan(&plan);
  view->state = control::ToString(plan.state);
  view->rcm_W = task.trocar_W;
  view->tip_W = tip_W;
  view->shaft_radius_m = task.shaft_radius_m;
  view->reference_tip_W = plan.reference_tip_W;
  view->path_W = std::move(plan.path_W);
  view->approach_W = plan.approach_W, view->push_W = plan.push_W, view->safe_W = plan.safe_W;
  if (view->trail_W.size() == kTrail) view->trail_W.erase(view->trail_W.begin());
  view->trail_W.push_back(tip_W);
  show(*view);
}

// The loop's hooks for a caller's callbacks: state changes, 5 Hz feedback (the phase's progress,
// the least clearances to the perceived world in `mailbox`) and display, and the abort poll.
runtime::LoopHooks HooksFor(const TaskRunCallbacks& cb, const runtime::CommandedTask& task, control::ArmPort* arm,
                            control::WorldMailbox* mailbox) {
  runtime::LoopHooks h;
  if (cb.on_state) h.on_state = [cb](control::TaskState s) { cb.on_state(std::string(control::ToString(s))); };
  h.status = [cb, task, arm, mailbox, least_instruments = double{INFINITY}, least_tissue = double{INFINITY},
              ticks = 0L, view = PlanDisplay{}](double t, control::TaskController& c) mutable {
    if (cb.abort_requested && cb.abort_requested()) c.Abort();
    if (ticks++ % 4 != 0 || (!cb.on_feedback && !cb.on_plan)) return;
    runtime::FrameRecord rec;
    control::CartesianState m;
    const bool measured = arm->measured_cp(t, &m);
    if (measured) rec.tip_W = m.T_W_tip.translation();
    if (cb.on_plan && measured) Display(task, c, rec.tip_W, &view, cb.on_plan);
    if (!cb.on_feedback) return;
    const std::shared_ptr<const control::WorldSnapshot> w = mailbox ? mailbox->Latest() : nullptr;
    if (w) runtime::MeasureClearances(task, nullptr, w.get(), &rec);
    least_instruments = std::min(least_instruments, rec.clearance_instruments_m);
    least_tissue = std::min(least_tissue, rec.clearance_tissue_m);
    const control::TaskState s = c.state();
    const double nominal = s == control::TaskState::kAppro ? task.task.appro_s : s == control::TaskState::kPush ? task.task.push_s
                           : s == control::TaskState::kHold ? task.task.hold_s : s == control::TaskState::kRelease ? task.task.release_s
                           : s == control::TaskState::kDepart ? task.task.depart_s : 0.0;
    const double progress = nominal > 0.0 ? std::clamp((t - c.fsm().entered_at_s()) / nominal, 0.0, 1.0) : 0.0;
    cb.on_feedback(std::string(control::ToString(s)), progress, least_instruments, least_tissue);
  };
  return h;
}

PlannerRunSummary Summarize(const runtime::ClosedLoopResult& r) {
  PlannerRunSummary s;
  s.final_state = control::ToString(r.final_state);
  s.completed = r.completed;
  for (const auto& t : r.transitions) s.states_visited.emplace_back(control::ToString(t.to));
  if (!r.transitions.empty()) s.last_reason = r.transitions.back().reason.data();
  s.clearance_instruments_m = r.min_clearance_instruments_m;
  s.clearance_tissue_m = r.min_clearance_tissue_free_m;
  s.goal_error_m = r.goal_error_m;
  for (const auto& l : r.loops) {
    if (!l.best_effort) s.deadline_misses += l.misses;
  }
  return s;
}

}  // namespace

std::string TaskArm(const std::string& task_file) { return runtime::LoadTask(task_file).arm; }

namespace {

// The built-in scenario's set-up with a task file's task; a task that names no commanded
// instrument commands the scenario's (the one this node's arm holds).
datasets::Scenario ScenarioWithTask(const std::string& task_file) {
  datasets::Scenario sc = datasets::DefaultScenario();
  if (task_file.empty()) return sc;
  datasets::TaskSpec t = runtime::LoadTask(task_file);
  if (t.commanded_instrument.empty()) t.commanded_instrument = sc.task.commanded_instrument;
  if (t.target_organ.empty()) t.target_organ = sc.task.target_organ;
  sc.task = t;
  return sc;
}

}  // namespace

PlannerRunSummary RunPlannerLoop(control::ArmPort* arm, const std::string& out_dir, double max_duration_s,
                                 const std::string& task_file, const TaskRunCallbacks& callbacks) {
  runtime::SimulatedRunOptions o;
  o.scenario = ScenarioWithTask(task_file);
  o.loop = PlannerSettings(max_duration_s);
  o.external_arm = arm;
  const runtime::CommandedTask task = runtime::TaskFromScenario(o.scenario, "scenario");
  const runtime::ClosedLoopResult r = runtime::RunSimulated(o, HooksFor(callbacks, task, arm, nullptr));
  runtime::WriteRunRecord(out_dir, r, "wall");
  return Summarize(r);
}

PlannerRunSummary RunPlannerOnTopics(control::ArmPort* arm, TopicWorld* world, const std::string& out_dir,
                                     double max_duration_s, const TaskRunCallbacks& callbacks,
                                     const std::string& task_file) {
  const datasets::Scenario sc = ScenarioWithTask(task_file);
  const runtime::CommandedTask task = runtime::TaskFromScenario(sc, task_file.empty() ? "scenario" : task_file);
  runtime::LoopSettings settings = PlannerSettings(max_duration_s);
  settings.keep_frame_every = 0;
  const double map_resolution_m = runtime::FrontEndOptions{}.map_resolution_m;
  runtime::ClosedLoop loop(task, runtime::TaskParamsFor(task, map_resolution_m), world->mailbox(), arm, settings);
  runtime::LoopHooks hooks = HooksFor(callbacks, task, arm, world->mailbox());
  hooks.final_map_bt = [world] { return world->last_map_bt(); };
  world->StartClock();
  const runtime::ClosedLoopResult res = loop.Run(hooks);
  const std::vector<double> ms = world->map_update_ms();
  nlohmann::json update = runtime::QuantileSummary(ms);
  update["maps"] = ms.size();
  runtime::WriteRunRecord(out_dir, res, "wall",
                          {{"world", "topics"}, {"world_snapshots", world->snapshots()},
                           {"world_map_update_ms", update}, {"world_voxels", world->voxels()}});
  PlannerRunSummary s = Summarize(res);
  s.clearance_instruments_m = s.clearance_tissue_m = NAN;  // the simulator's to measure
  return s;
}

}  // namespace trocar::roslink
