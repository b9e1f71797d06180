#include "trocar/perception/depth_confidence.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <limits>

#include "trocar/perception/stereo_depth.hpp"
#include "internal/util.hpp"

namespace trocar::perception {
using internal::Grey;

cv::Mat DepthConfidence(const cv::Mat& left_rect, const cv::Mat& right_rect, cv::Mat* disparity,
                        const DepthConfidenceParams& p) {
  // The local dispersion of the disparity over the window (valid pixels only): the empirical
  // precision of the match, which is poor where texture is weak against the noise and across
  // depth edges, where the window mixes two surfaces.
  const cv::Mat valid = (*disparity == *disparity);  // not NaN
  cv::Mat d0 = disparity->clone();
  d0.setTo(0.0f, ~valid);
  cv::Mat valid_f, sum, sum2, count;
  valid.convertTo(valid_f, CV_32F, 1.0 / 255.0);
  const cv::Size win(p.window_px, p.window_px);
  cv::boxFilter(d0, sum, -1, win, cv::Point(-1, -1), false, cv::BORDER_CONSTANT);
  cv::boxFilter(d0.mul(d0), sum2, -1, win, cv::Point(-1, -1), false, cv::BORDER_CONSTANT);
  cv::boxFilter(valid_f, count, -1, win, cv::Point(-1, -1), false, cv::BORDER_CONSTANT);

  // Saturation in either view: the brightest channel, dilated by the highlight's rim.
  const auto brightest = [&](const cv::Mat& bgr) {
    if (bgr.channels() == 1) return bgr.clone();
    std::vector<cv::Mat> ch;
    cv::split(bgr, ch);
    cv::Mat m = cv::max(cv::max(ch[0], ch[1]), ch[2]);
    return m;
  };
  cv::Mat sat_l = brightest(left_rect) >= p.saturation_level, sat_r = brightest(right_rect) >= p.saturation_level;
  if (p.saturation_dilate_px > 0) {
    const cv::Mat k = cv::getStructuringElement(cv::MORPH_RECT, cv::Size(2 * p.saturation_dilate_px + 1, 2 * p.saturation_dilate_px + 1));
    cv::dilate(sat_l, sat_l, k);
    cv::dilate(sat_r, sat_r, k);
  }

  cv::Mat conf(disparity->size(), CV_32F, cv::Scalar(0));
  const float e_half = static_cast<float>(p.half_relative_error), full = float(p.window_px * p.window_px);
  for (int v = 0; v < disparity->rows; ++v) {
    auto* d = disparity->ptr<float>(v);
    const auto* s1 = sum.ptr<float>(v);
    const auto* s2 = sum2.ptr<float>(v);
    const auto* n = count.ptr<float>(v);
    const auto* sl = sat_l.ptr<unsigned char>(v);
    const auto* sr = sat_r.ptr<unsigned char>(v);
    auto* c = conf.ptr<float>(v);
    for (int u = 0; u < disparity->cols; ++u) {
      if (!(d[u] > 0.0f)) continue;
      const int ur = std::clamp(static_cast<int>(std::lround(u - d[u])), 0, disparity->cols - 1);
      if (sl[u] || sr[ur]) {
        if (p.exclude_saturated) d[u] = std::numeric_limits<float>::quiet_NaN();
        continue;
      }
      const float mean = s1[u] / n[u], var = std::max(0.0f, s2[u] / n[u] - mean * mean);
      const float q = std::sqrt(var) / (e_half * d[u]);
      c[u] = (n[u] / full) / (1.0f + q * q);  // a sparse neighbourhood lowers it too
    }
  }
  return conf;
}

}  // namespace trocar::perception
