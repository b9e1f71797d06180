#include "rosbag_sequence.hpp"

#include <rosbag/bag.h>
#include <rosbag/view.h>

#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <cctype>
#include <deque>
#include <map>
#include <optional>

#include "bag_io.hpp"
#include "convert.hpp"
#include "trocar/common/status.hpp"
#include "trocar/datasets/all_or_nothing.hpp"
#include "trocar/datasets/calibration_io.hpp"

namespace trocar::roslink {
namespace {

namespace fs = std::filesystem;

const std::string kImage = "sensor_msgs/Image", kCompressed = "sensor_msgs/CompressedImage",
                  kInfo = "sensor_msgs/CameraInfo";

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

std::string Parent(const std::string& topic) {
  const auto k = topic.rfind('/');
  return k == std::string::npos || k == 0 ? std::string("/") : topic.substr(0, k);
}

// One decoded image message.
struct Image {
  double stamp = 0.0;  // header stamp, or the bag time where the header has none
  cv::Mat bgr;
  std::string problem;
};

class RosbagSequence final : public datasets::StereoSequence {
 public:
  RosbagSequence(const fs::path& path, const RosbagOptions& o) : path_(path), o_(o) {
    const auto fail = [&](const std::string& what) { throw ConfigError(path.string() + ": " + what); };
    std::error_code ec;
    if (!fs::is_regular_file(path, ec)) fail("no such bag file");
    try {
      bag_.open(path.string(), rosbag::bagmode::Read);
    } catch (const std::exception& e) {
      fail(std::string("not a readable ROS bag (") + e.what() + ")");
    }
    std::map<std::string, std::string> types;
    {
      rosbag::View all(bag_);
      for (const rosbag::ConnectionInfo* c : all.getConnections()) types[c->topic] = c->datatype;
    }
    const auto pick = [&](const std::string& given, const std::string& side, bool info) -> std::string {
      if (!given.empty()) {
        const auto it = types.find(given);
        if (it == types.end()) fail("topic " + given + " is not in the bag");
        const bool ok = info ? it->second == kInfo : (it->second == kImage || it->second == kCompressed);
        if (!ok) fail("topic " + given + " is " + it->second + ", not " + (info ? kInfo : kImage + " or " + kCompressed));
        return given;
      }
      std::vector<std::string> found;
      for (const auto& [topic, type] : types) {
        const bool ok = info ? type == kInfo : (type == kImage || type == kCompressed);
        if (ok && Lower(topic).find(side) != std::string::npos) found.push_back(topic);
      }
      if (info) {  // beside the image topic: the same namespace, or its parent's
        const std::string& image = side == "left" ? left_ : right_;
        for (const std::string& ns : {Parent(image), Parent(Parent(image))}) {
          for (const auto& t : found) {
            if (Parent(t) == ns) return t;
          }
        }
        return {};
      }
      if (found.size() > 1) {
        std::vector<std::string> raw;
        for (const auto& t : found) {
          if (Lower(t).find("raw") != std::string::npos && types[t] == kImage) raw.push_back(t);
        }
        if (raw.empty()) {
          for (const auto& t : found) {
            if (Lower(t).find("raw") != std::string::npos) raw.push_back(t);
          }
        }
        if (raw.size() == 1) return raw.front();
        std::string list;
        for (const auto& t : found) list += " " + t;
        fail("several " + side + " image topics (" + list.substr(1) + "): choose one (--" + side + "-topic)");
      }
      if (found.empty()) fail("no " + side + " image topic (sensor_msgs/Image or CompressedImage with '" + side + "' in its name)");
      return found.front();
    };
    left_ = pick(o.topics.left_image, "left", false);
    right_ = pick(o.topics.right_image, "right", false);
    if (left_ == right_) fail("left and right image topics are the same: " + left_);
    if (!o.calibration.empty()) {
      calib_ = datasets::ReadStereoCalibration(o.calibration);
    } else {
      const std::string li = pick(o.topics.left_info, "left", true), ri = pick(o.topics.right_info, "right", true);
      if (li.empty() || ri.empty()) {
        fail("no sensor_msgs/CameraInfo beside " + (li.empty() ? left_ : right_) + " (give --calib)");
      }
      sensor_msgs::CameraInfo::ConstPtr l, r;
      rosbag::View v(bag_, rosbag::TopicQuery(std::vector<std::string>{li, ri}));
      for (const rosbag::MessageInstance& m : v) {
        if (m.getTopic() == li && !l) l = m.instantiate<sensor_msgs::CameraInfo>();
        if (m.getTopic() == ri && !r) r = m.instantiate<sensor_msgs::CameraInfo>();
        if (l && r) break;
      }
      if (!l || !r) fail("CameraInfo topics " + li + " and " + ri + " hold no message");
      try {
        calib_ = FromCameraInfo(*l, *r);
      } catch (const ConfigError& e) {
        fail(std::string(e.what()) + " (topics " + li + ", " + ri + ")");
      }
    }
    view_ = std::make_unique<rosbag::View>(bag_, rosbag::TopicQuery(std::vector<std::string>{left_, right_}));
    frames_ = static_cast<long>(rosbag::View(bag_, rosbag::TopicQuery(left_)).size());
    if (frames_ == 0) fail("topic " + left_ + " holds no image");
    it_ = view_->begin();
  }

  [[nodiscard]] const StereoCalibration& calibration() const override { return calib_; }
  [[nodiscard]] std::optional<long> size() const override { return frames_; }
  [[nodiscard]] std::string description() const override {
    return "ROS bag " + path_.string() + " (" + left_ + ", " + right_ + ")";
  }

  datasets::ReadResult Next(datasets::StereoFrame* frame, std::string* problem) override {
    // Pull messages until the oldest left image has a right partner within the tolerance, or
    // cannot have one any more (a right image newer than it by more than the tolerance, or the
    // end of the bag).
    for (;;) {
      while (!lefts_.empty() && !rights_.empty() && rights_.front().stamp < lefts_.front().stamp - o_.pair_tolerance_s) {
        rights_.pop_front();  // a right image without a left: not a frame
      }
      if (!lefts_.empty()) {
        const Image& l = lefts_.front();
        const bool paired = !rights_.empty() && std::abs(rights_.front().stamp - l.stamp) <= o_.pair_tolerance_s;
        const bool hopeless = (!rights_.empty() && rights_.front().stamp > l.stamp + o_.pair_tolerance_s) ||
                              it_ == view_->end();
        if (paired || hopeless || !l.problem.empty()) return Emit(paired, frame, problem);
      }
      if (it_ == view_->end()) return datasets::ReadResult::kEnd;
      const rosbag::MessageInstance& m = *it_;
      Image im;
      ros::Time header;
      if (m.getDataType() == kImage) {
        const auto msg = m.instantiate<sensor_msgs::Image>();
        header = msg->header.stamp;
        im.bgr = ImageToBgr(*msg, &im.problem);
      } else {
        const auto msg = m.instantiate<sensor_msgs::CompressedImage>();
        header = msg->header.stamp;
        im.bgr = CompressedToBgr(*msg, &im.problem);
      }
      im.stamp = header.isZero() ? m.getTime().toSec() : header.toSec();
      (m.getTopic() == left_ ? lefts_ : rights_).push_back(std::move(im));
      ++it_;
    }
  }

 private:
  datasets::ReadResult Emit(bool paired, datasets::StereoFrame* frame, std::string* problem) {
    Image l = std::move(lefts_.front());
    lefts_.pop_front();
    if (!t0_) t0_ = l.stamp;
    const long index = next_index_++;
    const std::string where = path_.string() + " " + left_ + " #" + std::to_string(index) + " (stamp " +
                              std::to_string(l.stamp) + " s)";
    if (!l.problem.empty()) {
      *problem = where + ": " + l.problem;
      return datasets::ReadResult::kSkipped;
    }
    if (!paired) {
      *problem = where + ": no " + right_ + " image within " + std::to_string(o_.pair_tolerance_s * 1e3) + " ms";
      return datasets::ReadResult::kSkipped;
    }
    Image r = std::move(rights_.front());
    rights_.pop_front();
    if (!r.problem.empty()) {
      *problem = where + ": right: " + r.problem;
      return datasets::ReadResult::kSkipped;
    }
    if (l.bgr.cols != calib_.width || l.bgr.rows != calib_.height || r.bgr.size() != l.bgr.size()) {
      *problem = where + ": images " + std::to_string(l.bgr.cols) + "x" + std::to_string(l.bgr.rows) + " and " +
                 std::to_string(r.bgr.cols) + "x" + std::to_string(r.bgr.rows) + ", calibration " +
                 std::to_string(calib_.width) + "x" + std::to_string(calib_.height);
      return datasets::ReadResult::kSkipped;
    }
    *frame = datasets::StereoFrame{};
    frame->index = index;
    frame->stamp_s = l.stamp - *t0_;
    frame->left = std::move(l.bgr);
    frame->right = std::move(r.bgr);
    frame->source = where;
    return datasets::ReadResult::kFrame;
  }

  fs::path path_;
  RosbagOptions o_;
  rosbag::Bag bag_;
  std::string left_, right_;
  StereoCalibration calib_;
  std::unique_ptr<rosbag::View> view_;
  rosbag::View::iterator it_;
  std::deque<Image> lefts_, rights_;
  long frames_ = 0, next_index_ = 0;
  std::optional<double> t0_;
};

}  // namespace

std::unique_ptr<datasets::StereoSequence> OpenRosbagSequence(const fs::path& bag, const RosbagOptions& options) {
  return std::make_unique<RosbagSequence>(bag, options);
}

long WriteStereoBag(datasets::StereoSequence* seq, const fs::path& bag, bool compressed, double t0_s) {
  long written = 0;
  // Written whole: datasets::WriteAllOrNothing removes the temporary file on any failure.
  datasets::WriteAllOrNothing({{bag, [&](const fs::path& tmp) {
    rosbag::Bag out;
    OpenBagForWriting(&out, tmp, bag);
    sensor_msgs::CameraInfo li, ri;
    ToCameraInfo(seq->calibration(), "stereo_left", "stereo_right", &li, &ri);
    datasets::StereoFrame f;
    std::string problem;
    for (;;) {
      const datasets::ReadResult r = seq->Next(&f, &problem);
      if (r == datasets::ReadResult::kEnd) break;
      if (r == datasets::ReadResult::kSkipped) continue;
      const ros::Time t(t0_s + f.stamp_s);
      li.header.stamp = ri.header.stamp = t;
      for (int side = 0; side < 2; ++side) {
        const std::string ns = side == 0 ? "/stereo/left" : "/stereo/right";
        const cv::Mat& im = side == 0 ? f.left : f.right;
        const std::string frame_id = side == 0 ? "stereo_left" : "stereo_right";
        if (compressed) {
          sensor_msgs::CompressedImage c;
          c.header.stamp = t;
          c.header.frame_id = frame_id;
          c.format = "bgr8; png compressed bgr8";
          cv::imencode(".png", im, c.data);
          out.write(ns + "/image_raw/compressed", t, c);
        } else {
          out.write(ns + "/image_raw", t, ToImage(im, frame_id, t.toSec()));
        }
        out.write(ns + "/camera_info", t, side == 0 ? li : ri);
      }
      ++written;
    }
    out.close();
  }}});
  return written;
}

}  // namespace trocar::roslink
