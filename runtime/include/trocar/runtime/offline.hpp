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

#include "trocar/control/world_model.hpp"
#include "trocar/runtime/closed_loop.hpp"
#include "trocar/runtime/task.hpp"
#include "trocar/datasets/sequence.hpp"
#include "trocar/datasets/synthetic_scene.hpp"

namespace trocar::runtime {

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

struct OfflineResult {
  ClosedLoopResult loop;
  CommandedTask task;
  long frames_read = 0, frames_processed = 0, frames_resumed = 0, frames_skipped = 0;
  std::vector<std::string> problems;  ///< Skipped frames, with why
  nlohmann::json accuracy;            ///< Depth and segmentation against ground truth, when given
};

/// Runs (or resumes) the offline job; `progress(frames_read, frames_total)` after each frame.
OfflineResult RunOffline(const OfflineOptions& options,
                         const std::function<void(long, std::optional<long>)>& progress = {});

/// Writes the run's final outputs into options.out at once; returns metrics.json's content.
/// The front end's state from an offline run folder's `state/` (checkpoint.json and the map it
/// names, verified by size and hash); what a rerun resumes from. Throws ConfigError naming the file
/// and key (and "rerun with --restart") for anything missing, malformed or changed. Exposed for
/// tests and the fuzz harness of the checkpoint reader.
control::WorldModelState ReadOfflineCheckpoint(const std::filesystem::path& state_dir);

nlohmann::json WriteOfflineOutputs(const OfflineOptions& options, const OfflineResult& result);

}  // namespace trocar::runtime
