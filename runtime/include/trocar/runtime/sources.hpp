#pragma once
// The loop's frame sources: the simulated endoscope (closed loop with the synthetic scene), and a
// stereo sequence read frame by frame (offline), released at its stamps (replay) or grabbed live.

#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "trocar/datasets/sequence.hpp"
#include "trocar/datasets/simulated_endoscope.hpp"
#include "trocar/runtime/closed_loop.hpp"

namespace trocar::runtime {

/// Fault injection of the simulated endoscope (tests).
struct SimulatedFaults {
  double perception_stops_at_s = -1.0;  ///< The camera goes dark from this time (< 0: never)
  double jump_at_s = -1.0;              ///< From this time the named instrument's tip jumps (< 0: never)
  std::string jump_instrument;
  Vec3 jump_tip_W = Vec3::Zero();
};

/// The scenario's endoscope rendering the arm's measured tool, the true clearances beside each
/// frame. `sc` as rendered (datasets::RenderedScenario).
class SimulatedSource final : public FrameSource {
 public:
  explicit SimulatedSource(const datasets::Scenario& sc, SimulatedFaults faults = {});
  [[nodiscard]] const StereoCalibration& calibration() const override { return camera_.renderer().calibration(); }
  [[nodiscard]] Pose3 T_W_C() const override { return camera_.renderer().T_W_C(); }
  [[nodiscard]] double period_s() const override { return 1.0 / camera_.scenario().fps; }
  bool Poll(double t_s, const Vec3& commanded_tip_W, std::vector<SourceFrame>* out) override;
  [[nodiscard]] const datasets::SimulatedEndoscope& camera() const { return camera_; }

 private:
  datasets::SimulatedEndoscope camera_;
  SimulatedFaults faults_;
  std::size_t jump_index_ = SIZE_MAX;
  long index_ = 0;
};

/// How a sequence's frames reach the loop.
enum class SequenceMode {
  kEveryFrame,  ///< offline: every frame, in the tick its stamp falls in; the last view held
  kReplay,      ///< each frame released once the clock reaches its stamp (older unread ones dropped)
  kLive,        ///< a camera: one grab per camera tick
};

struct SequenceSourceOptions {
  SequenceMode mode = SequenceMode::kEveryFrame;
  double speed = 1.0;     ///< replay: stamps are divided by this
  bool repeat = false;    ///< replay: start over at the end (else the camera goes dark)
  double fps = 30.0;      ///< live: the camera's rate
  long max_frames = -1;   ///< read at most this many frames (< 0: all)
};

/// A stereo sequence as a frame source. The first frame is read on construction (a task may be
/// derived from it); SetTask then gives the frames' ground truth (the recorded commanded
/// instrument, the tissue and the other instruments in W).
class SequenceSource final : public FrameSource {
 public:
  using Opener = std::function<std::unique_ptr<datasets::StereoSequence>()>;
  /// `what` names the sequence in errors. Throws ConfigError when no frame is readable.
  SequenceSource(Opener open, const SequenceSourceOptions& options, std::string what);
  [[nodiscard]] const datasets::StereoFrame& first_frame() const { return pending_.front(); }
  void SetTask(const CommandedTask& task);

  [[nodiscard]] const StereoCalibration& calibration() const override { return seq_->calibration(); }
  [[nodiscard]] Pose3 T_W_C() const override { return task_.T_W_C; }
  [[nodiscard]] double period_s() const override { return period_s_; }
  [[nodiscard]] bool lossless() const override { return options_.mode == SequenceMode::kEveryFrame; }
  [[nodiscard]] bool holds_last_view() const override { return lossless(); }
  [[nodiscard]] std::optional<long> size() const override;
  bool Poll(double t_s, const Vec3& commanded_tip_W, std::vector<SourceFrame>* out) override;

  [[nodiscard]] long frames_read() const { return frames_read_; }
  [[nodiscard]] long frames_skipped() const { return frames_skipped_; }
  [[nodiscard]] const std::vector<std::string>& problems() const { return problems_; }

 private:
  bool Next(datasets::StereoFrame* f);
  SourceFrame Deliver(datasets::StereoFrame f, double t_s) const;

  Opener open_;
  SequenceSourceOptions options_;
  std::string what_;
  std::unique_ptr<datasets::StereoSequence> seq_;
  std::vector<datasets::StereoFrame> pending_;  // read ahead, in order
  bool at_end_ = false;
  CommandedTask task_;
  bool have_task_ = false;
  double t0_ = 0.0, period_s_ = 0.05, replay_offset_ = 0.0;
  long frames_read_ = 0, frames_skipped_ = 0;
  std::vector<std::string> problems_;
};

}  // namespace trocar::runtime
