#pragma once

#include <opencv2/core.hpp>

#include <vector>

namespace trocar::perception {

struct DepthConfidenceParams;

/// Buffers kept from frame to frame (fresh multi-megabyte buffers cost their page faults on
/// every frame). The returned confidence is then a view of `conf`, valid until the next call.
struct DepthConfidenceScratch {
  cv::Mat hsum, window, sat_l, sat_r, conf;
  std::vector<float> acc;
};

/// The confidence of a rectified left disparity (CV_32F, NaN unknown), on the rectified grid:
/// from the local standard deviation σ_l of the known disparities over the window (the match's
/// empirical precision: poor where the texture is weak against the noise, and across depth edges
/// where the window mixes two surfaces), as a relative depth error r = σ_l / d, 1 / (1 + (r / e½)²)
/// times the window's known fraction. Pixels saturated in either view (left at (u, v), right at
/// (u − d, v)) get 0 and, with `exclude_saturated`, an unknown disparity (*disparity is edited).
/// 0 where the disparity is unknown.
[[nodiscard]] cv::Mat DepthConfidence(const cv::Mat& left_rect, const cv::Mat& right_rect, cv::Mat* disparity,
                                      const DepthConfidenceParams& params,
                                      DepthConfidenceScratch* scratch = nullptr);

}  // namespace trocar::perception
