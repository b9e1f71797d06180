#pragma once

#include <filesystem>

/// trocar's outputs as a ROS 1 bag (header free of ROS: included by C++20 code).
namespace trocar::roslink {

/// What WriteOutputBag wrote.
struct OutputBagCounts {
  long frames = 0;       ///< frames/NNNNNN/ folders read
  long depth = 0;        ///< /trocar/depth images
  long instruments = 0;  ///< /trocar/instruments MarkerArrays
  long planned = 0, executed = 0, transitions = 0;
};

/// Writes the outputs of a `trocar offline` (or `demo`) run folder as a bag viewable in RViz or
/// Foxglove, stamped `t0_s` + the run's times:
///   /trocar/depth           sensor_msgs/Image 32FC1 (m, NaN unknown), frame endoscope_left, per frame
///   /trocar/rcm_depth_map   sensor_msgs/Image 32FC1, the RCM depth map of each frame (DESIGN.md)
///   /trocar/instruments     visualization_msgs/MarkerArray, the tracked capsules (trocar → tip), frame world
///   /trocar/planned_tip     geometry_msgs/PoseStamped per 200 Hz sample (trajectory_planned.csv)
///   /trocar/executed_tip    geometry_msgs/PoseStamped per 20 Hz sample (trajectory_executed.csv)
///   /trocar/paths           visualization_msgs/MarkerArray, both paths as line strips (once, at the end)
///   /trocar/fsm_state       std_msgs/String "FROM -> TO: reason" per transition (fsm_transitions.csv)
/// Files a run did not write are left out. Written to a temporary file and renamed. Throws
/// trocar::ConfigError naming the file for a malformed one.
OutputBagCounts WriteOutputBag(const std::filesystem::path& run_dir, const std::filesystem::path& bag, double t0_s = 1.0);

}  // namespace trocar::roslink
