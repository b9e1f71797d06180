#pragma once

#include <opencv2/core.hpp>

#include <array>
#include <vector>

#include "trocar/perception/stereo_rectifier.hpp"

namespace trocar::perception {

struct RectificationCheckParams {
  int max_features = 400;           ///< Shi–Tomasi corners tracked from left to right.
  double min_feature_distance_px = 8.0;
  int lk_window_px = 21;            ///< Lucas–Kanade window (working pixels).
  int lk_levels = 4;                ///< Pyramid levels: covers disparities up to ~2^levels · window/2.
  double max_forward_backward_px = 0.3;  ///< Left→right→left round-trip error to keep a match.
  /// Matches with a larger |dy| are outliers (working pixels): 50 px at the 640-px working width
  /// is a pitch of about 5.5 degrees of the right camera (f ≈ 520 px), beyond what a shipped
  /// calibration is ever off by; the robust fit and RANSAC reject the mismatches inside it.
  double max_vertical_px = 50.0;
  /// Matches whose disparity is this far outside the search range are outliers (working
  /// pixels): the same 5.5 degrees, of yaw, which shifts every disparity by f·angle.
  double disparity_margin_px = 50.0;
  int min_matches = 30;             ///< Fewer inliers: the estimate is reported as not valid.
};

/// Residual vertical disparity of a rectified pair: for each tracked feature dy = y_right − y_left
/// (working pixels). A robust least-squares fit of dy = shift + slope_x·(x − cx) + slope_y·(y − cy)
/// (three rounds of rejection beyond 3 robust sigmas) gives the correction; the residual reported
/// is the median |dy| over the inlier matches.
/// The median |dy| of the inlier matches in each third of the image, by column (left, centre,
/// right) and by row (top, middle, bottom); a third with fewer than 5 matches reports NaN. Same
/// pixels as the overall figure.
struct ResidualByThird {
  std::array<double, 3> columns{}, rows{};
  /// The largest of the six (NaN thirds skipped; NaN when all are).
  [[nodiscard]] double worst() const;
  [[nodiscard]] ResidualByThird Scaled(double factor) const;
};

struct VerticalResidual {
  bool valid = false;
  int matches = 0;                  ///< Matches that passed the forward–backward check.
  int inliers = 0;                  ///< Matches kept by the robust fit.
  double median_abs_dy_px = 0.0;    ///< Working pixels.
  VerticalCorrection fit;           ///< The fitted dy model (the correction that removes it).
  ResidualByThird thirds;           ///< Working pixels, over the inliers.
  /// Every match that passed the forward–backward and range checks, rectified left and right
  /// positions (working pixels): the input of the extrinsics refinement (which finds its own
  /// inliers).
  std::vector<cv::Point2f> left_px, right_px;
};

/// Measures the residual on a rectified pair (8-bit grey or BGR, working resolution); `cx`, `cy`
/// centre the fitted model; `min_disparity_px`/`max_disparity_px` bound the horizontal search
/// (matches outside it are rejected). Deterministic for the same images.
[[nodiscard]] VerticalResidual MeasureVerticalResidual(const cv::Mat& left_rect, const cv::Mat& right_rect,
                                                       double cx, double cy, double min_disparity_px,
                                                       double max_disparity_px,
                                                       const RectificationCheckParams& params = {});

}  // namespace trocar::perception
