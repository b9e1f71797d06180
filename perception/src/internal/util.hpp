#pragma once

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <chrono>
#include <vector>

/// Small helpers shared by the perception sources (not installed).
namespace trocar::perception::internal {

/// An 8-bit grey view of a grey or BGR image (no copy when it already is grey).
inline cv::Mat Grey(const cv::Mat& img) {
  if (img.channels() == 1) return img;
  cv::Mat g;
  cv::cvtColor(img, g, cv::COLOR_BGR2GRAY);
  return g;
}

/// A grey image's content (non-zero pixels: not the rectification border) affinely mapped to
/// mean 128 and standard deviation 40 levels (a global gain and offset); the border stays 0.
inline cv::Mat Normalised(const cv::Mat& grey) {
  const cv::Mat content = grey > 0;
  cv::Scalar mean, sd;
  cv::meanStdDev(grey, mean, sd, content);
  if (!(sd[0] > 1e-3)) return grey;
  cv::Mat out;
  grey.convertTo(out, CV_8U, 40.0 / sd[0], 128.0 - 40.0 / sd[0] * mean[0]);
  out.setTo(1, (out == 0) & content);
  out.setTo(0, ~content);
  return out;
}

/// The median (the upper one of an even count); 0 for none.
inline double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

using Clock = std::chrono::steady_clock;

/// Milliseconds between two instants (the diagnostic timings of the per-frame outputs).
inline double Ms(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

}  // namespace trocar::perception::internal
