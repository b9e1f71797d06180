#pragma once
// The closed loop of `trocar demo` (and the fault tests): the synthetic scene is rendered, perceived,
// mapped and planned for, and the simulated PSM moves the commanded instrument, which appears in the
// next rendered frame.

#include <chrono>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "trocar/control/scheduler.hpp"
#include "trocar/control/task_controller.hpp"
#include "trocar/control/world_model.hpp"
#include "trocar/datasets/synthetic_scene.hpp"

namespace trocar::cli {

struct ClosedLoopOptions {
  datasets::Scenario scenario;
  std::filesystem::path arm_file, tool_file;  ///< dVRK PSM and tool kinematics
  control::ClockMode clock = control::ClockMode::kSimulated;
  /// The commanded instrument's arm: null, the closed loop's own simulated PSM; else this port (a
  /// dVRK over ROS: roslink::RosArmPort), whose measured tip the camera renders.
  control::ArmPort* external_arm = nullptr;
  /// The run lasts the task's phase durations plus this [s] at most (evasions and waits behind
  /// the surgeon's instrument take longer than the nominal phases).
  double slack_s = 15.0;
  /// Wall clock: call control::PrepareRealtimeMemory before the run (off only to measure it).
  bool realtime_memory = true;
  int working_width = 320;      ///< Stereo matching width [px]
  /// Width the endoscope is rendered at [px] (0: the working width). The simulator shares the
  /// machine with the loop it feeds: rendering at the working width gives the matcher the same
  /// pixels for a quarter of a 640-px render (docs/control.md).
  int render_width = 0;
  /// Tissue map voxel edge: matched to the stereo depth error at 320 px (~2.6 mm median on the
  /// scenario), a quarter of the 1 mm map's integration and scene cost (docs/control.md).
  double map_resolution_m = 0.002;
  double start_delay_s = 0.5;   ///< The task starts once the map has seen this much
  double latency_s = 0.02;      ///< Arm command latency
  /// Fault injection (tests): perception frames stop after this time (< 0: never).
  double perception_stops_at_s = -1.0;
  /// Fault injection: from this time the named instrument's tip jumps to `jump_tip_W` (< 0: never).
  double jump_at_s = -1.0;
  std::string jump_instrument;
  Vec3 jump_tip_W = Vec3::Zero();
  /// Overrides of the task's goal (unreachable-goal tests).
  std::optional<Vec3> goal_W;
  /// Stops the run after this long (< 0: when the task ends, or its phases' time + 15 s).
  double max_duration_s = -1.0;
  /// Every this many frames a left frame with overlays is kept for the report (0: none).
  int keep_frame_every = 40;
};

/// One perception frame of the run.
struct FrameRecord {
  double t_s = 0.0;
  control::TaskState state = control::TaskState::kIdle;
  Vec3 tip_W = Vec3::Zero();                 ///< Commanded tool, measured (rendered) tip
  std::vector<Vec3> other_tips_W;            ///< The other instruments' true tips
  double clearance_instruments_m = INFINITY; ///< True surface gap, commanded tool ↔ other instruments
  double clearance_tissue_m = INFINITY;      ///< True surface gap, commanded tool ↔ tissue mesh
  control::WorldModelReport perception;
  bool perceived = true;  ///< False: no frame arrived (an offline run holding its last frame)
};

struct ClosedLoopResult {
  std::vector<FrameRecord> frames;
  std::vector<control::TrajectorySample> planned, executed;
  std::vector<control::Transition> transitions;
  std::uint32_t states_visited = 0;
  control::TaskState final_state = control::TaskState::kIdle;
  bool completed = false;
  std::vector<control::LoopStats> loops;
  double goal_error_m = NAN;  ///< Largest phase goal error over the motion phases reached
  std::vector<std::pair<std::string, double>> phase_errors;
  double min_clearance_instruments_m = INFINITY;
  double min_clearance_tissue_free_m = INFINITY;  ///< Outside the contact phases (Push, Hold, Release)
  double min_clearance_tissue_contact_m = INFINITY;
  std::shared_ptr<const mapping::DepthMap> last_depth_map;
  std::vector<Vec3> cps, original_cps;
  std::vector<std::pair<double, cv::Mat>> kept_frames;  ///< (t, left image with overlays)
  std::string tissue_map_bt;                           ///< the final map, OctoMap binary
  Vec3 approach_W = Vec3::Zero(), push_W = Vec3::Zero(), safe_W = Vec3::Zero(), goal_W = Vec3::Zero();
  double wall_s = 0.0;
  control::RealtimeMemory realtime_memory;  ///< wall clock: what PrepareRealtimeMemory did
};

/// The index of the scenario's commanded instrument (task.commanded_instrument). Throws
/// InputError naming `who` when it names none.
std::size_t CommandedIndex(const datasets::Scenario& sc, const std::string& who);

/// The scenario's endoscope as the closed loop's camera: renders the scene with the commanded
/// instrument at the arm's measured tip (its wrist straight) and takes the true clearances of
/// that instant (the FrameRecord's). `sc` as rendered (its endoscope size set). Used by
/// RunClosedLoop's camera loop and by trocar_sim_endoscope_node.
class SimulatedEndoscope {
 public:
  /// Throws InputError when the scenario's commanded instrument names no instrument.
  explicit SimulatedEndoscope(const datasets::Scenario& sc);
  struct Shot {
    datasets::StereoFrame frame;
    FrameRecord rec;  ///< t, the commanded tip, the others' true tips, the true clearances
  };
  /// Frame `index` at time `t_s` (the scenario's scripted motion) with the commanded tip at
  /// `commanded_tip_W`; `jump_tip_W` (if given) overrides instrument `jump_index`'s tip.
  Shot Capture(long index, double t_s, const Vec3& commanded_tip_W, std::size_t jump_index = SIZE_MAX,
               const std::optional<Vec3>& jump_tip_W = std::nullopt);
  [[nodiscard]] const datasets::SyntheticRenderer& renderer() const { return renderer_; }
  [[nodiscard]] std::size_t commanded() const { return ci_; }
  [[nodiscard]] const datasets::InstrumentSpec& tool() const { return sc_.instruments[ci_]; }
  /// The commanded instrument's first tip (its scripted tip at t = 0).
  [[nodiscard]] Vec3 first_tip_W() const;

 private:
  datasets::Scenario sc_;
  std::size_t ci_ = 0;
  datasets::SyntheticRenderer renderer_;
};

/// The scenario as the closed loop renders it: the endoscope at `width` px (its height scaled),
/// the task's goal overridden by `goal_W` if given; validated.
datasets::Scenario RenderedScenario(datasets::Scenario sc, int width, const std::optional<Vec3>& goal_W = std::nullopt);

/// The world model's parameters of the closed loop (stereo at `working_width`, the map at
/// `map_resolution_m`, culled towards the commanded `trocar_W`, the self-check off the frame path).
control::WorldModelParams ClosedLoopWorldParams(int working_width, double map_resolution_m, const Vec3& trocar_W);

/// How long a closed-loop run lasts: the task's phases, the start delay and the slack, or
/// options.max_duration_s when that is shorter (and ≥ 0).
double RunDuration(const ClosedLoopOptions& options, const datasets::TaskSpec& task);

/// A result with the task's goals filled in (the phase goals from the controller).
ClosedLoopResult StartResult(const control::TaskController& controller, const datasets::TaskSpec& task);

/// Runs the closed loop; `progress(t, duration)` is called after each perception frame.
ClosedLoopResult RunClosedLoop(const ClosedLoopOptions& options,
                               const std::function<void(double, double)>& progress = {});

/// The task controller's parameters for a task of a commanded instrument of this shaft radius, on
/// a tissue map of this resolution.
control::TaskControllerParams TaskParamsFor(const datasets::TaskSpec& task, double shaft_radius_m,
                                            double map_resolution_m);

/// The left image with the segmented instruments (labels at any resolution) tinted and the time
/// and FSM state written on it.
cv::Mat OverlayFrame(const cv::Mat& left, const cv::Mat& labels, control::TaskState state, double t_s);

/// The first `kCannulaM` of a shaft from its trocar lies in the port through the abdominal wall:
/// the wall around the trocar is not an obstacle of that instrument.
inline constexpr double kCannulaM = 0.015;

/// The part of a capsule farther than `clip` from the RCM along its axis (nullopt: none of it).
std::optional<Capsule> ClipFromRcm(const Capsule& c, const Vec3& rcm, double clip);

/// The simulated dVRK PSM of the commanded tool: its base at the trocar, turned so that the shaft
/// at zero yaw and pitch points at the goal (the set-up joints place it so in the operating room),
/// its tip first at `tip0_W`. Throws InputError naming `who` when that tip is outside the
/// workspace.
std::unique_ptr<control::SimulatedRcmArm> MakeSimulatedPsm(const std::filesystem::path& arm_file,
                                                           const std::filesystem::path& tool_file,
                                                           const Vec3& trocar_W, const Vec3& goal_W,
                                                           const Vec3& tip0_W, double latency_s,
                                                           const std::string& who);

/// The paper's planner threads of `controller` on `sched`: maps 20 Hz, DTR 100 Hz (the task starts
/// at start_delay_s), DS 200 Hz, arm 20 Hz; SCHED_FIFO on the wall clock where allowed.
void AddPlannerLoops(control::Scheduler* sched, control::TaskController* controller, double start_delay_s,
                     bool wall);

/// What the run did, into *res: loop statistics, trajectories, transitions, goal errors, the last
/// depth map and control points, the minimum clearances over res->frames, the final tissue map,
/// and the wall time since `wall0`.
void CollectRunResult(const control::Scheduler& sched, const control::TaskController& controller,
                      const control::WorldModel& world, std::chrono::steady_clock::time_point wall0,
                      ClosedLoopResult* res);
/// The same with the final tissue map given as OctoMap binary bytes (a planner whose map came
/// from elsewhere).
void CollectRunResult(const control::Scheduler& sched, const control::TaskController& controller,
                      std::string tissue_map_bt, std::chrono::steady_clock::time_point wall0,
                      ClosedLoopResult* res);

}  // namespace trocar::cli
