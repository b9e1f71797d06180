#pragma once
// The one closed loop every job runs (DESIGN.md "runtime"): a frame source feeds the perception–
// mapping front end, the paper's planner threads (maps 20 Hz, DTR 100 Hz, DS 200 Hz, arm 20 Hz)
// and the task FSM drive the commanded tool's arm, and a clearance meter records every frame
// against the ground truth where the source has it. `demo` is this loop on the simulated
// endoscope, `offline` on a recorded sequence frame by frame, `online` on a replayed or live
// source on the wall clock, the planner node with its world from another process.

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>

#include "trocar/common/segment.hpp"
#include "trocar/control/scheduler.hpp"
#include "trocar/control/task_controller.hpp"
#include "trocar/control/world.hpp"
#include "trocar/control/world_model.hpp"
#include "trocar/datasets/sequence.hpp"
#include "trocar/runtime/task.hpp"

namespace trocar::runtime {

/// What a source knows of the scene at one frame beyond the images (W).
struct FrameTruth {
  /// Surface gaps measured by the source itself at capture (a simulator) [m].
  std::optional<double> clearance_instruments_m, clearance_tissue_m;
  /// A recording's ground truth: tissue surface points, and the other instruments' capsules.
  bool has_tissue = false, has_instruments = false;
  std::vector<Vec3> tissue_W;
  std::vector<Capsule> others_W;
  std::vector<Vec3> other_tips_W;
};

/// One stereo frame as a source delivers it.
struct SourceFrame {
  double t_s = 0.0;  ///< Its capture time on the loop's clock
  datasets::StereoFrame frame;
  /// Where the source drew the commanded tool (a simulator renders the arm's measured tip).
  std::optional<Vec3> commanded_tip_W;
  /// The commanded instrument as its arm reported it when a recording was made: kept out of the
  /// map like the commanded rod, whether the segmentation finds it or not.
  std::vector<Capsule> known_W;
  FrameTruth truth;
};

/// Where the loop's frames come from: the simulated endoscope, a recorded sequence (a folder, a
/// video, a rosbag), a live camera. Called from one thread at a time.
class FrameSource {
 public:
  virtual ~FrameSource() = default;
  [[nodiscard]] virtual const StereoCalibration& calibration() const = 0;
  [[nodiscard]] virtual Pose3 T_W_C() const = 0;
  /// The frame period [s] (the perception loop's period).
  [[nodiscard]] virtual double period_s() const = 0;
  /// Lossless: every frame is perceived, in the loop tick whose time reached its stamp (an
  /// offline recording on the simulated clock). Otherwise a camera loop releases frames and
  /// perception takes the newest one, as with a real camera.
  [[nodiscard]] virtual bool lossless() const { return false; }
  /// After its last frame the scene is held as last seen (a recording processed offline) rather
  /// than going dark (perception then goes stale, and the FSM stops the task).
  [[nodiscard]] virtual bool holds_last_view() const { return false; }
  /// Frames in the sequence, when known (progress).
  [[nodiscard]] virtual std::optional<long> size() const { return std::nullopt; }
  /// The frames released by loop time `t_s`, the arm's measured commanded tip being
  /// `commanded_tip_W`, appended to *out in order. False once the source has ended.
  virtual bool Poll(double t_s, const Vec3& commanded_tip_W, std::vector<SourceFrame>* out) = 0;
};

/// One perception frame of the run (or, holding the last view, one tick without a frame).
struct FrameRecord {
  double t_s = 0.0;
  long index = -1;  ///< The source frame's index (-1: no frame)
  control::TaskState state = control::TaskState::kIdle;
  Vec3 tip_W = Vec3::Zero();                 ///< Commanded tool's tip (as rendered, else measured)
  std::vector<Vec3> other_tips_W;            ///< The other instruments' tips (true, else perceived)
  double clearance_instruments_m = INFINITY; ///< Surface gap, commanded tool ↔ other instruments
  double clearance_tissue_m = INFINITY;      ///< Surface gap, commanded tool out of its cannula ↔ tissue
  bool clearance_true = false;               ///< Measured against ground truth, not the perceived world
  control::WorldModelReport perception;
  bool perceived = true;  ///< False: no frame arrived (a run holding its last view)
};

struct ClosedLoopResult {
  std::string name;  ///< The task's (scenario's) name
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
  std::string clearance_reference;  ///< "ground truth", "perceived world" or "ground truth and perceived world"
  std::shared_ptr<const mapping::DepthMap> last_depth_map;
  std::vector<Vec3> cps, original_cps;
  std::vector<std::pair<double, cv::Mat>> kept_frames;  ///< (t, left image with overlays)
  std::string tissue_map_bt;                           ///< the final map, OctoMap binary
  Vec3 approach_W = Vec3::Zero(), push_W = Vec3::Zero(), safe_W = Vec3::Zero(), goal_W = Vec3::Zero();
  double safety_margin_m = NAN;  ///< The DS layer's margin beyond contact (the reports draw it)
  double wall_s = 0.0;
  control::RealtimeMemory realtime_memory;  ///< wall clock: what PrepareRealtimeMemory did
};

struct LoopSettings {
  control::ClockMode clock = control::ClockMode::kSimulated;
  /// The task starts once the map has seen this much [s].
  double start_delay_s = 0.5;
  /// The run lasts the task's phase durations plus this [s] at most (evasions and waits behind
  /// the surgeon's instrument take longer than the nominal phases). A safety net, not a guard:
  /// the FSM ends every stuck phase itself (TaskFsmParams), and its bounded waits add up to
  /// about a minute in a run held up by all of them (10 s for an instrument in Appro and in
  /// Depart, three yields of up to 10 s, two stalls of 3 s), so that a run ending at this limit
  /// in a motion phase is a finding. A run ends when its task does: only such runs cost the time.
  double slack_s = 60.0;
  /// Stops the run after this long (< 0: when the task ends, or its phases' time + slack).
  double max_duration_s = -1.0;
  /// Wall clock: call control::PrepareRealtimeMemory before the run (off only to measure it).
  bool realtime_memory = true;
  /// Every this many source frames a left frame with overlays is kept for the report (0: none).
  int keep_frame_every = 40;
  /// The stereo self-check's own loop [s] (the front end's check_every_n_frames = 0); 0: none.
  double self_check_period_s = 0.75;
};

/// Optional steps of a job around the loop (all called from the loop's threads).
struct LoopHooks {
  /// Instead of perceiving a frame: the world as an earlier run left it (offline resume), with the
  /// record's perception report filled in; null: perceive it.
  struct Restored {
    std::shared_ptr<const control::WorldSnapshot> world;
    cv::Mat overlay;  ///< the frame's kept overlay, if any
  };
  std::function<Restored(const SourceFrame&, FrameRecord*)> restore;
  /// After a frame was perceived: the world it published and its overlay (empty if not kept).
  std::function<void(const SourceFrame&, const FrameRecord&, const control::WorldSnapshot&, const cv::Mat& overlay)>
      perceived;
  /// After every perception frame: (loop time, run duration).
  std::function<void(double, double)> progress;
  /// The FSM's state whenever it changes (a best-effort 20 Hz loop).
  std::function<void(control::TaskState)> on_state;
  /// Every 50 ms from the same best-effort loop (loop time, the controller: feedback, an abort).
  std::function<void(double, control::TaskController&)> status;
  /// After the loop stopped, before its result is collected.
  std::function<void()> finished;
  /// The final tissue map as OctoMap binary (a loop whose world came from elsewhere).
  std::function<std::string()> final_map_bt;
};

/// How long a run lasts: the task's phases, the start delay and the slack, or
/// settings.max_duration_s when that is shorter (and ≥ 0).
double RunDuration(const LoopSettings& settings, const datasets::TaskSpec& task);

/// The clearances of `rec` (its tip set) against the truth where `truth` has it, else against the
/// perceived `world` (either may be null): the commanded tool out of its cannula.
void MeasureClearances(const CommandedTask& task, const FrameTruth* truth, const control::WorldSnapshot* world,
                       FrameRecord* rec);

class ClosedLoop {
 public:
  /// A loop perceiving its world from `source`, driving `arm` (both outlive the loop).
  ClosedLoop(CommandedTask task, const control::WorldModelParams& front_end, const control::TaskControllerParams& tp,
             FrameSource* source, control::ArmPort* arm, const LoopSettings& settings);
  /// A loop whose world arrives through `mailbox` from elsewhere (the planner node on the
  /// perception node's topics).
  ClosedLoop(CommandedTask task, const control::TaskControllerParams& tp, control::WorldMailbox* mailbox,
             control::ArmPort* arm, const LoopSettings& settings);
  ~ClosedLoop();
  ClosedLoop(const ClosedLoop&) = delete;
  ClosedLoop& operator=(const ClosedLoop&) = delete;

  [[nodiscard]] control::WorldModel* world() { return world_.get(); }  ///< null: the world comes from elsewhere
  [[nodiscard]] control::TaskController& controller() { return *controller_; }
  [[nodiscard]] const CommandedTask& task() const { return task_; }
  [[nodiscard]] double duration_s() const;

  /// Runs the loop until the task ends or the duration passes.
  ClosedLoopResult Run(const LoopHooks& hooks = {});

 private:
  void Perceive(const SourceFrame& f, const LoopHooks& hooks, ClosedLoopResult* res);
  void AddPlannerLoops(control::Scheduler* sched);
  void Collect(const control::Scheduler& sched, const LoopHooks& hooks, ClosedLoopResult* res);

  CommandedTask task_;
  FrameSource* source_ = nullptr;
  control::ArmPort* arm_ = nullptr;
  LoopSettings settings_;
  std::unique_ptr<control::WorldModel> world_;
  control::WorldMailbox own_mailbox_;
  control::WorldMailbox* mailbox_ = nullptr;
  std::unique_ptr<control::TaskController> controller_;
  std::chrono::steady_clock::time_point wall0_;
  std::shared_ptr<const control::WorldSnapshot> last_world_;
  FrameTruth held_truth_;
};

/// The left image with the segmented instruments (labels at any resolution) tinted and the time
/// and FSM state written on it.
cv::Mat OverlayFrame(const cv::Mat& left, const cv::Mat& labels, control::TaskState state, double t_s);

}  // namespace trocar::runtime
