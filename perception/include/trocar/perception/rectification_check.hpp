#pragma once

#include <opencv2/core.hpp>

#include "trocar/perception/stereo_rectifier.hpp"

namespace trocar::perception {

struct RectificationCheckParams {
  int max_features = 400;           ///< Shi–Tomasi corners tracked from left to right.
  double min_feature_distance_px = 8.0;
  int lk_window_px = 21;            ///< Lucas–Kanade window (working pixels).
  int lk_levels = 4;                ///< Pyramid levels: covers disparities up to ~2^levels · window/2.
  double max_forward_backward_px = 0.3;  ///< Left→right→left round-trip error to keep a match.
  double max_vertical_px = 25.0;    ///< Matches with a larger |dy| are outliers (working pixels).
  int min_matches = 30;             ///< Fewer inliers: the estimate is reported as not valid.
};

/// Residual vertical disparity of a rectified pair: for each tracked feature dy = y_right − y_left
/// (working pixels). A robust least-squares fit of dy = shift + slope_x·(x − cx) + slope_y·(y − cy)
/// (three rounds of rejection beyond 3 robust sigmas) gives the correction; the residual reported
/// is the median |dy| over the inlier matches.
struct VerticalResidual {
  bool valid = false;
  int matches = 0;                  ///< Matches that passed the forward–backward check.
  int inliers = 0;                  ///< Matches kept by the robust fit.
  double median_abs_dy_px = 0.0;    ///< Working pixels.
  VerticalCorrection fit;           ///< The fitted dy model (the correction that removes it).
};

/// Measures the residual on a rectified pair (8-bit grey or BGR, working resolution); `cx`, `cy`
/// centre the fitted model; `min_disparity_px`/`max_disparity_px` bound the horizontal search
/// (matches outside it are rejected). Deterministic for the same images.
[[nodiscard]] VerticalResidual MeasureVerticalResidual(const cv::Mat& left_rect, const cv::Mat& right_rect,
                                                       double cx, double cy, double min_disparity_px,
                                                       double max_disparity_px,
                                                       const RectificationCheckParams& params = {});

}  // namespace trocar::perception
