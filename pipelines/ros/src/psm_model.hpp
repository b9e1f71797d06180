#pragma once

#include <memory>
#include <string>

#include "trocar/control/arm.hpp"

namespace trocar::roslink {

/// The commanded PSM of a closed-loop set-up (trocar/cli MakeSimulatedPsm): the dVRK files, its
/// base at the trocar turned towards the goal, its tip first at `tip0_W`. For the nodes, which
/// are C++17 (ROS 1) and so cannot include the closed loop's C++20 headers. A non-finite vector
/// takes the built-in scenario's value (its commanded instrument's trocar and first tip, its
/// task goal). Throws InputError naming `who`.
std::unique_ptr<control::SimulatedRcmArm> MakePsm(const std::string& arm_file, const std::string& tool_file,
                                                  Vec3 trocar_W, Vec3 goal_W, Vec3 tip0_W, double latency_s,
                                                  const std::string& who);

/// trocar's shipped dVRK PSM and tool files.
std::string DefaultArmFile();
std::string DefaultToolFile();

}  // namespace trocar::roslink
