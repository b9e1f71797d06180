#include "psm_model.hpp"

#include "closed_loop.hpp"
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

}  // namespace trocar::roslink
