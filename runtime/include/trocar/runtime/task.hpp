#pragma once
// The commanded tool's task and everything the loop derives from it: the controller's parameters,
// the commanded tool's RCM depth-map spec and the perception front end's parameters. One
// derivation each, shared by every job (demo, offline, online, the ROS nodes).

#include <filesystem>
#include <string>

#include "trocar/common/camera.hpp"
#include "trocar/common/types.hpp"
#include "trocar/control/task_controller.hpp"
#include "trocar/control/world_model.hpp"
#include "trocar/datasets/sequence.hpp"
#include "trocar/datasets/synthetic_scene.hpp"
#include "trocar/mapping/depth_map.hpp"

namespace trocar::runtime {

/// The commanded tool's set-up and task, in W.
struct CommandedTask {
  std::string name;
  std::string source;  ///< Where it came from: a scenario file, or "derived from frame N"
  Pose3 T_W_C = Pose3::Identity();  ///< The endoscope's left camera
  Vec3 trocar_W = Vec3::Zero();
  Vec3 tip0_W = Vec3::Zero();       ///< The commanded tip at the start
  double shaft_radius_m = 0.004;
  datasets::TaskSpec task;
  int commanded_label = 0;  ///< The commanded instrument's label in a recording's ground truth (0: none)
};

/// The task of a scenario's commanded instrument. The tool starts at the recorded commanded
/// instrument's tip in `f0` where that frame has it (a `trocar sim render` recording), else 4 cm
/// inside its trocar towards the goal (a simulated run sets it to the scripted tip at t = 0).
/// Throws ConfigError naming `source` when the task names no instrument.
CommandedTask TaskFromScenario(const datasets::Scenario& sc, const std::string& source,
                               const datasets::StereoFrame* f0 = nullptr);

/// The task of a sequence: `task_file` (a scenario YAML) if given, else the sequence's own
/// scenario.yaml (a `trocar sim render` recording), else derived from its first frame `f0`
/// (docs/control.md). A task file (scenario_yaml.hpp) as `task_file` replaces the task of the
/// set-up found the same way. Throws ConfigError naming the file or the frame.
CommandedTask TaskForSequence(const std::filesystem::path& task_file, const std::filesystem::path& sequence,
                              int working_width, const StereoCalibration& calib, const datasets::StereoFrame& f0);

/// The task controller's parameters for `task` on a tissue map of this resolution.
control::TaskControllerParams TaskParamsFor(const CommandedTask& task, double map_resolution_m);

/// The controller's RCM depth map of the commanded tool (`tp.map` centred on the trocar, its axis
/// towards the goal, the shaft's radius): what the planners and every display of it cast.
mapping::DepthMapSpec CommandedDepthMapSpec(const control::TaskControllerParams& tp, const CommandedTask& task);

/// How a job's perception front end is set up.
struct FrontEndOptions {
  int working_width = 320;        ///< Stereo matching width [px]
  double map_resolution_m = 0.002;
  /// The stereo self-check runs in a loop of its own (real-time loops), not every 30th frame.
  bool self_check_loop = true;
  /// A sequence of one frame (a keyframe) has no second view to confirm a voxel: one hit makes it.
  bool single_frame = false;
  /// Recognise the commanded instrument in the images by its trocar (a recording, whose
  /// commanded tool was not driven by this run's arm).
  bool commanded_by_trocar = false;
  /// The pixel-locking correction of the stereo matcher and the confidence-weighted map hits
  /// (docs/perception.md, docs/mapping.md), in every loop. They were off in the loops that drive
  /// an arm among instruments until the tracks kept an instrument passing behind the tool or out
  /// of view (issue 19): with both and those tracks the closed-loop suite completed 23 of 25
  /// scenes [20 without them] and 39 of the 50 + 1 [35], with 0 [0] and 1 [1] true collisions,
  /// executed path median 1.64 [1.92] and 1.80 [2.08] × nominal (docs/mapping.md). Off: the
  /// matcher's and the map's plain behaviour, for comparison.
  bool refined_depth = true;
};
control::WorldModelParams FrontEndParams(const FrontEndOptions& o, const CommandedTask& task);

}  // namespace trocar::runtime
