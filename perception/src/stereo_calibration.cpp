#include "trocar/perception/stereo_calibration.hpp"

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include <string>

#include "trocar/common/status.hpp"

namespace trocar::perception {

StereoCalibrationResult CalibrateStereo(const std::vector<std::pair<cv::Mat, cv::Mat>>& pairs, const ChessboardSpec& b) {
  if (b.inner_cols < 2 || b.inner_rows < 2 || !(b.square_m > 0.0) || b.square_m > 1.0) {
    throw ConfigError("chessboard: " + std::to_string(b.inner_cols) + " x " + std::to_string(b.inner_rows) +
                     " inner corners of " + std::to_string(b.square_m) + " m: needs at least 2 x 2, a square in (0, 1] m");
  }
  const cv::Size board(b.inner_cols, b.inner_rows);
  std::vector<cv::Point3f> corners3;
  for (int r = 0; r < board.height; ++r) {
    for (int c = 0; c < board.width; ++c) corners3.emplace_back(float(c * b.square_m), float(r * b.square_m), 0.f);
  }
  std::vector<std::vector<cv::Point2f>> lp, rp;
  std::vector<std::vector<cv::Point3f>> obj;
  StereoCalibrationResult res;
  cv::Size size;
  const auto grey = [](const cv::Mat& m) {
    cv::Mat g;
    if (m.channels() == 3) cv::cvtColor(m, g, cv::COLOR_BGR2GRAY);
    else g = m;
    return g;
  };
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    const cv::Mat gl = grey(pairs[i].first), gr = grey(pairs[i].second);
    if (size.area() == 0) size = gl.size();
    if (gl.size() != size || gr.size() != size) {
      throw ConfigError("pair " + std::to_string(i) + ": image size differs from the first pair's");
    }
    std::vector<cv::Point2f> cl, cr;
    const int flags = cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE;
    if (!cv::findChessboardCorners(gl, board, cl, flags) || !cv::findChessboardCorners(gr, board, cr, flags)) {
      res.skipped.push_back(i);
      continue;
    }
    const cv::TermCriteria term(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 30, 0.01);
    cv::cornerSubPix(gl, cl, cv::Size(11, 11), cv::Size(-1, -1), term);
    cv::cornerSubPix(gr, cr, cv::Size(11, 11), cv::Size(-1, -1), term);
    lp.push_back(cl);
    rp.push_back(cr);
    obj.push_back(corners3);
    res.used.push_back(i);
  }
  if (obj.size() < 3) {
    throw ConfigError("the chessboard was found in " + std::to_string(obj.size()) + " pairs; at least 3 are needed");
  }
  cv::Mat K1, D1, K2, D2, R, T, E, F;
  std::vector<cv::Mat> rv, tv;
  res.rms_left_px = cv::calibrateCamera(obj, lp, size, K1, D1, rv, tv);
  res.rms_right_px = cv::calibrateCamera(obj, rp, size, K2, D2, rv, tv);
  res.rms_px = cv::stereoCalibrate(obj, lp, rp, K1, D1, K2, D2, size, R, T, E, F, cv::CALIB_USE_INTRINSIC_GUESS,
                                   cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 100, 1e-6));
  StereoCalibration& calib = res.calibration;
  calib.width = size.width;
  calib.height = size.height;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) {
      calib.left.K(r, c) = K1.at<double>(r, c);
      calib.right.K(r, c) = K2.at<double>(r, c);
      calib.R_right_left(r, c) = R.at<double>(r, c);
    }
  }
  calib.left.distortion.assign(D1.begin<double>(), D1.end<double>());
  calib.right.distortion.assign(D2.begin<double>(), D2.end<double>());
  calib.t_right_left_m = Vec3(T.at<double>(0), T.at<double>(1), T.at<double>(2));
  return res;
}

}  // namespace trocar::perception
