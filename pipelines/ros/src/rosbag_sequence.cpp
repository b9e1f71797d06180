#include "rosbag_sequence.hpp"

#include <rosbag/bag.h>
#include <rosbag/view.h>

#include <opencv2/imgcodecs.hpp>

#include <boost/make_shared.hpp>

#include <algorithm>
#include <cctype>
#include <cstdint>
#include <deque>
#include <map>
#include <optional>

#include "bag_check.hpp"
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

// ROS 1 deserialisation sizes a vector from its length prefix before it checks that the bytes are
// there (a flipped byte in a CameraInfo's D asks for 22 GB): each message's serialised bytes are
// walked first, every length checked against what remains, and only then deserialised.
class LayoutWalk {
 public:
  LayoutWalk(const std::uint8_t* p, std::size_t n) : p_(p), left_(n) {}
  void Skip(std::size_t n) {
    if (n > left_) throw ConfigError("message cut off (" + std::to_string(n) + " bytes needed, " + std::to_string(left_) + " left)");
    p_ += n;
    left_ -= n;
  }
  void Array(std::size_t element_bytes) {  // uint32 length, then the elements
    const std::uint8_t* q = p_;
    Skip(4);
    const std::uint32_t n = static_cast<std::uint32_t>(q[0]) | (static_cast<std::uint32_t>(q[1]) << 8) |
                            (static_cast<std::uint32_t>(q[2]) << 16) | (static_cast<std::uint32_t>(q[3]) << 24);
    if (n > left_ / element_bytes) {
      throw ConfigError("message array of " + std::to_string(n) + " elements in " + std::to_string(left_) + " bytes");
    }
    Skip(n * element_bytes);
  }
  void Header() {  // std_msgs/Header: seq, stamp, frame_id
    Skip(4 + 8);
    Array(1);
  }
 private:
  const std::uint8_t* p_;
  std::size_t left_;
};

void WalkLayout(LayoutWalk* w, const sensor_msgs::Image*) {
  w->Header();
  w->Skip(8);    // height, width
  w->Array(1);   // encoding
  w->Skip(1 + 4);  // is_bigendian, step
  w->Array(1);   // data
}
void WalkLayout(LayoutWalk* w, const sensor_msgs::CompressedImage*) {
  w->Header();
  w->Array(1);  // format
  w->Array(1);  // data
}
void WalkLayout(LayoutWalk* w, const sensor_msgs::CameraInfo*) {
  w->Header();
  w->Skip(8);   // height, width
  w->Array(1);  // distortion_model
  w->Array(8);  // D
  w->Skip(8 * (9 + 9 + 12) + 8 + 4 * 4 + 1);  // K, R, P; binning x, y; roi x, y, height, width, do_rectify
}

// The message of `m` as a T, its bytes checked first; null if the bag's type is another (MD5).
template <class T>
boost::shared_ptr<T> Decode(const rosbag::MessageInstance& m) {
  if (m.getMD5Sum() != ros::message_traits::MD5Sum<T>::value()) return {};
  std::vector<std::uint8_t> bytes(m.size());
  ros::serialization::OStream out(bytes.data(), static_cast<std::uint32_t>(bytes.size()));
  m.write(out);
  LayoutWalk walk(bytes.data(), bytes.size());
  WalkLayout(&walk, static_cast<const T*>(nullptr));
  auto msg = boost::make_shared<T>();
  ros::serialization::IStream in(bytes.data(), static_cast<std::uint32_t>(bytes.size()));
  ros::serialization::deserialize(in, *msg);
  return msg;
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
    std::error_code ec;
    if (!fs::is_regular_file(path, ec)) Fail("no such bag file");
    CheckBagStructure(path);  // rosbag trusts the file's lengths
    try {
      Open(o);
    } catch (const ConfigError&) {
      throw;
    } catch (const std::exception& e) {  // rosbag's and ROS's own errors on what the check cannot see
      Fail(std::string("not a readable ROS bag (") + e.what() + ")");
    }
  }

  [[noreturn]] void Fail(const std::string& what) const { throw ConfigError(path_.string() + ": " + what); }

  void Open(const RosbagOptions& o) {
    bag_.open(path_.string(), rosbag::bagmode::Read);
    std::map<std::string, std::string> types;
    {
      rosbag::View all(bag_);
      for (const rosbag::ConnectionInfo* c : all.getConnections()) types[c->topic] = c->datatype;
    }
    const auto pick = [&](const std::string& given, const std::string& side, bool info) -> std::string {
      if (!given.empty()) {
        const auto it = types.find(given);
        if (it == types.end()) Fail("topic " + given + " is not in the bag");
        const bool ok = info ? it->second == kInfo : (it->second == kImage || it->second == kCompressed);
        if (!ok) Fail("topic " + given + " is " + it->second + ", not " + (info ? kInfo : kImage + " or " + kCompressed));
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
        Fail("several " + side + " image topics (" + list.substr(1) + "): choose one (--" + side + "-topic)");
      }
      if (found.empty()) Fail("no " + side + " image topic (sensor_msgs/Image or CompressedImage with '" + side + "' in its name)");
      return found.front();
    };
    left_ = pick(o.topics.left_image, "left", false);
    right_ = pick(o.topics.right_image, "right", false);
    if (left_ == right_) Fail("left and right image topics are the same: " + left_);
    if (!o.calibration.empty()) {
      calib_ = datasets::ReadStereoCalibration(o.calibration);
    } else {
      const std::string li = pick(o.topics.left_info, "left", true), ri = pick(o.topics.right_info, "right", true);
      if (li.empty() || ri.empty()) {
        Fail("no sensor_msgs/CameraInfo beside " + (li.empty() ? left_ : right_) + " (give --calib)");
      }
      sensor_msgs::CameraInfo::ConstPtr l, r;
      rosbag::View v(bag_, rosbag::TopicQuery(std::vector<std::string>{li, ri}));
      for (const rosbag::MessageInstance& m : v) {
        if (m.getTopic() == li && !l) l = Decode<sensor_msgs::CameraInfo>(m);
        if (m.getTopic() == ri && !r) r = Decode<sensor_msgs::CameraInfo>(m);
        if (l && r) break;
      }
      if (!l || !r) Fail("CameraInfo topics " + li + " and " + ri + " hold no message");
      try {
        calib_ = FromCameraInfo(*l, *r);
      } catch (const ConfigError& e) {
        Fail(std::string(e.what()) + " (topics " + li + ", " + ri + ")");
      }
    }
    view_ = std::make_unique<rosbag::View>(bag_, rosbag::TopicQuery(std::vector<std::string>{left_, right_}));
    frames_ = static_cast<long>(rosbag::View(bag_, rosbag::TopicQuery(left_)).size());
    if (frames_ == 0) Fail("topic " + left_ + " holds no image");
    it_ = view_->begin();
  }

  [[nodiscard]] const StereoCalibration& calibration() const override { return calib_; }
  [[nodiscard]] std::optional<long> size() const override { return frames_; }
  [[nodiscard]] std::string description() const override {
    return "ROS bag " + path_.string() + " (" + left_ + ", " + right_ + ")";
  }

  datasets::ReadResult Next(datasets::StereoFrame* frame, std::string* problem) override {
    try {
      return Pull(frame, problem);
    } catch (const ConfigError&) {
      throw;
    } catch (const std::exception& e) {  // rosbag failing to read a chunk the structure check passed
      Fail("cannot read past left image #" + std::to_string(next_index_) + " (" + e.what() + ")");
    }
  }

 private:
  datasets::ReadResult Pull(datasets::StereoFrame* frame, std::string* problem) {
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
      try {
        if (m.getDataType() == kImage) {
          const auto msg = Decode<sensor_msgs::Image>(m);
          if (!msg) throw ConfigError("not a " + kImage + " (its MD5 sum is " + m.getMD5Sum() + ")");
          header = msg->header.stamp;
          im.bgr = ImageToBgr(*msg, &im.problem);
        } else {
          const auto msg = Decode<sensor_msgs::CompressedImage>(m);
          if (!msg) throw ConfigError("not a " + kCompressed + " (its MD5 sum is " + m.getMD5Sum() + ")");
          header = msg->header.stamp;
          im.bgr = CompressedToBgr(*msg, &im.problem);
        }
      } catch (const std::exception& e) {  // a message whose bytes do not decode: that image is skipped
        im.problem = std::string("message does not decode: ") + e.what();
      }
      im.stamp = header.isZero() ? m.getTime().toSec() : header.toSec();
      (m.getTopic() == left_ ? lefts_ : rights_).push_back(std::move(im));
      ++it_;
    }
  }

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

long WriteStereoBag(datasets::StereoSequence* seq, const fs::path& bag, bool compressed, double t0_s,
                    const std::string& chunks) {
  const std::map<std::string, rosbag::CompressionType> kinds = {
      {"none", rosbag::compression::Uncompressed}, {"bz2", rosbag::compression::BZ2}, {"lz4", rosbag::compression::LZ4}};
  const auto kind = kinds.find(chunks);
  if (kind == kinds.end()) throw ConfigError("chunk compression '" + chunks + "': expected none, bz2 or lz4");
  long written = 0;
  // Written whole: datasets::WriteAllOrNothing removes the temporary file on any failure.
  datasets::WriteAllOrNothing({{bag, [&](const fs::path& tmp) {
    rosbag::Bag out;
    OpenBagForWriting(&out, tmp, bag);
    out.setCompression(kind->second);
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
