#pragma once
// The C++20 parts of the split nodes (perception-and-mapping, simulated endoscope, planner on the
// perception node's topics) behind C++17-safe declarations: the nodes include ROS 1 headers and
// so are C++17 (see CMakeLists.txt); these classes keep trocar's C++20 headers (spans) out of them.

#include <opencv2/core.hpp>

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "psm_model.hpp"
#include "trocar/common/camera.hpp"
#include "trocar/common/types.hpp"
#include "trocar/control/arm.hpp"
#include "trocar/mapping/instrument_tracks.hpp"

namespace trocar::control {
class WorldMailbox;
}

namespace trocar::roslink {

/// The built-in bladder-pushing scenario's endoscope (cli::SimulatedEndoscope) at `width` px: the
/// simulated camera of trocar_sim_endoscope_node, with the true clearances of each frame.
class SimEndoscopeModel {
 public:
  explicit SimEndoscopeModel(int width);
  ~SimEndoscopeModel();
  struct Shot {
    cv::Mat left, right;  ///< CV_8UC3 BGR
    double clearance_instruments_m = 0.0;  ///< True surface gap, commanded tool ↔ the others
    double clearance_tissue_m = 0.0;       ///< True surface gap, commanded tool (out of the cannula) ↔ tissue
  };
  /// Frame `index` at `t_s` of the scenario's scripted motion, the commanded tip at `tip_W`.
  Shot Capture(long index, double t_s, const Vec3& tip_W);
  [[nodiscard]] StereoCalibration calibration() const;
  [[nodiscard]] Pose3 T_W_C() const;
  [[nodiscard]] Vec3 first_tip_W() const;
  [[nodiscard]] double fps() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// What the perception node publishes of one frame.
struct PerceptionOutput {
  cv::Mat depth_m;                               ///< CV_32F, metres along the optical axis (NaN: none)
  std::vector<mapping::InstrumentTrack> tracks;  ///< The instruments other than the commanded one
  std::string map_data;                          ///< The tissue map (TissueMap::WriteBinaryData) when voxels flipped; else empty
  double map_resolution_m = 0.0;
  std::vector<Vec3> occupied_centres_W;          ///< The map's occupied finest voxels' centres, with map_data (stock RViz shows them)
  cv::Mat rcm_depth_m;                           ///< The commanded tool's RCM depth map (n_theta × n_phi, CV_32F, m)
  double total_ms = 0.0;
  int instruments_detected = 0;
};

/// The perception–mapping front end of the closed loop (control::WorldModel with the closed loop's
/// parameters) for a stereo pair of this calibration and left-camera pose, the commanded tool
/// through `trocar_W` with shaft radius `shaft_radius_m`, its RCM depth map towards `goal_W`.
class PerceptionModel {
 public:
  PerceptionModel(const StereoCalibration& calib, const Pose3& T_W_C, int working_width, const Vec3& trocar_W,
                  const Vec3& goal_W);
  ~PerceptionModel();
  /// One pair at `stamp_s`, the commanded tool's measured tip at `commanded_tip_W`; the RCM depth
  /// map is cast only `with_rcm_depth_map` (a display's: the planner casts its own).
  PerceptionOutput Process(const cv::Mat& left, const cv::Mat& right, double stamp_s, const Vec3& commanded_tip_W,
                           bool with_rcm_depth_map);
  /// The stereo self-check, off the frame path (thread-safe against Process).
  void RunSelfCheck();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// The planner node's world, from the perception node's topics: a tissue map replaces the Embree
/// scene's voxels (only the chunks of the voxels that flipped since the previous map are rebuilt),
/// a set of tracks becomes the next WorldSnapshot (the scene with their capsules). Not
/// thread-safe: one thread (the node's subscription spinner) calls Set*.
class TopicWorld {
 public:
  TopicWorld(double max_tool_radius_m, const Vec3& view_origin_W);
  ~TopicWorld();
  /// A map as OctoMap's binary stream (TissueMap::ReadBinaryData) at `resolution_m`. Throws
  /// trocar::Error for bytes that are no OctoMap binary tree.
  void SetTissueMap(const std::string& binary_data, double resolution_m);
  /// Publishes the snapshot of these tracks, taken `age_s` before now (≥ 0; the planner's clock
  /// starts at StartClock()). No-op before the first tissue map.
  void SetInstruments(std::vector<mapping::InstrumentTrack> tracks, double age_s);
  /// The planner's t = 0 (its scheduler starts now).
  void StartClock();
  /// Blocks until the first snapshot was published, at most `timeout_s`; false if not.
  bool WaitForWorld(double timeout_s) const;
  [[nodiscard]] control::WorldMailbox* mailbox();
  [[nodiscard]] std::string last_map_bt() const;
  [[nodiscard]] long snapshots() const;
  /// The time SetTissueMap took per map (ms), and how many voxels the last one had.
  [[nodiscard]] std::vector<double> map_update_ms() const;
  [[nodiscard]] std::size_t voxels() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// The planner threads of the closed loop (maps 20 Hz, DTR 100 Hz, DS 200 Hz, arm 20 Hz, the task
/// FSM) on the wall clock for the built-in scenario's task, driving `arm`, their world from
/// `world`; `on_state(state)` is called (from a 20 Hz best-effort loop) when the FSM's state
/// changes. Writes the run's outputs (trajectories, transitions, metrics, the last maps) to
/// `out_dir`; clearances are the simulator's to measure (NaN here).
/// `task_file` (a task file, docs/control.md) replaces the scenario's task when given.
PlannerRunSummary RunPlannerOnTopics(control::ArmPort* arm, TopicWorld* world, const std::string& out_dir,
                                     double max_duration_s, const TaskRunCallbacks& callbacks,
                                     const std::string& task_file = "");

}  // namespace trocar::roslink
