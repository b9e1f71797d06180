#include "trocar/runtime/sources.hpp"

#include <cmath>

#include "trocar/common/labels.hpp"
#include "trocar/common/status.hpp"

namespace trocar::runtime {

// ---- the simulated endoscope ----

SimulatedSource::SimulatedSource(const datasets::Scenario& sc, SimulatedFaults faults)
    : camera_(sc), faults_(std::move(faults)) {
  for (std::size_t i = 0; i < sc.instruments.size(); ++i) {
    if (sc.instruments[i].name == faults_.jump_instrument) jump_index_ = i;
  }
}

bool SimulatedSource::Poll(double t, const Vec3& tip, std::vector<SourceFrame>* out) {
  if (faults_.perception_stops_at_s >= 0.0 && t >= faults_.perception_stops_at_s) return false;  // dark
  const bool jumped = faults_.jump_at_s >= 0.0 && t >= faults_.jump_at_s;
  datasets::SimulatedEndoscope::Shot shot =
      camera_.Capture(index_++, t, tip, jump_index_, jumped ? std::optional<Vec3>(faults_.jump_tip_W) : std::nullopt);
  SourceFrame f;
  f.t_s = t;
  f.frame = std::move(shot.frame);
  f.commanded_tip_W = tip;
  f.truth.clearance_instruments_m = shot.truth.clearance_instruments_m;
  f.truth.clearance_tissue_m = shot.truth.clearance_tissue_m;
  f.truth.other_tips_W = std::move(shot.truth.other_tips_W);
  out->push_back(std::move(f));
  return true;
}

// ---- a stereo sequence ----

SequenceSource::SequenceSource(Opener open, const SequenceSourceOptions& options, std::string what)
    : open_(std::move(open)), options_(options), what_(std::move(what)), seq_(open_()) {
  // The first frames: a task may need the first; the second gives the frame period.
  for (int i = 0; i < (options_.mode == SequenceMode::kEveryFrame ? 2 : 1); ++i) {
    datasets::StereoFrame f;
    if (Next(&f)) pending_.push_back(std::move(f));
  }
  if (pending_.empty()) {
    throw ConfigError(what_ + ": no readable frame" +
                      (problems_.empty() ? std::string() : " (" + std::to_string(problems_.size()) + " skipped; the first: " +
                                                               problems_.front() + ")"));
  }
  t0_ = pending_.front().stamp_s;
  replay_offset_ = -t0_;
  switch (options_.mode) {
    case SequenceMode::kEveryFrame:
      period_s_ = pending_.size() > 1 && pending_[1].stamp_s > t0_ ? pending_[1].stamp_s - t0_ : 0.05;
      break;
    case SequenceMode::kReplay: period_s_ = 0.05; break;  // the camera polls at 20 Hz
    case SequenceMode::kLive: period_s_ = 1.0 / options_.fps; break;
  }
}

void SequenceSource::SetTask(const CommandedTask& task) {
  task_ = task;
  have_task_ = true;
}

std::optional<long> SequenceSource::size() const {
  const std::optional<long> n = seq_->size();
  if (!n) return std::nullopt;
  return options_.max_frames >= 0 ? std::min(*n, options_.max_frames) : *n;
}

bool SequenceSource::Next(datasets::StereoFrame* f) {
  // Skipped frames are reported and passed over (a live camera's failed grabs are not counted).
  // A frame of another size than the calibration's is a wrong frame, skipped and listed like a
  // corrupt one (the rectifier would refuse it and end the run midway).
  const StereoCalibration& calib = seq_->calibration();
  const cv::Size expected(calib.width, calib.height);
  const auto wrong_size = [&](std::string* problem) {
    if (calib.width <= 0 || calib.height <= 0) return false;
    const bool left = f->left.size() != expected;
    if (!left && f->right.size() == expected) return false;
    const cv::Size got = left ? f->left.size() : f->right.size();
    *problem = f->source + ": " + (left ? "left" : "right") + " image is " + std::to_string(got.width) + "x" +
               std::to_string(got.height) + ", the calibration is for " + std::to_string(expected.width) + "x" +
               std::to_string(expected.height) + ": frame skipped";
    return true;
  };
  for (int live_tries = 0; options_.max_frames < 0 || frames_read_ < options_.max_frames;) {
    std::string problem;
    const datasets::ReadResult r = seq_->Next(f, &problem);
    if (r == datasets::ReadResult::kEnd) return false;
    if (r == datasets::ReadResult::kSkipped || wrong_size(&problem)) {
      ++frames_skipped_;
      problems_.push_back(problem);
      if (options_.mode == SequenceMode::kLive && ++live_tries > 16) return false;
      continue;
    }
    ++frames_read_;
    return true;
  }
  return false;
}

SourceFrame SequenceSource::Deliver(datasets::StereoFrame f, double t_s) const {
  SourceFrame s;
  s.t_s = t_s;
  if (have_task_) {
    const Pose3& T = task_.T_W_C;
    // The recorded commanded instrument, where the recording has its pose (its arm's kinematics;
    // a rendered recording's ground truth stands for them), is the tool being replanned, not an
    // obstacle in the replan's way.
    for (const datasets::InstrumentPose& p : f.instruments) {
      if (p.label == task_.commanded_label) s.known_W.push_back({{T * p.rcm_C, T * p.tip_C}, p.radius_m});
    }
    FrameTruth& t = s.truth;
    const StereoCalibration& calib = seq_->calibration();
    if (!f.depth_m.empty()) {  // tissue surface points (every 4th pixel)
      t.has_tissue = true;
      const CameraIntrinsics& K = calib.left;
      const double sx = static_cast<double>(calib.width > 0 ? calib.width : f.depth_m.cols) / f.depth_m.cols;
      const double fx = K.K(0, 0), fy = K.K(1, 1), cx = K.K(0, 2), cy = K.K(1, 2);
      for (int r = 0; r < f.depth_m.rows; r += 4) {
        const auto* z = f.depth_m.ptr<float>(r);
        const auto* l = f.labels.empty() ? nullptr : f.labels.ptr<std::uint16_t>(r);
        for (int c = 0; c < f.depth_m.cols; c += 4) {
          if (!std::isfinite(z[c]) || (l != nullptr && l[c] < kLabelTissue)) continue;
          const double u = (c + 0.5) * sx - 0.5, v = (r + 0.5) * sx - 0.5;
          t.tissue_W.push_back(T * Vec3((u - cx) / fx * z[c], (v - cy) / fy * z[c], z[c]));
        }
      }
    }
    if (!f.instruments.empty()) {
      t.has_instruments = true;
      for (const datasets::InstrumentPose& p : f.instruments) {
        const Vec3 rcm = T * p.rcm_C;
        if (p.label == task_.commanded_label || (rcm - task_.trocar_W).norm() < 0.01) continue;
        t.others_W.push_back({{rcm, T * p.tip_C}, p.radius_m});
        t.other_tips_W.push_back(T * p.tip_C);
      }
    }
  }
  s.frame = std::move(f);
  return s;
}

bool SequenceSource::Poll(double t, const Vec3&, std::vector<SourceFrame>* out) {
  switch (options_.mode) {
    case SequenceMode::kEveryFrame: {
      while (!pending_.empty() && pending_.front().stamp_s - t0_ <= t + 1e-9) {
        datasets::StereoFrame f = std::move(pending_.front());
        pending_.erase(pending_.begin());
        if (!at_end_) {
          datasets::StereoFrame next;
          if (Next(&next)) pending_.push_back(std::move(next));
          else at_end_ = true;
        }
        const double stamp = f.stamp_s - t0_;
        out->push_back(Deliver(std::move(f), stamp));
      }
      return !pending_.empty();
    }
    case SequenceMode::kReplay: {
      std::optional<datasets::StereoFrame> newest;
      while (!pending_.empty() && (pending_.front().stamp_s + replay_offset_) / options_.speed <= t) {
        newest = std::move(pending_.front());
        pending_.clear();
        datasets::StereoFrame f;
        bool got = Next(&f);
        if (!got && options_.repeat) {
          seq_ = open_();  // start over: its stamps continue after the last one
          replay_offset_ = newest->stamp_s + replay_offset_ + period_s_ - t0_;
          got = Next(&f);
        }
        if (got) pending_.push_back(std::move(f));
      }
      if (newest) out->push_back(Deliver(std::move(*newest), t));
      return !pending_.empty();
    }
    case SequenceMode::kLive: {
      if (pending_.empty()) return false;
      out->push_back(Deliver(std::move(pending_.front()), t));
      pending_.clear();
      datasets::StereoFrame f;
      if (Next(&f)) pending_.push_back(std::move(f));
      return true;  // a camera that stops delivering is seen as dark by the next poll
    }
  }
  return false;
}

}  // namespace trocar::runtime
