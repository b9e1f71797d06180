#pragma once

#include <filesystem>

#include "trocar/common/dh_chain.hpp"

/// The dVRK's arm and instrument descriptions (jhu-dvrk/sawIntuitiveResearchKit `share/`, as in
/// ../shared/data/dvrk/): JSON with // and /* */ comments, a "DH" block of joints in the modified
/// convention (`alpha`, `A`, `theta`, `D`, `type` revolute|prismatic, `offset`, `qmin`, `qmax`)
/// and, in a tool file, a 4 × 4 `tooltip_offset`.
namespace trocar::datasets {

/// The arm's joints (e.g. kinematic_PSM.json: yaw, pitch, insertion about the RCM), then the
/// tool's (e.g. tool_LARGE_NEEDLE_DRIVER_400006.json: roll, wrist pitch, wrist yaw), then the
/// tool's tooltip_offset. Throws trocar::ConfigError naming the file and the key.
[[nodiscard]] DhChain ReadDvrkArmWithTool(const std::filesystem::path& arm_json,
                                          const std::filesystem::path& tool_json);

}  // namespace trocar::datasets
