#include "trocar/perception/depth_confidence.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "trocar/perception/stereo_depth.hpp"

namespace trocar::perception {

cv::Mat DepthConfidence(const cv::Mat& left_rect, const cv::Mat& right_rect, cv::Mat* disparity,
                        const DepthConfidenceParams& p, DepthConfidenceScratch* scratch) {
  DepthConfidenceScratch local;
  DepthConfidenceScratch& buf = scratch ? *scratch : local;
  // The local dispersion of the disparity over the window (valid pixels only): the empirical
  // precision of the match, which is poor where texture is weak against the noise and across
  // depth edges, where the window mixes two surfaces. Window sums of (known, d, d²): running
  // sums along each row, then down each column (one pass each, zero outside the image).
  const int rows = disparity->rows, cols = disparity->cols, R = p.window_px / 2;
  buf.hsum.create(rows, cols, CV_32FC3);
  cv::Mat& hsum = buf.hsum;
  for (int v = 0; v < rows; ++v) {
    const auto* d = disparity->ptr<float>(v);
    auto* h = hsum.ptr<cv::Vec3f>(v);
    cv::Vec3f acc(0, 0, 0);
    const auto sample = [&](int u) {
      const float x = d[u];
      return x == x ? cv::Vec3f(1.0f, x, x * x) : cv::Vec3f(0, 0, 0);
    };
    for (int u = 0; u < std::min(R, cols); ++u) acc += sample(u);
    for (int u = 0; u < cols; ++u) {
      if (u + R < cols) acc += sample(u + R);
      if (u - R - 1 >= 0) acc -= sample(u - R - 1);
      h[u] = acc;
    }
  }
  buf.window.create(rows, cols, CV_32FC3);
  cv::Mat& window = buf.window;
  {
    // Down the columns, on the rows as flat float arrays (vectorised: no branch per element).
    const int n = 3 * cols;
    buf.acc.assign(static_cast<std::size_t>(n), 0.0f);
    float* a = buf.acc.data();
    for (int v = 0; v < std::min(R, rows); ++v) {
      const float* h = hsum.ptr<float>(v);
      for (int i = 0; i < n; ++i) a[i] += h[i];
    }
    for (int v = 0; v < rows; ++v) {
      const float* add = v + R < rows ? hsum.ptr<float>(v + R) : nullptr;
      const float* sub = v - R - 1 >= 0 ? hsum.ptr<float>(v - R - 1) : nullptr;
      if (add && sub) {
        for (int i = 0; i < n; ++i) a[i] += add[i] - sub[i];
      } else if (add) {
        for (int i = 0; i < n; ++i) a[i] += add[i];
      } else if (sub) {
        for (int i = 0; i < n; ++i) a[i] -= sub[i];
      }
      std::copy(a, a + n, window.ptr<float>(v));
    }
  }

  // Saturation in either view: the brightest channel, dilated by the highlight's rim.
  const auto brightest = [](const cv::Mat& bgr) -> cv::Mat {
    if (bgr.channels() == 1) return bgr;
    std::vector<cv::Mat> ch;
    cv::split(bgr, ch);
    return cv::max(cv::max(ch[0], ch[1]), ch[2]);
  };
  cv::compare(brightest(left_rect), p.saturation_level, buf.sat_l, cv::CMP_GE);
  cv::compare(brightest(right_rect), p.saturation_level, buf.sat_r, cv::CMP_GE);
  if (p.saturation_dilate_px > 0) {
    const cv::Mat k = cv::getStructuringElement(cv::MORPH_RECT, cv::Size(2 * p.saturation_dilate_px + 1, 2 * p.saturation_dilate_px + 1));
    cv::dilate(buf.sat_l, buf.sat_l, k);
    cv::dilate(buf.sat_r, buf.sat_r, k);
  }
  const cv::Mat &sat_l = buf.sat_l, &sat_r = buf.sat_r;

  buf.conf.create(disparity->size(), CV_32F);
  buf.conf.setTo(0.0f);
  cv::Mat& conf = buf.conf;
  const float e_half = static_cast<float>(p.half_relative_error), inv_full = 1.0f / float(p.window_px * p.window_px);
  for (int v = 0; v < rows; ++v) {
    auto* d = disparity->ptr<float>(v);
    const auto* w = window.ptr<cv::Vec3f>(v);
    const auto* sl = sat_l.ptr<unsigned char>(v);
    const auto* sr = sat_r.ptr<unsigned char>(v);
    auto* c = conf.ptr<float>(v);
    for (int u = 0; u < cols; ++u) {
      if (!(d[u] > 0.0f)) continue;
      const int ur = std::clamp(static_cast<int>(float(u) - d[u] + 0.5f), 0, cols - 1);
      if (sl[u] || sr[ur]) {
        if (p.exclude_saturated) d[u] = std::numeric_limits<float>::quiet_NaN();
        continue;
      }
      const float n = w[u][0], mean = w[u][1] / n, var = std::max(0.0f, w[u][2] / n - mean * mean);
      const float ed = e_half * d[u];
      c[u] = (n * inv_full) / (1.0f + var / (ed * ed));  // a sparse neighbourhood lowers it too
    }
  }
  return conf;  // shares the scratch's buffer (a local scratch's outlives it: cv::Mat counts references)
}

}  // namespace trocar::perception
