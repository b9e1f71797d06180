#pragma once

#include <opencv2/core.hpp>

#include <cmath>

#include "trocar/perception/stereo_matcher.hpp"

namespace trocar::perception {

/// Middlebury-style scores of a disparity (CV_32F, NaN unknown) against ground truth (uint8,
/// 0 = unknown), over the pixels where the ground truth is known.
struct DisparityScore {
  double bad2 = 0.0;     ///< Fraction with |error| > 2 px, unknown output counted as bad.
  double bad2_known = 0.0;  ///< The same over the pixels where the output is known.
  double mae_px = 0.0;   ///< Mean |error| where both are known.
  double density = 0.0;  ///< Fraction of ground-truth pixels with an output.
};

inline DisparityScore ScoreDisparity(const cv::Mat& disp, const cv::Mat& gt) {
  DisparityScore s;
  long n = 0, known = 0, bad = 0, bad_known = 0;
  double abs_sum = 0.0;
  for (int r = 0; r < gt.rows; ++r)
    for (int c = 0; c < gt.cols; ++c) {
      const int g = gt.at<unsigned char>(r, c);
      if (g == 0) continue;
      ++n;
      const float d = disp.at<float>(r, c);
      if (!std::isfinite(d)) { ++bad; continue; }
      ++known;
      const double e = std::abs(d - g);
      abs_sum += e;
      if (e > 2.0) { ++bad; ++bad_known; }
    }
  s.bad2 = double(bad) / n;
  s.bad2_known = known ? double(bad_known) / known : 1.0;
  s.mae_px = known ? abs_sum / known : 0.0;
  s.density = double(known) / n;
  return s;
}

/// Aloe's ground truth spans 43–211 px at its full 1282×1110 size: the search covers 16–224.
inline constexpr int kAloeMinDisparity = 16;
inline constexpr int kAloeNumDisparities = 208;

inline StereoMatcherParams AloeParams(StereoMatcherParams p) {
  p.min_disparity_px = kAloeMinDisparity;
  p.num_disparities = kAloeNumDisparities;
  return p;
}

}  // namespace trocar::perception
