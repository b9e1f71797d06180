#pragma once

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <chrono>

/// Small helpers shared by the perception sources (not installed).
namespace trocar::perception::internal {

/// An 8-bit grey view of a grey or BGR image (no copy when it already is grey).
inline cv::Mat Grey(const cv::Mat& img) {
  if (img.channels() == 1) return img;
  cv::Mat g;
  cv::cvtColor(img, g, cv::COLOR_BGR2GRAY);
  return g;
}

using Clock = std::chrono::steady_clock;

/// Milliseconds between two instants (the diagnostic timings of the per-frame outputs).
inline double Ms(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

}  // namespace trocar::perception::internal
