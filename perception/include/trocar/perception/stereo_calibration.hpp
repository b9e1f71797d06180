#pragma once
// Stereo calibration from chessboard views (OpenCV): each camera's intrinsics and distortion,
// then the pair's relative pose, the intrinsics refined jointly.

#include <opencv2/core.hpp>

#include <utility>
#include <vector>

#include "trocar/common/camera.hpp"

namespace trocar::perception {

struct ChessboardSpec {
  int inner_cols = 9, inner_rows = 6;  ///< Inner corners per row and per column. ≥ 2.
  double square_m = 0.025;             ///< Square side [m]. > 0.
};

struct StereoCalibrationResult {
  StereoCalibration calibration;  ///< In metres (the square's unit)
  double rms_px = 0.0;            ///< stereoCalibrate's reprojection RMS
  double rms_left_px = 0.0, rms_right_px = 0.0;
  std::vector<std::size_t> used, skipped;  ///< Indices of the pairs with and without the board in both views
};

/// Calibrates a stereo pair from views of a chessboard (BGR or grey, all of one size): corners
/// found (adaptive threshold, normalised) and refined to sub-pixel in both views of each pair,
/// each camera calibrated alone, then the pair with those intrinsics as the initial guess.
/// Throws ConfigError naming what is wrong: the board found in fewer than 3 pairs, views of
/// another size than the first, a bad board spec.
StereoCalibrationResult CalibrateStereo(const std::vector<std::pair<cv::Mat, cv::Mat>>& pairs, const ChessboardSpec& board);

}  // namespace trocar::perception
