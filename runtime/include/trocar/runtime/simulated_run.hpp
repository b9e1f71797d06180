#pragma once
// The closed loop on the synthetic scene (`trocar demo`, the online job's simulated source, the
// planner node's in-process world): the scene is rendered, perceived, mapped and planned for, and
// the arm moves the commanded instrument, which appears in the next rendered frame.

#include <filesystem>
#include <optional>

#include "trocar/control/arm.hpp"
#include "trocar/datasets/synthetic_scene.hpp"
#include "trocar/runtime/closed_loop.hpp"
#include "trocar/runtime/psm.hpp"
#include "trocar/runtime/sources.hpp"

namespace trocar::runtime {

struct SimulatedRunOptions {
  datasets::Scenario scenario = datasets::DefaultScenario();
  std::filesystem::path arm_file = DefaultArmFile(), tool_file = DefaultToolFile();  ///< dVRK PSM and tool
  LoopSettings loop;
  /// The commanded instrument's arm: null, the run's own simulated PSM; else this port (a dVRK
  /// over ROS), whose measured tip the camera renders.
  control::ArmPort* external_arm = nullptr;
  int working_width = 320;  ///< Stereo matching width [px]
  /// Width the endoscope is rendered at [px] (0: the working width). The simulator shares the
  /// machine with the loop it feeds: rendering at the working width gives the matcher the same
  /// pixels for a quarter of a 640-px render (docs/control.md).
  int render_width = 0;
  /// Tissue map voxel edge: matched to the stereo depth error at 320 px (~2.6 mm median on the
  /// scenario), a quarter of the 1 mm map's integration and scene cost (docs/control.md).
  double map_resolution_m = 0.002;
  double latency_s = 0.02;  ///< Arm command latency
  SimulatedFaults faults;
  std::optional<Vec3> goal_W;  ///< Overrides the task's goal (unreachable-goal tests)
};

/// Runs the closed loop on the scenario.
ClosedLoopResult RunSimulated(const SimulatedRunOptions& options, const LoopHooks& hooks = {});

}  // namespace trocar::runtime
