#include "trocar/perception/stereo_rectifier.hpp"

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <string>

#include "trocar/common/status.hpp"

namespace trocar::perception {
namespace {

cv::Mat ToCv(const Mat3& m) {
  cv::Mat out(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) out.at<double>(r, c) = m(r, c);
  return out;
}

std::string SizeText(cv::Size s) { return std::to_string(s.width) + "x" + std::to_string(s.height); }

}  // namespace

StereoRectifier::StereoRectifier(const StereoCalibration& calib, const RectifierParams& params) {
  if (calib.width <= 0 || calib.height <= 0)
    throw ConfigError("stereo rectifier: the calibration has no image size");
  if (params.working_width_px < 0 || params.working_width_px > calib.width)
    throw ConfigError("stereo rectifier: working_width_px " + std::to_string(params.working_width_px) +
                     " must be in [0, " + std::to_string(calib.width) + "]");
  if (!(params.alpha >= 0.0 && params.alpha <= 1.0) && params.alpha != -1.0)
    throw ConfigError("stereo rectifier: alpha must be in [0, 1]");
  source_ = calib;
  params_ = params;
  source_size_ = cv::Size(calib.width, calib.height);
  scale_ = params.working_width_px == 0 ? 1.0 : double(params.working_width_px) / calib.width;
  working_ = calib.Scaled(scale_);
  working_size_ = cv::Size(working_.width, working_.height);

  const cv::Mat K1 = ToCv(working_.left.K), K2 = ToCv(working_.right.K);
  const cv::Mat D1(working_.left.distortion, true), D2(working_.right.distortion, true);
  const cv::Mat R = ToCv(working_.R_right_left);
  const cv::Mat T = (cv::Mat_<double>(3, 1) << working_.t_right_left_m.x(), working_.t_right_left_m.y(),
                     working_.t_right_left_m.z());
  cv::Mat R1, R2, P1, P2, Q;
  cv::stereoRectify(K1, D1, K2, D2, working_size_, R, T, R1, R2, P1, P2, Q, cv::CALIB_ZERO_DISPARITY,
                    params.alpha, working_size_);
  f_ = P1.at<double>(0, 0);
  cx_ = P1.at<double>(0, 2);
  cy_ = P1.at<double>(1, 2);
  baseline_m_ = std::abs(P2.at<double>(0, 3) / P2.at<double>(0, 0));
  if (!(f_ > 0.0) || !(baseline_m_ > 0.0) || std::abs(P2.at<double>(0, 3)) < 1e-12 * f_)
    throw ConfigError("stereo rectifier: degenerate calibration (zero baseline or focal length)");
  if (P2.at<double>(0, 3) > 0.0)
    throw ConfigError("stereo rectifier: the right camera is on the left of the left camera (T.x > 0); swap the images");
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) R_C_rect_(r, c) = R1.at<double>(c, r);

  cv::Mat lx, ly;
  cv::initUndistortRectifyMap(K1, D1, R1, P1, working_size_, CV_32FC1, lx, ly);
  cv::convertMaps(lx, ly, left_map1_, left_map2_, CV_16SC2);
  cv::initUndistortRectifyMap(K2, D2, R2, P2, working_size_, CV_32FC1, right_base_x_, right_base_y_);
  ResetCorrection();

  // The inverse left map: where each unrectified working pixel lands in the rectified image.
  std::vector<cv::Point2f> pixels;
  pixels.reserve(working_size_.area());
  for (int v = 0; v < working_size_.height; ++v)
    for (int u = 0; u < working_size_.width; ++u) pixels.emplace_back(float(u), float(v));
  std::vector<cv::Point2f> rect;
  cv::undistortPoints(pixels, rect, K1, D1, R1, P1);
  left_to_rect_ = cv::Mat(rect, true).reshape(2, working_size_.height);
}

StereoRectifier StereoRectifier::WithExtrinsics(const Mat3& R_right_left, const Vec3& t_right_left_m) const {
  StereoCalibration c = source_;
  c.R_right_left = R_right_left;
  c.t_right_left_m = t_right_left_m;
  return StereoRectifier(c, params_);
}

std::vector<Vec2> StereoRectifier::LeftNormalised(const std::vector<cv::Point2f>& rect_px) const {
  std::vector<Vec2> out;
  out.reserve(rect_px.size());
  for (const cv::Point2f& q : rect_px) {
    const Vec3 ray = R_C_rect_ * Vec3((q.x - cx_) / f_, (q.y - cy_) / f_, 1.0);
    out.emplace_back(ray.x() / ray.z(), ray.y() / ray.z());
  }
  return out;
}

std::vector<Vec2> StereoRectifier::RightNormalised(const std::vector<cv::Point2f>& rect_px) const {
  // The remap tables give, per rectified right pixel, the working-resolution source pixel it
  // samples; bilinear between table entries (the tables are smooth), then undistortPoints.
  std::vector<cv::Point2f> src;
  src.reserve(rect_px.size());
  const auto sample = [](const cv::Mat& t, float x, float y) {
    const int x0 = std::clamp(static_cast<int>(std::floor(x)), 0, t.cols - 2);
    const int y0 = std::clamp(static_cast<int>(std::floor(y)), 0, t.rows - 2);
    const float ax = x - float(x0), ay = y - float(y0);
    const float a = t.at<float>(y0, x0), b = t.at<float>(y0, x0 + 1), c = t.at<float>(y0 + 1, x0),
                d = t.at<float>(y0 + 1, x0 + 1);
    return (1 - ay) * ((1 - ax) * a + ax * b) + ay * ((1 - ax) * c + ax * d);
  };
  for (const cv::Point2f& q : rect_px) src.emplace_back(sample(right_x_, q.x, q.y), sample(right_y_, q.x, q.y));
  std::vector<cv::Point2f> und;
  if (!src.empty())
    cv::undistortPoints(src, und, ToCv(working_.right.K), cv::Mat(working_.right.distortion, true), cv::noArray(),
                        cv::noArray(), cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 20, 1e-10));
  std::vector<Vec2> out;
  out.reserve(und.size());
  for (const cv::Point2f& u : und) out.emplace_back(u.x, u.y);
  return out;
}

void StereoRectifier::ResetCorrection() {
  total_ = {};
  right_x_ = right_base_x_.clone();
  right_y_ = right_base_y_.clone();
  RebuildRightFixed();
}

void StereoRectifier::ApplyCorrection(const VerticalCorrection& delta) {
  // corrected(x, y) = current(x, y + dy(x, y)): resample the current tables themselves.
  cv::Mat sx(working_size_, CV_32FC1), sy(working_size_, CV_32FC1);
  for (int y = 0; y < working_size_.height; ++y) {
    auto* px = sx.ptr<float>(y);
    auto* py = sy.ptr<float>(y);
    for (int x = 0; x < working_size_.width; ++x) {
      const double dy = delta.shift_px + delta.slope_x * (x - cx_) + delta.slope_y * (y - cy_);
      px[x] = float(x);
      py[x] = float(y + dy);
    }
  }
  cv::Mat nx, ny;
  cv::remap(right_x_, nx, sx, sy, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  cv::remap(right_y_, ny, sx, sy, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  right_x_ = nx;
  right_y_ = ny;
  total_.shift_px += delta.shift_px;
  total_.slope_x += delta.slope_x;
  total_.slope_y += delta.slope_y;
  RebuildRightFixed();
}

void StereoRectifier::RebuildRightFixed() {
  // Fresh buffers: copies of a rectifier (saved before a trial correction) share the old ones.
  cv::Mat m1, m2;
  cv::convertMaps(right_x_, right_y_, m1, m2, CV_16SC2);
  right_map1_ = m1;
  right_map2_ = m2;
}

void StereoRectifier::ToWorking(const cv::Mat& image, const char* which, cv::Mat* working) const {
  if (image.size() != source_size_)
    throw ConfigError(std::string(which) + " image is " + SizeText(image.size()) + ", the calibration is for " +
                     SizeText(source_size_));
  if (working_size_ == source_size_) *working = image;
  else cv::resize(image, *working, working_size_, 0, 0, cv::INTER_AREA);
}

void StereoRectifier::Rectify(const cv::Mat& left, const cv::Mat& right, cv::Mat* left_rect,
                              cv::Mat* right_rect) const {
  cv::Mat lw, rw;
  ToWorking(left, "left", &lw);
  ToWorking(right, "right", &rw);
  RectifyWorking(lw, rw, left_rect, right_rect);
}

void StereoRectifier::RectifyWorking(const cv::Mat& left_w, const cv::Mat& right_w, cv::Mat* left_rect,
                                     cv::Mat* right_rect) const {
  cv::remap(left_w, *left_rect, left_map1_, left_map2_, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
  cv::remap(right_w, *right_rect, right_map1_, right_map2_, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
}

}  // namespace trocar::perception
