#include "psm_model.hpp"

#include <chrono>
#include <cmath>
#include <optional>

#include "node_parts.hpp"

#include "closed_loop.hpp"
#include "run_outputs.hpp"
#include "trocar/datasets/synthetic_scene.hpp"

namespace trocar::roslink {

std::string DefaultArmFile() { return std::string(TROCAR_DATA_DIR) + "/dvrk/kinematic_PSM.json"; }
std::string DefaultToolFile() { return std::string(TROCAR_DATA_DIR) + "/dvrk/tool_LARGE_NEEDLE_DRIVER_400006.json"; }

Vec3 ScenarioTrocar() {
  const datasets::Scenario sc = datasets::DefaultScenario();
  return sc.instruments[cli::CommandedIndex(sc, "scenario")].trocar_W;
}
Vec3 ScenarioGoal() { return datasets::DefaultScenario().task.goal_W; }
Pose3 ScenarioCameraPose() { return datasets::SyntheticRenderer(datasets::DefaultScenario()).T_W_C(); }

std::unique_ptr<control::SimulatedRcmArm> MakePsm(const std::string& arm_file, const std::string& tool_file,
                                                  Vec3 trocar_W, Vec3 goal_W, Vec3 tip0_W, double latency_s,
                                                  const std::string& who) {
  const datasets::Scenario sc = datasets::DefaultScenario();
  if (!trocar_W.allFinite()) trocar_W = ScenarioTrocar();
  if (!goal_W.allFinite()) goal_W = sc.task.goal_W;
  if (!tip0_W.allFinite()) tip0_W = cli::SimulatedEndoscope(sc).first_tip_W();
  return cli::MakeSimulatedPsm(arm_file, tool_file, trocar_W, goal_W, tip0_W, latency_s, who);
}

namespace {

// The closed loop of the planner node: the built-in scenario on the wall clock, the arm through
// `arm` (a real arm on a shared machine: waits behind the surgeon's tool are longer than the
// demo's 15 s of slack).
cli::ClosedLoopOptions PlannerOptions(control::ArmPort* arm, double max_duration_s) {
  cli::ClosedLoopOptions o;
  o.scenario = datasets::DefaultScenario();
  o.arm_file = DefaultArmFile();
  o.tool_file = DefaultToolFile();
  o.clock = control::ClockMode::kWall;
  o.external_arm = arm;
  o.max_duration_s = max_duration_s;
  o.slack_s = 60.0;
  return o;
}

PlannerRunSummary Summarize(const cli::ClosedLoopResult& r) {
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

PlannerRunSummary RunPlannerLoop(control::ArmPort* arm, const std::string& out_dir, double max_duration_s) {
  const cli::ClosedLoopOptions o = PlannerOptions(arm, max_duration_s);
  const cli::ClosedLoopResult r = cli::RunClosedLoop(o);
  cli::WriteClosedLoopOutputs(out_dir, o, r, "wall");
  return Summarize(r);
}

PlannerRunSummary RunPlannerOnTopics(control::ArmPort* arm, TopicWorld* world, const std::string& out_dir,
                                     double max_duration_s, const std::function<void(const std::string&)>& on_state) {
  const auto wall0 = std::chrono::steady_clock::now();
  cli::ClosedLoopOptions o = PlannerOptions(arm, max_duration_s);
  o.keep_frame_every = 0;
  const datasets::Scenario& sc = o.scenario;
  const double shaft_radius_m = sc.instruments[cli::CommandedIndex(sc, "scenario")].shaft_radius_m;
  control::TaskController controller(cli::TaskParamsFor(sc.task, shaft_radius_m, o.map_resolution_m), arm,
                                     world->mailbox());
  cli::ClosedLoopResult res = cli::StartResult(controller, sc.task);
  control::Scheduler sched;
  res.realtime_memory = control::PrepareRealtimeMemory();
  cli::AddPlannerLoops(&sched, &controller, o.start_delay_s, true);
  // The state is compared as the enum: only a change builds a string and publishes.
  std::optional<control::TaskState> last;
  sched.AddLoop("status", 0.05, [&](double) {
    const control::TaskState s = controller.state();
    if (s == last) return;
    last = s;
    if (on_state) on_state(std::string(control::ToString(s)));
  }, {.nice = 10, .best_effort = true});
  world->StartClock();
  sched.Run(control::ClockMode::kWall, cli::RunDuration(o, sc.task), [&] { return controller.finished(); });
  if (on_state) on_state(std::string(control::ToString(controller.state())));
  cli::CollectRunResult(sched, controller, world->last_map_bt(), wall0, &res);
  const std::vector<double> ms = world->map_update_ms();
  nlohmann::json update = cli::QuantileSummary(ms);
  update["maps"] = ms.size();
  cli::WriteClosedLoopOutputs(out_dir, o, res, "wall",
                              {{"world", "topics"}, {"world_snapshots", world->snapshots()},
                               {"world_map_update_ms", update}, {"world_voxels", world->voxels()}});
  PlannerRunSummary s = Summarize(res);
  s.clearance_instruments_m = s.clearance_tissue_m = NAN;  // the simulator's to measure
  return s;
}

}  // namespace trocar::roslink
