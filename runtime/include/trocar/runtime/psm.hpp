#pragma once
// The simulated dVRK PSM of the commanded tool, and trocar's shipped dVRK kinematics.

#include <filesystem>
#include <memory>
#include <string>

#include "trocar/common/types.hpp"
#include "trocar/control/arm.hpp"

namespace trocar::runtime {

/// trocar's shipped dVRK PSM and tool files (datasets/dvrk).
std::filesystem::path DefaultArmFile();
std::filesystem::path DefaultToolFile();

/// The simulated dVRK PSM of the commanded tool: its base at the trocar, turned so that the shaft
/// at zero yaw and pitch points at the goal (the set-up joints place it so in the operating room),
/// its tip first at `tip0_W`. Throws ConfigError naming `who` when that tip is outside the
/// workspace.
std::unique_ptr<control::SimulatedRcmArm> MakeSimulatedPsm(const std::filesystem::path& arm_file,
                                                           const std::filesystem::path& tool_file,
                                                           const Vec3& trocar_W, const Vec3& goal_W,
                                                           const Vec3& tip0_W, double latency_s,
                                                           const std::string& who);

}  // namespace trocar::runtime
