#include "psm_model.hpp"

#include "closed_loop.hpp"
#include "run_outputs.hpp"
#include "trocar/datasets/synthetic_scene.hpp"

namespace trocar::roslink {

std::string DefaultArmFile() { return std::string(TROCAR_DATA_DIR) + "/dvrk/kinematic_PSM.json"; }
std::string DefaultToolFile() { return std::string(TROCAR_DATA_DIR) + "/dvrk/tool_LARGE_NEEDLE_DRIVER_400006.json"; }

std::unique_ptr<control::SimulatedRcmArm> MakePsm(const std::string& arm_file, const std::string& tool_file,
                                                  Vec3 trocar_W, Vec3 goal_W, Vec3 tip0_W, double latency_s,
                                                  const std::string& who) {
  const datasets::Scenario sc = datasets::DefaultScenario();
  if (!trocar_W.allFinite()) trocar_W = sc.instruments[0].trocar_W;
  if (!goal_W.allFinite()) goal_W = sc.task.goal_W;
  if (!tip0_W.allFinite()) tip0_W = datasets::SyntheticRenderer(sc).ScriptedStates(0.0)[0].tip_W;
  return cli::MakeSimulatedPsm(arm_file, tool_file, trocar_W, goal_W, tip0_W, latency_s, who);
}

PlannerRunSummary RunPlannerLoop(control::ArmPort* arm, const std::string& out_dir, double max_duration_s) {
  cli::ClosedLoopOptions o;
  o.scenario = datasets::DefaultScenario();
  o.arm_file = DefaultArmFile();
  o.tool_file = DefaultToolFile();
  o.clock = control::ClockMode::kWall;
  o.external_arm = arm;
  o.max_duration_s = max_duration_s;
  o.slack_s = 60.0;  // a real arm on a shared machine: waits behind the surgeon's tool are longer
  const cli::ClosedLoopResult r = cli::RunClosedLoop(o);
  const nlohmann::json m = cli::WriteClosedLoopOutputs(out_dir, o, r, "wall");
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

}  // namespace trocar::roslink
