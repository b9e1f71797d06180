#pragma once

#include <opencv2/core.hpp>

#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "trocar/common/camera.hpp"
#include "trocar/common/types.hpp"

/// Stereo sequences: one interface over recorded endoscope data (SCARED keyframes and videos,
/// folders of pairs, stereo videos) and trocar's own recorded format (also written by the
/// synthetic scene). Frames are full-resolution, unrectified, 8-bit BGR.
namespace trocar::datasets {

/// Ground-truth pose of one instrument in the left camera frame C.
struct InstrumentPose {
  int label = 0;               ///< Its value in the label image (kLabelFirstInstrument + i).
  Vec3 rcm_C = Vec3::Zero();   ///< Trocar point.
  Vec3 tip_C = Vec3::Zero();   ///< Tool tip (end of the jaws).
  Vec3 wrist_C = Vec3::Zero(); ///< End of the shaft, start of the wrist.
  double radius_m = 0.0;       ///< Shaft radius.
  double jaw_opening_rad = 0.0;
};

struct StereoFrame {
  long index = 0;              ///< Position in the sequence (skipped frames keep their index).
  double stamp_s = 0.0;        ///< Time stamp, seconds from the start.
  cv::Mat left, right;         ///< CV_8UC3 BGR.
  cv::Mat depth_m;             ///< Optional ground truth: CV_32F z in C, metres, NaN unknown.
  cv::Mat labels;              ///< Optional ground truth: CV_16UC1 (trocar/common/labels.hpp).
  std::vector<InstrumentPose> instruments;  ///< Optional ground truth.
  std::string source;          ///< File or stream position, for messages.
};

enum class ReadResult {
  kFrame,    ///< `frame` holds the next frame.
  kSkipped,  ///< That frame was missing or corrupt: `problem` says which and why; go on.
  kEnd,      ///< No more frames.
};

class StereoSequence {
 public:
  virtual ~StereoSequence() = default;
  [[nodiscard]] virtual const StereoCalibration& calibration() const = 0;
  /// Frames in the sequence when known in advance (folders, recordings), else nullopt (streams).
  [[nodiscard]] virtual std::optional<long> size() const = 0;
  /// Reads the next frame. A corrupt or missing frame is kSkipped with `problem` naming it, never
  /// an exception: the caller reports it and goes on.
  virtual ReadResult Next(StereoFrame* frame, std::string* problem) = 0;
  [[nodiscard]] virtual std::string description() const = 0;
};

/// How a stereo video packs the two views in each frame.
enum class StereoLayout { kStacked /* left above right (SCARED rgb.mp4) */, kSideBySide /* left | right */ };

struct OpenOptions {
  /// Calibration file; empty: the reader's default (SCARED: endoscope_calibration.yaml in the
  /// keyframe folder or its parent; pairs folder: calibration.{yaml,yml,xml,json}; recordings:
  /// the file named in sequence.json).
  std::filesystem::path calibration;
  StereoLayout layout = StereoLayout::kStacked;  ///< For videos.
  double video_fps = 0.0;  ///< Time stamps of video frames; 0: the container's rate.
};

/// Opens `path` as the sequence it is:
///  - a directory with `sequence.json`: trocar's recorded format (docs/datasets.md);
///  - a directory with `Left_Image.png` and `Right_Image.png`: a SCARED keyframe (one frame;
///    `left_depth_map.tiff`, H×W×3 XYZ in mm, is read as ground-truth depth when present);
///  - a directory with `left/` and `right/` folders of images (sorted by name, paired by order);
///  - a video file (.mp4, .avi, .mkv, .mov): a stacked (SCARED `data/rgb.mp4`) or side-by-side
///    stereo video.
/// Throws trocar::ConfigError naming the path for a missing calibration, an empty sequence, or a
/// path that is none of these.
std::unique_ptr<StereoSequence> OpenSequence(const std::filesystem::path& path, const OpenOptions& options = {});

/// A live stereo camera: `device` is a camera index ("0") or anything cv::VideoCapture opens (a
/// stream URL, a GStreamer pipeline), its frames packed as options.layout says; options.calibration
/// is required. Frames are stamped on the steady clock from the first; size() is nullopt. Throws
/// trocar::ConfigError naming the device when it cannot be opened.
std::unique_ptr<StereoSequence> OpenStereoCamera(const std::string& device, const OpenOptions& options);

/// Writes trocar's recorded format: frames under `dir/frames/`, the calibration, and
/// `sequence.json`, rewritten atomically after every frame (an interrupted recording is a valid,
/// shorter sequence).
class RecordingWriter {
 public:
  RecordingWriter(const std::filesystem::path& dir, const StereoCalibration& calib);
  /// Writes one frame's images (and its ground truth when present), atomically.
  void Append(const StereoFrame& frame);
  [[nodiscard]] long frames() const { return static_cast<long>(entries_.size()); }

 private:
  std::filesystem::path dir_;
  std::vector<std::string> entries_;  // serialised frame records of sequence.json
};

}  // namespace trocar::datasets
