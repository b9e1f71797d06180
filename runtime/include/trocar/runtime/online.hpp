#pragma once
// `trocar online --config FILE`: the live loop on the wall clock. The source is the synthetic scene
// in closed loop (simulated), a recorded sequence released at its time stamps (replay), or a stereo
// camera (live); the planners drive the arm interface (the simulated dVRK PSM; the ROS bridge of
// a real arm plugs in behind the same port).

#include <filesystem>
#include <functional>
#include <string>

#include "trocar/runtime/closed_loop.hpp"
#include "trocar/datasets/sequence.hpp"

namespace trocar::runtime {

enum class SourceKind { kSimulated, kReplay, kLive };

/// The online configuration (YAML; docs/control.md lists every key).
struct OnlineConfig {
  std::filesystem::path file;  ///< Where it was read from (errors, relative paths)
  SourceKind source = SourceKind::kSimulated;
  std::filesystem::path scenario;     ///< simulated: the scene (empty: the built-in one)
  std::filesystem::path sequence;     ///< replay: what OpenAnySequence opens (a rosbag too)
  std::string device;                 ///< live: camera index or cv::VideoCapture string
  datasets::StereoLayout layout = datasets::StereoLayout::kSideBySide;  ///< live
  std::filesystem::path calibration;  ///< replay (optional), live (required)
  double speed = 1.0;                 ///< replay: stamps are divided by this
  bool repeat = false;                ///< replay: start over at the end (else the camera goes dark)
  double fps = 30.0;                  ///< live: the camera's rate
  std::filesystem::path task;         ///< replay, live: scenario YAML of the set-up and task
  std::filesystem::path arm, tool;    ///< dVRK kinematics of the simulated PSM
  double latency_s = 0.02;
  int working_width = 320;
  double map_resolution_m = 0.002;
  double duration_s = -1.0;           ///< Stop after this long (< 0: when the task ends, or its time + 15 s)
  std::filesystem::path out;          ///< Output folder
};

/// Reads the configuration; relative paths in it are taken from its folder. Throws ConfigError
/// naming the file and the key.
OnlineConfig LoadOnlineConfig(const std::filesystem::path& file);

/// Runs the configured source through the loop on the wall clock; `progress(t, duration)` after
/// every perception frame.
ClosedLoopResult RunOnline(const OnlineConfig& config, const std::function<void(double, double)>& progress = {});

}  // namespace trocar::runtime
