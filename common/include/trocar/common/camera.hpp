#pragma once

#include <vector>

#include "trocar/common/types.hpp"

/// Camera vocabulary shared by the readers (datasets) and the algorithms (perception).
namespace trocar {

/// A pinhole camera with OpenCV's distortion model (k1, k2, p1, p2[, k3[, k4, k5, k6]]).
struct CameraIntrinsics {
  Mat3 K = Mat3::Identity();        ///< Camera matrix [fx 0 cx; 0 fy cy; 0 0 1], pixels.
  std::vector<double> distortion;   ///< 0, 4, 5, 8, 12 or 14 OpenCV coefficients.
};

/// A calibrated stereo pair. `R_right_left`, `t_right_left_m` map a point from the left camera
/// frame C to the right camera: `x_right = R_right_left * x_left + t_right_left_m` (OpenCV's
/// stereoCalibrate R, T; metres, not the millimetres endoscope datasets store).
struct StereoCalibration {
  int width = 0;   ///< Image width, pixels, both cameras.
  int height = 0;  ///< Image height, pixels.
  CameraIntrinsics left;
  CameraIntrinsics right;
  Mat3 R_right_left = Mat3::Identity();
  Vec3 t_right_left_m = Vec3::Zero();

  /// The baseline length, metres.
  [[nodiscard]] double baseline_m() const { return t_right_left_m.norm(); }
  /// The same calibration for images resized by `scale` (pixel centres kept consistent:
  /// u' = (u + ½)·scale − ½). Extrinsics and distortion are unchanged.
  [[nodiscard]] StereoCalibration Scaled(double scale) const;
};

}  // namespace trocar
