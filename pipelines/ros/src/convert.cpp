#include "convert.hpp"

#include <sensor_msgs/point_cloud2_iterator.h>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <octomap/OcTree.h>

#include <cmath>
#include <cstring>
#include <map>
#include <sstream>

#include "trocar/common/status.hpp"

namespace trocar::roslink {
namespace {

ros::Time Stamp(double s) { return s > 0.0 ? ros::Time(s) : ros::Time(); }

template <typename Array>
void PutMatrix(const cv::Mat& m, Array* out) {
  for (int r = 0; r < m.rows; ++r) {
    for (int c = 0; c < m.cols; ++c) (*out)[static_cast<std::size_t>(r * m.cols + c)] = m.at<double>(r, c);
  }
}

template <typename Array>
cv::Mat GetMatrix(const Array& a, int rows, int cols) {
  cv::Mat m(rows, cols, CV_64F);
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < cols; ++c) m.at<double>(r, c) = a[static_cast<std::size_t>(r * cols + c)];
  }
  return m;
}

cv::Mat Eigen3ToCv(const Mat3& M) {
  cv::Mat m(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) m.at<double>(r, c) = M(r, c);
  }
  return m;
}

Mat3 CvToEigen3(const cv::Mat& m) {
  Mat3 M;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) M(r, c) = m.at<double>(r, c);
  }
  return M;
}

std::string DistortionModel(std::size_t n) {
  return n == 8 ? "rational_polynomial" : "plumb_bob";
}

}  // namespace

geometry_msgs::Pose ToPose(const Pose3& T) {
  geometry_msgs::Pose p;
  p.position.x = T.translation().x();
  p.position.y = T.translation().y();
  p.position.z = T.translation().z();
  const Eigen::Quaterniond q(T.linear());
  p.orientation.w = q.w();
  p.orientation.x = q.x();
  p.orientation.y = q.y();
  p.orientation.z = q.z();
  return p;
}

Pose3 FromPose(const geometry_msgs::Pose& p) {
  Pose3 T = Pose3::Identity();
  T.translation() = Vec3(p.position.x, p.position.y, p.position.z);
  Eigen::Quaterniond q(p.orientation.w, p.orientation.x, p.orientation.y, p.orientation.z);
  T.linear() = q.norm() > 0.0 ? q.normalized().toRotationMatrix() : Mat3::Identity();
  return T;
}

sensor_msgs::JointState ToJointState(const control::JointState& q, const std::vector<std::string>& names) {
  sensor_msgs::JointState m;
  m.header.stamp = Stamp(q.stamp_s);
  for (std::size_t i = 0; i < q.size; ++i) {
    m.name.push_back(i < names.size() ? names[i] : "joint_" + std::to_string(i + 1));
    m.position.push_back(q.position[i]);
    m.velocity.push_back(q.velocity[i]);
  }
  return m;
}

bool FromJointState(const sensor_msgs::JointState& m, control::JointState* q, std::string* problem) {
  if (m.position.size() > q->position.size()) {
    *problem = "measured_js has " + std::to_string(m.position.size()) + " joints, more than " +
               std::to_string(q->position.size());
    return false;
  }
  control::JointState out;
  out.size = m.position.size();
  out.stamp_s = m.header.stamp.toSec();
  for (std::size_t i = 0; i < out.size; ++i) {
    if (!std::isfinite(m.position[i])) {
      *problem = "measured_js position " + std::to_string(i) + " is not finite";
      return false;
    }
    out.position[i] = m.position[i];
    out.velocity[i] = i < m.velocity.size() && std::isfinite(m.velocity[i]) ? m.velocity[i] : 0.0;
  }
  *q = out;
  return true;
}

sensor_msgs::Image ToImage(const cv::Mat& m, const std::string& frame_id, double stamp_s) {
  sensor_msgs::Image im;
  im.header.frame_id = frame_id;
  im.header.stamp = Stamp(stamp_s);
  switch (m.type()) {
    case CV_8UC3: im.encoding = "bgr8"; break;
    case CV_8UC1: im.encoding = "mono8"; break;
    case CV_16UC1: im.encoding = "mono16"; break;
    case CV_32FC1: im.encoding = "32FC1"; break;
    default: throw ConfigError("ToImage: unsupported OpenCV type " + std::to_string(m.type()));
  }
  im.height = static_cast<std::uint32_t>(m.rows);
  im.width = static_cast<std::uint32_t>(m.cols);
  im.is_bigendian = 0;
  im.step = static_cast<std::uint32_t>(m.cols * m.elemSize());
  im.data.resize(static_cast<std::size_t>(im.step) * im.height);
  for (int r = 0; r < m.rows; ++r) std::memcpy(&im.data[static_cast<std::size_t>(r) * im.step], m.ptr(r), im.step);
  return im;
}

namespace {

// A view of the message's pixels as a cv::Mat of `type` (no copy), or empty on a size mismatch.
cv::Mat View(const sensor_msgs::Image& m, int type, std::string* problem) {
  const std::size_t row = static_cast<std::size_t>(m.width) * CV_ELEM_SIZE(type);
  if (m.height == 0 || m.width == 0 || m.step < row || m.data.size() < static_cast<std::size_t>(m.step) * m.height) {
    *problem = "image " + std::to_string(m.width) + "x" + std::to_string(m.height) + " (" + m.encoding + ", step " +
               std::to_string(m.step) + ") holds " + std::to_string(m.data.size()) + " bytes";
    return {};
  }
  return cv::Mat(static_cast<int>(m.height), static_cast<int>(m.width), type, const_cast<std::uint8_t*>(m.data.data()),
                 m.step);
}

}  // namespace

cv::Mat ImageToBgr(const sensor_msgs::Image& m, std::string* problem) {
  cv::Mat out;
  if (m.encoding == "bgr8") {
    const cv::Mat v = View(m, CV_8UC3, problem);
    if (!v.empty()) out = v.clone();
  } else if (m.encoding == "rgb8") {
    const cv::Mat v = View(m, CV_8UC3, problem);
    if (!v.empty()) cv::cvtColor(v, out, cv::COLOR_RGB2BGR);
  } else if (m.encoding == "bgra8" || m.encoding == "rgba8") {
    const cv::Mat v = View(m, CV_8UC4, problem);
    if (!v.empty()) cv::cvtColor(v, out, m.encoding == "bgra8" ? cv::COLOR_BGRA2BGR : cv::COLOR_RGBA2BGR);
  } else if (m.encoding == "mono8") {
    const cv::Mat v = View(m, CV_8UC1, problem);
    if (!v.empty()) cv::cvtColor(v, out, cv::COLOR_GRAY2BGR);
  } else {
    *problem = "image encoding '" + m.encoding + "' is not one of bgr8, rgb8, bgra8, rgba8, mono8";
  }
  return out;
}

cv::Mat ImageToDepth(const sensor_msgs::Image& m, std::string* problem) {
  cv::Mat out;
  if (m.encoding == "32FC1") {
    const cv::Mat v = View(m, CV_32FC1, problem);
    if (!v.empty()) out = v.clone();
  } else if (m.encoding == "16UC1" || m.encoding == "mono16") {
    const cv::Mat v = View(m, CV_16UC1, problem);
    if (!v.empty()) {
      v.convertTo(out, CV_32F, 1e-3);
      out.setTo(NAN, v == 0);  // 0 mm: unknown
    }
  } else {
    *problem = "depth encoding '" + m.encoding + "' is not 32FC1 or 16UC1";
  }
  return out;
}

cv::Mat CompressedToBgr(const sensor_msgs::CompressedImage& m, std::string* problem) {
  if (m.data.empty()) {
    *problem = "compressed image is empty";
    return {};
  }
  cv::Mat out = cv::imdecode(cv::Mat(1, static_cast<int>(m.data.size()), CV_8UC1, const_cast<std::uint8_t*>(m.data.data())),
                             cv::IMREAD_COLOR);
  if (out.empty()) *problem = "compressed image (format '" + m.format + "') does not decode";
  return out;
}

void ToCameraInfo(const StereoCalibration& c, const std::string& left_frame, const std::string& right_frame,
                  sensor_msgs::CameraInfo* left, sensor_msgs::CameraInfo* right) {
  const cv::Size size(c.width, c.height);
  const cv::Mat K1 = Eigen3ToCv(c.left.K), K2 = Eigen3ToCv(c.right.K), R = Eigen3ToCv(c.R_right_left);
  const cv::Mat D1(c.left.distortion, true), D2(c.right.distortion, true);
  const cv::Mat T = (cv::Mat_<double>(3, 1) << c.t_right_left_m.x(), c.t_right_left_m.y(), c.t_right_left_m.z());
  cv::Mat R1, R2, P1, P2, Q;
  cv::stereoRectify(K1, D1.reshape(1, 1), K2, D2.reshape(1, 1), size, R, T, R1, R2, P1, P2, Q, cv::CALIB_ZERO_DISPARITY, 0.0);
  const auto fill = [&](sensor_msgs::CameraInfo* m, const std::string& frame, const CameraIntrinsics& in,
                        const cv::Mat& Rr, const cv::Mat& P) {
    m->header.frame_id = frame;
    m->width = static_cast<std::uint32_t>(c.width);
    m->height = static_cast<std::uint32_t>(c.height);
    m->distortion_model = DistortionModel(in.distortion.size());
    m->D = in.distortion;
    PutMatrix(Eigen3ToCv(in.K), &m->K);
    PutMatrix(Rr, &m->R);
    PutMatrix(P, &m->P);
  };
  fill(left, left_frame, c.left, R1, P1);
  fill(right, right_frame, c.right, R2, P2);
}

StereoCalibration FromCameraInfo(const sensor_msgs::CameraInfo& left, const sensor_msgs::CameraInfo& right) {
  const auto fail = [](const std::string& what) { throw ConfigError("camera_info: " + what); };
  if (left.width == 0 || left.height == 0) fail("left width/height are 0 (an uncalibrated camera)");
  if (left.width != right.width || left.height != right.height) {
    fail("left is " + std::to_string(left.width) + "x" + std::to_string(left.height) + ", right " +
         std::to_string(right.width) + "x" + std::to_string(right.height));
  }
  for (const auto* m : {&left, &right}) {
    const std::size_t n = m->D.size();
    if (n != 0 && n != 4 && n != 5 && n != 8 && n != 12 && n != 14) fail("D has " + std::to_string(n) + " coefficients");
    if (!(m->K[0] > 0.0) || !(m->K[4] > 0.0)) fail("K has no focal length");
  }
  StereoCalibration c;
  c.width = static_cast<int>(left.width);
  c.height = static_cast<int>(left.height);
  c.left.K = CvToEigen3(GetMatrix(left.K, 3, 3));
  c.right.K = CvToEigen3(GetMatrix(right.K, 3, 3));
  c.left.distortion = left.D;
  c.right.distortion = right.D;
  const Mat3 R1 = CvToEigen3(GetMatrix(left.R, 3, 3)), R2 = CvToEigen3(GetMatrix(right.R, 3, 3));
  if (!(right.P[0] > 0.0) || !(right.P[5] > 0.0)) fail("right P has no focal length");
  const Vec3 t_rect(right.P[3] / right.P[0], right.P[7] / right.P[5], 0.0);
  if (!(t_rect.norm() > 0.0)) fail("right P has no baseline (Tx = 0): not a stereo pair");
  c.R_right_left = R2.transpose() * R1;
  c.t_right_left_m = R2.transpose() * t_rect;
  return c;
}

visualization_msgs::MarkerArray CapsuleMarkers(const std::vector<Capsule>& capsules, const std::string& frame_id,
                                               double stamp_s, const std::string& ns) {
  std::vector<mapping::InstrumentTrack> tracks;
  for (const Capsule& c : capsules) {
    mapping::InstrumentTrack t;
    t.id = static_cast<int>(tracks.size());
    t.rcm_W = c.axis.a;
    t.tip_W = c.axis.b;
    t.radius_m = c.radius_m;
    t.tip_velocity_W = Vec3::Constant(NAN);  // no arrow
    tracks.push_back(t);
  }
  return TrackMarkers(tracks, frame_id, stamp_s, ns);
}

namespace {

// An RViz CYLINDER marker's pose and scale for a rod from a to b of this radius (the marker's z
// axis along the rod, its centre at the midpoint).
void RodCylinder(const Vec3& a, const Vec3& b, double radius_m, visualization_msgs::Marker* m) {
  const Vec3 d = b - a;
  const double len = d.norm();
  Pose3 T = Pose3::Identity();
  T.translation() = 0.5 * (a + b);
  if (len > 0.0) T.linear() = Eigen::Quaterniond::FromTwoVectors(Vec3::UnitZ(), d / len).toRotationMatrix();
  m->pose = ToPose(T);
  m->scale.x = m->scale.y = 2.0 * radius_m;
  m->scale.z = len;
}

}  // namespace

visualization_msgs::MarkerArray TrackMarkers(const std::vector<mapping::InstrumentTrack>& tracks,
                                             const std::string& frame_id, double stamp_s, const std::string& ns) {
  visualization_msgs::MarkerArray out;
  visualization_msgs::Marker clear;
  clear.header.frame_id = frame_id;
  clear.header.stamp = Stamp(stamp_s);
  clear.ns = ns;
  clear.action = visualization_msgs::Marker::DELETEALL;
  out.markers.push_back(clear);
  for (const mapping::InstrumentTrack& t : tracks) {
    if (t.id < 0) throw ConfigError("instrument markers: track id " + std::to_string(t.id) + " is negative");
    visualization_msgs::Marker m;
    m.header.frame_id = frame_id;
    m.header.stamp = Stamp(stamp_s);
    m.ns = ns;
    m.action = visualization_msgs::Marker::ADD;
    m.color.r = 0.2f, m.color.g = 0.6f, m.color.b = 1.0f, m.color.a = 0.8f;
    m.id = 4 * t.id;
    m.type = visualization_msgs::Marker::CYLINDER;
    RodCylinder(t.rcm_W, t.tip_W, t.radius_m, &m);
    out.markers.push_back(m);
    for (int k = 1; k <= 2; ++k) {
      m.id = 4 * t.id + k;
      m.type = visualization_msgs::Marker::SPHERE;
      Pose3 S = Pose3::Identity();
      S.translation() = k == 1 ? t.rcm_W : t.tip_W;
      m.pose = ToPose(S);
      m.scale.x = m.scale.y = m.scale.z = 2.0 * t.radius_m;
      out.markers.push_back(m);
    }
    if (t.tip_velocity_W.allFinite()) {
      m.id = 4 * t.id + 3;
      m.type = visualization_msgs::Marker::ARROW;
      m.pose = ToPose(Pose3::Identity());
      m.color.r = 1.0f, m.color.g = 0.5f, m.color.b = 0.0f;
      m.scale.x = 0.001, m.scale.y = 0.002, m.scale.z = 0.0;  // shaft and head diameters, m
      geometry_msgs::Point a, b;
      a.x = t.tip_W.x(), a.y = t.tip_W.y(), a.z = t.tip_W.z();
      const Vec3 e = t.tip_W + t.tip_velocity_W * 1.0;
      b.x = e.x(), b.y = e.y(), b.z = e.z();
      m.points = {a, b};
      out.markers.push_back(m);
    }
  }
  return out;
}

namespace {

geometry_msgs::Point ToPoint(const Vec3& p) {
  geometry_msgs::Point q;
  q.x = p.x(), q.y = p.y(), q.z = p.z();
  return q;
}

}  // namespace

visualization_msgs::MarkerArray PlanMarkers(const PlanDisplay& plan, const std::string& frame_id, double stamp_s) {
  visualization_msgs::MarkerArray out;
  visualization_msgs::Marker base;
  base.header.frame_id = frame_id;
  base.header.stamp = Stamp(stamp_s);
  base.ns = "plan";
  base.action = visualization_msgs::Marker::DELETEALL;
  out.markers.push_back(base);
  base.action = visualization_msgs::Marker::ADD;
  base.pose = ToPose(Pose3::Identity());
  const auto add = [&](PlanMarker id, int type, double scale, float r, float g, float b) -> visualization_msgs::Marker& {
    visualization_msgs::Marker m = base;
    m.id = id;
    m.type = type;
    m.scale.x = m.scale.y = m.scale.z = scale;
    m.color.r = r, m.color.g = g, m.color.b = b, m.color.a = 1.0f;
    out.markers.push_back(m);
    return out.markers.back();
  };
  RodCylinder(plan.rcm_W, plan.tip_W, plan.shaft_radius_m,
              &add(kPlanTool, visualization_msgs::Marker::CYLINDER, 0.0, 1.0f, 0.55f, 0.1f));
  Pose3 T = Pose3::Identity();
  T.translation() = plan.tip_W;
  add(kPlanTip, visualization_msgs::Marker::SPHERE, 2.0 * plan.shaft_radius_m, 1.0f, 0.55f, 0.1f).pose = ToPose(T);
  const auto points = [](const std::vector<Vec3>& ps, visualization_msgs::Marker* m) {
    for (const Vec3& p : ps) m->points.push_back(ToPoint(p));
  };
  if (plan.path_W.size() >= 2) points(plan.path_W, &add(kPlanPath, visualization_msgs::Marker::LINE_STRIP, 0.001, 0.2f, 0.9f, 0.3f));
  if (!plan.path_W.empty()) {
    points(plan.path_W, &add(kPlanPathPoints, visualization_msgs::Marker::SPHERE_LIST, 0.002, 0.2f, 0.9f, 0.3f));
  }
  points({plan.approach_W, plan.push_W, plan.safe_W}, &add(kPlanGoals, visualization_msgs::Marker::SPHERE_LIST, 0.003, 1.0f, 0.9f, 0.1f));
  if (plan.trail_W.size() >= 2) points(plan.trail_W, &add(kPlanTrail, visualization_msgs::Marker::LINE_STRIP, 0.0006, 0.9f, 0.9f, 0.9f));
  T.translation() = plan.reference_tip_W;
  add(kPlanReference, visualization_msgs::Marker::SPHERE, 0.0025, 0.9f, 0.2f, 0.9f).pose = ToPose(T);
  T.translation() = plan.tip_W + Vec3(0.0, 0.0, 0.012);
  visualization_msgs::Marker& text = add(kPlanState, visualization_msgs::Marker::TEXT_VIEW_FACING, 0.006, 1.0f, 1.0f, 1.0f);
  text.pose = ToPose(T);
  text.text = plan.state;
  return out;
}

bool FromTrackMarkers(const visualization_msgs::MarkerArray& arr, const std::string& ns,
                      std::vector<mapping::InstrumentTrack>* tracks, std::string* problem) {
  struct Parts {
    const visualization_msgs::Marker* part[4] = {nullptr, nullptr, nullptr, nullptr};
  };
  std::map<int, Parts> by_id;
  for (const visualization_msgs::Marker& m : arr.markers) {
    if (m.ns != ns || m.action != visualization_msgs::Marker::ADD) continue;
    if (m.id < 0) {
      *problem = "marker " + ns + "/" + std::to_string(m.id) + ": negative id";
      return false;
    }
    by_id[m.id / 4].part[m.id % 4] = &m;
  }
  tracks->clear();
  const auto point = [](const geometry_msgs::Point& p) { return Vec3(p.x, p.y, p.z); };
  for (const auto& [id, parts] : by_id) {
    const std::string name = ns + "/" + std::to_string(4 * id);
    if (!parts.part[0] || !parts.part[1] || !parts.part[2] || !parts.part[3]) {
      *problem = "instrument " + name + ": needs its cylinder, two spheres and velocity arrow (ids 4·id … 4·id + 3)";
      return false;
    }
    mapping::InstrumentTrack t;
    t.id = id;
    t.rcm_W = point(parts.part[1]->pose.position);
    t.tip_W = point(parts.part[2]->pose.position);
    t.radius_m = 0.5 * parts.part[2]->scale.x;
    t.stamp_s = parts.part[2]->header.stamp.toSec();
    const auto& pts = parts.part[3]->points;
    if (pts.size() != 2) {
      *problem = "instrument " + name + ": its velocity arrow needs 2 points, has " + std::to_string(pts.size());
      return false;
    }
    t.tip_velocity_W = point(pts[1]) - point(pts[0]);  // the distance covered in 1 s
    if (!t.rcm_W.allFinite() || !t.tip_W.allFinite() || !t.tip_velocity_W.allFinite() || !(t.radius_m >= 0.0)) {
      *problem = "instrument " + name + ": non-finite position or velocity, or a negative radius";
      return false;
    }
    tracks->push_back(t);
  }
  return true;
}

sensor_msgs::PointCloud2 ToPointCloud2(const std::vector<Vec3>& points_W, const std::string& frame_id, double stamp_s) {
  sensor_msgs::PointCloud2 c;
  c.header.frame_id = frame_id;
  c.header.stamp = Stamp(stamp_s);
  sensor_msgs::PointCloud2Modifier mod(c);
  mod.setPointCloud2FieldsByString(1, "xyz");
  mod.resize(points_W.size());
  c.is_dense = true;
  if (points_W.empty()) return c;  // ROS's iterators take &data.front(): undefined on an empty cloud
  sensor_msgs::PointCloud2Iterator<float> x(c, "x"), y(c, "y"), z(c, "z");
  for (const Vec3& p : points_W) {
    *x = static_cast<float>(p.x());
    *y = static_cast<float>(p.y());
    *z = static_cast<float>(p.z());
    ++x, ++y, ++z;
  }
  return c;
}

octomap_msgs::Octomap ToOctomapMsg(const std::string& data, double resolution_m, const std::string& frame_id,
                                   double stamp_s) {
  octomap_msgs::Octomap m;
  m.header.frame_id = frame_id;
  m.header.stamp = Stamp(stamp_s);
  m.binary = true;
  m.id = "OcTree";
  m.resolution = resolution_m;
  m.data.resize(data.size());
  std::memcpy(m.data.data(), data.data(), data.size());
  return m;
}

bool FromOctomapMsg(const octomap_msgs::Octomap& m, std::string* data, double* resolution_m, std::string* problem) {
  if (m.id != "OcTree") {
    *problem = "octomap id '" + m.id + "': only OcTree maps are read";
    return false;
  }
  if (!(m.resolution > 0.0) || !std::isfinite(m.resolution)) {
    *problem = "octomap resolution " + std::to_string(m.resolution) + " must be > 0";
    return false;
  }
  *resolution_m = m.resolution;
  data->assign(reinterpret_cast<const char*>(m.data.data()), m.data.size());
  octomap::OcTree tree(m.resolution);
  std::istringstream in(*data);
  if (m.binary ? !tree.readBinaryData(in) : !tree.readData(in)) {
    *problem = std::string("octomap data: OctoMap cannot read ") + std::to_string(m.data.size()) + " bytes as a " +
               (m.binary ? "binary" : "full") + " OcTree";
    return false;
  }
  if (!m.binary) {  // the full tree's occupancy as the binary stream
    std::ostringstream out;
    tree.writeBinaryData(out);
    *data = out.str();
  }
  return true;
}

}  // namespace trocar::roslink
