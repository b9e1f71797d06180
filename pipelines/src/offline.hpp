#pragma once
// `trocar offline`: a recorded stereo sequence through the perception–mapping front end, one frame
// at a time, with the commanded tool's task planned against what was perceived (the planners and
// the simulated PSM on the simulated clock). Every frame's outputs are kept in their own folder
// and the front end's state is checkpointed, so that a rerun resumes where a run stopped.

#include <nlohmann/json.hpp>

#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "closed_loop.hpp"
#include "trocar/datasets/sequence.hpp"
#include "trocar/datasets/synthetic_scene.hpp"

namespace trocar::cli {

struct OfflineOptions {
  std::filesystem::path sequence;     ///< What OpenAnySequence opens (sequences.hpp)
  std::filesystem::path calibration;  ///< Empty: the sequence's own
  std::filesystem::path out;
  /// A scenario YAML whose endoscope pose, commanded instrument and task set up the run; empty:
  /// the sequence's `scenario.yaml` (a `trocar sim render` recording), else a task derived from
  /// the first frame (docs/control.md).
  std::filesystem::path task_file;
  std::filesystem::path arm_file, tool_file;  ///< dVRK PSM and tool kinematics
  int working_width = 640;     ///< Stereo matching width [px]
  double latency_s = 0.02;     ///< Arm command latency
  double start_delay_s = 0.5;  ///< The task starts once the map has seen this much
  int overlay_every = 10;      ///< Every this many frames a left frame with overlays is kept
  int checkpoint_every = 1;    ///< The front end's state is saved every this many frames
  long max_frames = -1;        ///< Read at most this many frames (< 0: all)
  bool restart = false;        ///< Discard what an earlier run left in `out`
  std::string left_topic, right_topic;  ///< ROS bags: the image topics (empty: detected)
};

/// The commanded tool's set-up and task, in W.
struct OfflineTask {
  std::string name;
  std::string source;  ///< Where it came from: a scenario file, or "derived from frame N"
  Pose3 T_W_C = Pose3::Identity();
  Vec3 trocar_W = Vec3::Zero();
  Vec3 tip0_W = Vec3::Zero();
  double shaft_radius_m = 0.004;
  datasets::TaskSpec task;
  int commanded_label = 0;  ///< The commanded instrument's label in the recording's ground truth (0: none)
};

struct OfflineResult {
  ClosedLoopResult loop;
  OfflineTask task;
  long frames_read = 0, frames_processed = 0, frames_resumed = 0, frames_skipped = 0;
  std::vector<std::string> problems;  ///< Skipped frames, with why
  std::string clearance_reference;    ///< "ground truth" or "perceived map and tracks"
  nlohmann::json accuracy;            ///< Depth and segmentation against ground truth, when given
};

/// The commanded tool's task for a sequence: `task_file` (a scenario YAML) if given, else the
/// sequence's own scenario.yaml (a `trocar sim render` recording), else derived from its first
/// frame `f0` (docs/control.md). Throws InputError naming the file or the frame.
OfflineTask TaskForSequence(const std::filesystem::path& task_file, const std::filesystem::path& sequence,
                            int working_width, const StereoCalibration& calib, const datasets::StereoFrame& f0);

/// The front end's parameters for a sequence and its task (the commanded tool recognised by its
/// trocar; one hit makes a voxel when the sequence is a single frame, two otherwise).
control::WorldModelParams SequenceFrontEndParams(int working_width, const OfflineTask& task, bool single_frame);

/// Runs (or resumes) the offline job; `progress(frames_read, frames_total)` after each frame.
OfflineResult RunOffline(const OfflineOptions& options,
                         const std::function<void(long, std::optional<long>)>& progress = {});

/// Writes the run's final outputs into options.out at once; returns metrics.json's content.
nlohmann::json WriteOfflineOutputs(const OfflineOptions& options, const OfflineResult& result);

}  // namespace trocar::cli
