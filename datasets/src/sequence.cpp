#include "trocar/datasets/sequence.hpp"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>

#include "trocar/common/status.hpp"
#include "trocar/datasets/calibration_io.hpp"
#include "trocar/datasets/frame_io.hpp"
#include "trocar/datasets/image_io.hpp"
#include "trocar/datasets/key_reader.hpp"

namespace trocar::datasets {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

/// Reads a frame's image, turning a bad file into a skip reason instead of an exception.
bool TryRead(const fs::path& path, cv::Mat* out, std::string* problem) {
  try {
    *out = ReadColourImage(path);
    return true;
  } catch (const ConfigError& e) {
    *problem = e.what();
    return false;
  }
}

fs::path FindCalibration(const fs::path& explicit_path, const std::vector<fs::path>& candidates,
                         const fs::path& where) {
  if (!explicit_path.empty()) return explicit_path;
  for (const auto& c : candidates)
    if (fs::is_regular_file(c)) return c;
  std::string names;
  for (const auto& c : candidates) names += (names.empty() ? "" : ", ") + c.filename().string();
  throw ConfigError(where.string() + ": no calibration found (looked for " + names + "; give one with --calib)");
}

StereoCalibration LoadCalibration(const fs::path& path, const cv::Size& image_size) {
  StereoCalibration c = ReadStereoCalibration(path);
  if (c.width == 0) {
    c.width = image_size.width;
    c.height = image_size.height;
  }
  return c;
}

/// SCARED keyframe: one frame, optional ground-truth depth.
class ScaredKeyframe final : public StereoSequence {
 public:
  ScaredKeyframe(const fs::path& dir, const OpenOptions& o) : dir_(dir) {
    const cv::Mat probe = ReadColourImage(dir / "Left_Image.png");
    calib_ = LoadCalibration(
        FindCalibration(o.calibration, {dir / "endoscope_calibration.yaml", dir.parent_path() / "endoscope_calibration.yaml"},
                        dir),
        probe.size());
  }
  const StereoCalibration& calibration() const override { return calib_; }
  std::optional<long> size() const override { return 1; }
  std::string description() const override { return "SCARED keyframe " + dir_.string(); }
  ReadResult Next(StereoFrame* f, std::string* problem) override {
    if (done_) return ReadResult::kEnd;
    done_ = true;
    *f = StereoFrame{};
    f->source = dir_.string();
    if (!TryRead(dir_ / "Left_Image.png", &f->left, problem) || !TryRead(dir_ / "Right_Image.png", &f->right, problem))
      return ReadResult::kSkipped;
    const fs::path gt = dir_ / "left_depth_map.tiff";
    if (fs::is_regular_file(gt)) {
      const cv::Mat xyz = cv::imread(gt.string(), cv::IMREAD_UNCHANGED);
      if (xyz.empty() || xyz.depth() != CV_32F || xyz.channels() != 3) {
        *problem = gt.string() + ": expected an HxWx3 float32 XYZ image (mm)";
        return ReadResult::kSkipped;
      }
      f->depth_m.create(xyz.size(), CV_32F);
      for (int v = 0; v < xyz.rows; ++v)
        for (int u = 0; u < xyz.cols; ++u) {
          const float z = xyz.at<cv::Vec3f>(v, u)[2];  // OpenCV reads TIFF channels as stored (X, Y, Z)
          f->depth_m.at<float>(v, u) = (std::isfinite(z) && z > 0.f) ? z * 1e-3f : std::numeric_limits<float>::quiet_NaN();
        }
    }
    return ReadResult::kFrame;
  }

 private:
  fs::path dir_;
  StereoCalibration calib_;
  bool done_ = false;
};

std::vector<fs::path> ImagesIn(const fs::path& dir) {
  std::vector<fs::path> out;
  for (const auto& e : fs::directory_iterator(dir)) {
    std::string ext = e.path().extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
    if (e.is_regular_file() && (ext == ".png" || ext == ".jpg" || ext == ".jpeg" || ext == ".bmp" || ext == ".tif" || ext == ".tiff"))
      out.push_back(e.path());
  }
  std::sort(out.begin(), out.end());
  return out;
}

/// left/ and right/ folders of images paired by sorted order; frames at 1 Hz stamps unless the
/// options say otherwise (folders carry no time).
class PairFolder final : public StereoSequence {
 public:
  PairFolder(const fs::path& dir, const OpenOptions& o) : dir_(dir), fps_(o.video_fps > 0 ? o.video_fps : 1.0) {
    lefts_ = ImagesIn(dir / "left");
    rights_ = ImagesIn(dir / "right");
    if (lefts_.empty()) throw ConfigError(dir.string() + ": empty sequence (no images in left/)");
    if (lefts_.size() != rights_.size())
      throw ConfigError(dir.string() + ": left/ has " + std::to_string(lefts_.size()) + " images but right/ has " +
                       std::to_string(rights_.size()));
    const fs::path cal = FindCalibration(o.calibration, {dir / "calibration.yaml", dir / "calibration.yml",
                                                         dir / "calibration.xml", dir / "calibration.json"}, dir);
    // The size comes from the first readable image.
    cv::Size size;
    for (const auto& p : lefts_) {
      cv::Mat m;
      std::string ignored;
      if (TryRead(p, &m, &ignored)) {
        size = m.size();
        break;
      }
    }
    calib_ = LoadCalibration(cal, size);
  }
  const StereoCalibration& calibration() const override { return calib_; }
  std::optional<long> size() const override { return static_cast<long>(lefts_.size()); }
  std::string description() const override { return "image pairs " + dir_.string(); }
  ReadResult Next(StereoFrame* f, std::string* problem) override {
    if (next_ >= lefts_.size()) return ReadResult::kEnd;
    const std::size_t i = next_++;
    *f = StereoFrame{};
    f->index = static_cast<long>(i);
    f->stamp_s = static_cast<double>(i) / fps_;
    f->source = lefts_[i].string();
    if (!TryRead(lefts_[i], &f->left, problem) || !TryRead(rights_[i], &f->right, problem)) return ReadResult::kSkipped;
    return ReadResult::kFrame;
  }

 private:
  fs::path dir_;
  double fps_;
  std::vector<fs::path> lefts_, rights_;
  StereoCalibration calib_;
  std::size_t next_ = 0;
};

/// A stereo video: each frame holds both views, stacked or side by side.
// The two views of a packed stereo frame.
void SplitStereo(const cv::Mat& both, StereoLayout layout, StereoFrame* f) {
  if (layout == StereoLayout::kStacked) {
    f->left = both.rowRange(0, both.rows / 2).clone();
    f->right = both.rowRange(both.rows / 2, both.rows / 2 * 2).clone();
  } else {
    f->left = both.colRange(0, both.cols / 2).clone();
    f->right = both.colRange(both.cols / 2, both.cols / 2 * 2).clone();
  }
}

class StereoVideo final : public StereoSequence {
 public:
  StereoVideo(const fs::path& path, const OpenOptions& o) : path_(path), layout_(o.layout) {
    if (!fs::is_regular_file(path)) throw ConfigError(path.string() + ": video not found");
    if (!cap_.open(path.string()) || !cap_.isOpened()) throw ConfigError(path.string() + ": cannot open the video");
    fps_ = o.video_fps > 0 ? o.video_fps : cap_.get(cv::CAP_PROP_FPS);
    if (!(fps_ > 0)) fps_ = 25.0;
    const long n = static_cast<long>(cap_.get(cv::CAP_PROP_FRAME_COUNT));
    if (n > 0) count_ = n;
    const int w = static_cast<int>(cap_.get(cv::CAP_PROP_FRAME_WIDTH)), h = static_cast<int>(cap_.get(cv::CAP_PROP_FRAME_HEIGHT));
    if (w <= 0 || h <= 0) throw ConfigError(path.string() + ": empty sequence (no video frames)");
    const cv::Size view = layout_ == StereoLayout::kStacked ? cv::Size(w, h / 2) : cv::Size(w / 2, h);
    // SCARED keeps the calibration beside data/: look there and beside the video.
    calib_ = LoadCalibration(FindCalibration(o.calibration, {path.parent_path() / "endoscope_calibration.yaml",
                                                             path.parent_path().parent_path() / "endoscope_calibration.yaml"},
                                             path),
                             view);
  }
  const StereoCalibration& calibration() const override { return calib_; }
  std::optional<long> size() const override { return count_; }
  std::string description() const override { return "stereo video " + path_.string(); }
  ReadResult Next(StereoFrame* f, std::string* problem) override {
    cv::Mat both;
    const long i = next_;
    if (!cap_.read(both) || both.empty()) {
      // A decode failure before the known end is a bad frame; try the next one (bounded).
      if (count_ && i < *count_ && failures_ < 16) {
        ++next_;
        ++failures_;
        *problem = path_.string() + ": frame " + std::to_string(i) + " could not be decoded";
        return ReadResult::kSkipped;
      }
      return ReadResult::kEnd;
    }
    ++next_;
    *f = StereoFrame{};
    f->index = i;
    f->stamp_s = static_cast<double>(i) / fps_;
    f->source = path_.string() + "#" + std::to_string(i);
    SplitStereo(both, layout_, f);
    return ReadResult::kFrame;
  }

 private:
  fs::path path_;
  StereoLayout layout_;
  cv::VideoCapture cap_;
  double fps_ = 25.0;
  std::optional<long> count_;
  long next_ = 0;
  int failures_ = 0;
  StereoCalibration calib_;
};

/// A live stereo camera (or stream) through cv::VideoCapture: frames as they come, stamped on the
/// steady clock from the first.
class StereoCamera final : public StereoSequence {
 public:
  StereoCamera(const std::string& device, const OpenOptions& o) : device_(device), layout_(o.layout) {
    if (o.calibration.empty()) throw ConfigError("camera " + device + ": a live camera needs its calibration");
    const bool index = !device.empty() && std::all_of(device.begin(), device.end(), ::isdigit);
    const bool opened = index ? cap_.open(std::stoi(device)) : cap_.open(device);
    if (!opened || !cap_.isOpened()) throw ConfigError("camera " + device + ": cannot open it");
    const int w = static_cast<int>(cap_.get(cv::CAP_PROP_FRAME_WIDTH)), h = static_cast<int>(cap_.get(cv::CAP_PROP_FRAME_HEIGHT));
    if (w <= 0 || h <= 0) throw ConfigError("camera " + device + ": no frame size");
    const cv::Size view = layout_ == StereoLayout::kStacked ? cv::Size(w, h / 2) : cv::Size(w / 2, h);
    calib_ = LoadCalibration(o.calibration, view);
  }
  const StereoCalibration& calibration() const override { return calib_; }
  std::optional<long> size() const override { return std::nullopt; }
  std::string description() const override { return "stereo camera " + device_; }
  ReadResult Next(StereoFrame* f, std::string* problem) override {
    cv::Mat both;
    if (!cap_.read(both) || both.empty()) {
      if (++failures_ <= 16) {
        *problem = "camera " + device_ + ": no frame (" + std::to_string(failures_) + " in a row)";
        return ReadResult::kSkipped;
      }
      return ReadResult::kEnd;
    }
    failures_ = 0;
    const auto now = std::chrono::steady_clock::now();
    if (next_ == 0) start_ = now;
    *f = StereoFrame{};
    f->index = next_++;
    f->stamp_s = std::chrono::duration<double>(now - start_).count();
    f->source = "camera " + device_ + "#" + std::to_string(f->index);
    SplitStereo(both, layout_, f);
    return ReadResult::kFrame;
  }

 private:
  std::string device_;
  StereoLayout layout_;
  cv::VideoCapture cap_;
  long next_ = 0;
  int failures_ = 0;
  std::chrono::steady_clock::time_point start_;
  StereoCalibration calib_;
};

json VecJson(const Vec3& v) { return json::array({v.x(), v.y(), v.z()}); }


/// trocar's recorded format (docs/datasets.md).
class Recording final : public StereoSequence {
 public:
  Recording(const fs::path& dir, const OpenOptions& o) : dir_(dir), index_(LoadJsonInput(dir / "sequence.json")) {
    const KeyNode root(index_);
    if (root["format"].String() != "trocar-sequence") root["format"].Fail("expected \"trocar-sequence\"");
    if (root["version"].Integer() != 1) root["version"].Fail("only version 1 is known");
    if (root["frames"].Size() == 0) root["frames"].Fail("empty sequence");
    const std::string calibration = root["calibration"].String();
    calib_ = ReadStereoCalibration(o.calibration.empty() ? dir / calibration : o.calibration);
    if (calib_.width == 0) root["calibration"].Fail("the calibration has no image size");
  }
  const StereoCalibration& calibration() const override { return calib_; }
  std::optional<long> size() const override { return static_cast<long>(index_.root["frames"].size()); }
  std::string description() const override { return "trocar recording " + dir_.string(); }
  ReadResult Next(StereoFrame* f, std::string* problem) override {
    const KeyNode frames = KeyNode(index_)["frames"];
    if (next_ >= frames.Size()) return ReadResult::kEnd;
    const KeyNode r = frames.At(next_++);
    *f = StereoFrame{};
    try {  // a bad frame entry is a skipped frame (its reason listed), not the end of the sequence
      r.OnlyKeys({"index", "stamp_s", "left", "right", "depth", "labels", "instruments"});
      f->index = static_cast<long>(r["index"].Integer());
      f->stamp_s = r["stamp_s"].Number();
      f->source = (dir_ / r["left"].String()).string();
      if (!TryRead(dir_ / r["left"].String(), &f->left, problem) || !TryRead(dir_ / r["right"].String(), &f->right, problem))
        return ReadResult::kSkipped;
      if (r.Has("depth")) {
        const FloatImage d = ReadFloatTiff(dir_ / r["depth"].String());
        f->depth_m = cv::Mat(d.rows, d.cols, CV_32F, const_cast<float*>(d.data.data())).clone();
      }
      if (r.Has("labels")) {
        const fs::path lp = dir_ / r["labels"].String();
        f->labels = cv::imread(lp.string(), cv::IMREAD_UNCHANGED);
        if (f->labels.empty() || f->labels.type() != CV_16UC1) {
          *problem = lp.string() + ": unreadable or not a 16-bit label image";
          return ReadResult::kSkipped;
        }
      }
      if (r.Has("instruments")) {
        const KeyNode tools = r["instruments"];
        for (std::size_t k = 0; k < tools.Size(); ++k) {
          const KeyNode t = tools.At(k);
          InstrumentPose p;
          p.label = static_cast<int>(t["label"].Integer());
          p.rcm_C = t["rcm_C"].Vector3();
          p.tip_C = t["tip_C"].Vector3();
          p.wrist_C = t["wrist_C"].Vector3();
          p.radius_m = t["radius_m"].Number();
          p.jaw_opening_rad = t.Number("jaw_opening_rad", 0.0);
          f->instruments.push_back(p);
        }
      }
    } catch (const Error& e) {  // ConfigError naming the key, or an unreadable depth TIFF
      *problem = e.what();
      return ReadResult::kSkipped;
    }
    return ReadResult::kFrame;
  }

 private:
  fs::path dir_;
  InputDocument index_;
  StereoCalibration calib_;
  std::size_t next_ = 0;
};

}  // namespace

std::unique_ptr<StereoSequence> OpenSequence(const fs::path& path, const OpenOptions& options) {
  if (fs::is_directory(path)) {
    if (fs::is_regular_file(path / "sequence.json")) return std::make_unique<Recording>(path, options);
    if (fs::is_regular_file(path / "Left_Image.png") || fs::is_regular_file(path / "Right_Image.png"))
      return std::make_unique<ScaredKeyframe>(path, options);
    if (fs::is_directory(path / "left") && fs::is_directory(path / "right"))
      return std::make_unique<PairFolder>(path, options);
    throw ConfigError(path.string() + ": not a sequence (no sequence.json, Left_Image.png, or left/ and right/)");
  }
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  if (ext == ".mp4" || ext == ".avi" || ext == ".mkv" || ext == ".mov") return std::make_unique<StereoVideo>(path, options);
  if (!fs::exists(path)) throw ConfigError(path.string() + ": sequence not found");
  throw ConfigError(path.string() + ": not a sequence (expected a directory or a video file)");
}

std::unique_ptr<StereoSequence> OpenStereoCamera(const std::string& device, const OpenOptions& options) {
  return std::make_unique<StereoCamera>(device, options);
}

RecordingWriter::RecordingWriter(const fs::path& dir, const StereoCalibration& calib) : dir_(dir) {
  if (calib.width <= 0 || calib.height <= 0) throw ConfigError("recording: the calibration needs an image size");
  fs::create_directories(dir / "frames");
  WriteStereoCalibration(dir / "calibration.yaml", calib);
}

void RecordingWriter::Append(const StereoFrame& f) {
  char stem[32];
  std::snprintf(stem, sizeof stem, "frames/%06ld", f.index);
  const std::string s(stem);
  json r = {{"index", f.index}, {"stamp_s", f.stamp_s}, {"left", s + "_left.png"}, {"right", s + "_right.png"},
            {"depth", nullptr}, {"labels", nullptr}};
  std::vector<std::pair<fs::path, std::function<void(const fs::path&)>>> out;
  out.push_back({dir_ / (s + "_left.png"), [&](const fs::path& t) { WriteImage(t, f.left); }});
  out.push_back({dir_ / (s + "_right.png"), [&](const fs::path& t) { WriteImage(t, f.right); }});
  if (!f.depth_m.empty()) {
    r["depth"] = s + "_depth.tiff";
    out.push_back({dir_ / (s + "_depth.tiff"), [&](const fs::path& t) {
                     const cv::Mat d = f.depth_m.isContinuous() ? f.depth_m : f.depth_m.clone();
                     WriteFloatTiff(t, d.rows, d.cols, std::span<const float>(d.ptr<float>(0), d.total()));
                   }});
  }
  if (!f.labels.empty()) {
    r["labels"] = s + "_labels.png";
    out.push_back({dir_ / (s + "_labels.png"), [&](const fs::path& t) { WriteImage(t, f.labels); }});
  }
  json tools = json::array();
  for (const InstrumentPose& p : f.instruments)
    tools.push_back({{"label", p.label}, {"rcm_C", VecJson(p.rcm_C)}, {"tip_C", VecJson(p.tip_C)},
                     {"wrist_C", VecJson(p.wrist_C)}, {"radius_m", p.radius_m}, {"jaw_opening_rad", p.jaw_opening_rad}});
  r["instruments"] = tools;
  WriteAllOrNothing(out);
  entries_.push_back(r.dump());
  std::string index = "{\"format\":\"trocar-sequence\",\"version\":1,\"calibration\":\"calibration.yaml\",\"frames\":[\n";
  for (std::size_t i = 0; i < entries_.size(); ++i) index += (i ? ",\n" : "") + entries_[i];
  index += "\n]}\n";
  WriteAllOrNothing({{dir_ / "sequence.json", TextFile(std::move(index))}});
}

}  // namespace trocar::datasets
