#include "trocar/runtime/psm.hpp"

#include <algorithm>
#include <vector>

#include "trocar/common/dh_chain.hpp"
#include "trocar/common/status.hpp"
#include "trocar/datasets/dvrk_io.hpp"

namespace trocar::runtime {

std::filesystem::path DefaultArmFile() { return std::filesystem::path(TROCAR_DATA_DIR) / "dvrk" / "kinematic_PSM.json"; }
std::filesystem::path DefaultToolFile() {
  return std::filesystem::path(TROCAR_DATA_DIR) / "dvrk" / "tool_LARGE_NEEDLE_DRIVER_400006.json";
}

std::unique_ptr<control::SimulatedRcmArm> MakeSimulatedPsm(const std::filesystem::path& arm_file,
                                                           const std::filesystem::path& tool_file,
                                                           const Vec3& trocar, const Vec3& goal_W,
                                                           const Vec3& tip0, double latency_s,
                                                           const std::string& who) {
  const DhChain chain = datasets::ReadDvrkArmWithTool(arm_file, tool_file);
  std::vector<double> qz(chain.size(), 0.0);
  qz[2] = std::clamp(0.1, chain.joints()[2].q_min, chain.joints()[2].q_max);
  control::SimulatedRcmArmParams ap;
  ap.chain = chain;
  ap.T_W_base.setIdentity();
  ap.T_W_base.translation() = trocar;
  ap.T_W_base.linear() = Eigen::Quaterniond::FromTwoVectors(chain.T_base_tip(qz).translation().normalized(),
                                                            (goal_W - trocar).normalized())
                             .toRotationMatrix();
  ap.latency_s = latency_s;
  control::JointState hint, q0js;
  hint.size = chain.size();
  for (std::size_t i = 0; i < chain.size(); ++i) hint.position[i] = qz[i];
  control::Reachability why;
  if (control::SimulatedRcmArm(ap, qz, 0.0).InverseKinematics(tip0, hint, &q0js, &why) != Status::kOk) {
    throw ConfigError(who + ": its first tip is outside the PSM's workspace: " + why.reason.data());
  }
  std::vector<double> q0(q0js.position.begin(), q0js.position.begin() + static_cast<long>(chain.size()));
  return std::make_unique<control::SimulatedRcmArm>(ap, q0, 0.0);
}

}  // namespace trocar::runtime
