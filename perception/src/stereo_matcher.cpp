#include "trocar/perception/stereo_matcher.hpp"

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/ximgproc/disparity_filter.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "trocar/common/status.hpp"
#include "internal/util.hpp"

namespace trocar::perception {
using internal::Grey;

namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

/// The left-only occlusion test (ConsistencyCheck::kOcclusion): per row, the largest disparity
/// landing on each right pixel wins; smaller ones landing there (beyond `tol`) are occluded.
void RejectOccluded(cv::Mat* disparity, double tol) {
  std::vector<float> best(static_cast<std::size_t>(disparity->cols));
  for (int r = 0; r < disparity->rows; ++r) {
    auto* d = disparity->ptr<float>(r);
    std::fill(best.begin(), best.end(), -1.f);
    for (int c = 0; c < disparity->cols; ++c) {
      if (std::isnan(d[c])) continue;
      const int xr = static_cast<int>(std::lround(c - d[c]));
      if (xr >= 0 && xr < disparity->cols) best[xr] = std::max(best[xr], d[c]);
    }
    for (int c = 0; c < disparity->cols; ++c) {
      if (std::isnan(d[c])) continue;
      const int xr = static_cast<int>(std::lround(c - d[c]));
      if (xr < 0 || xr >= disparity->cols || best[xr] > d[c] + tol) d[c] = kNaN;
    }
  }
}

/// Background filling of short rejected runs on each row (see StereoMatcherParams::max_fill_px).
void FillOcclusions(cv::Mat* disparity, int max_run) {
  for (int r = 0; r < disparity->rows; ++r) {
    auto* d = disparity->ptr<float>(r);
    int c = 0;
    const int n = disparity->cols;
    while (c < n) {
      if (!std::isnan(d[c])) { ++c; continue; }
      int e = c;
      while (e < n && std::isnan(d[e])) ++e;
      if (c > 0 && e < n && e - c <= max_run) {
        const float fill = std::min(d[c - 1], d[e]);
        for (int k = c; k < e; ++k) d[k] = fill;
      }
      c = e;
    }
  }
}

/// StereoMatcherParams::discontinuity_*: unknown where the disparity exceeds the band's minimum
/// (unknown pixels count as +∞, so they erode nothing) by more than max(1 px, jump · itself).
void RejectNearSideOfEdges(cv::Mat* disparity, int band, double jump) {
  cv::Mat d = disparity->clone();
  d.setTo(std::numeric_limits<float>::max(), *disparity != *disparity);
  cv::Mat lo;
  cv::erode(d, lo, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(2 * band + 1, 2 * band + 1)), cv::Point(-1, -1),
            1, cv::BORDER_REPLICATE);
  for (int r = 0; r < disparity->rows; ++r) {
    auto* out = disparity->ptr<float>(r);
    const auto* m = lo.ptr<float>(r);
    for (int c = 0; c < disparity->cols; ++c)
      if (!std::isnan(out[c]) && out[c] - m[c] > std::max(1.0f, float(jump) * out[c])) out[c] = kNaN;
  }
}

int RoundUp16(int n) { return (n + 15) / 16 * 16; }

/// Fixed-point (×16) disparity to float pixels, NaN where below the search range.
cv::Mat ToFloat(const cv::Mat& d16, int min_disparity) {
  cv::Mat out(d16.size(), CV_32F);
  for (int r = 0; r < d16.rows; ++r) {
    const auto* s = d16.ptr<short>(r);
    auto* o = out.ptr<float>(r);
    for (int c = 0; c < d16.cols; ++c) o[c] = s[c] < min_disparity * 16 ? kNaN : s[c] / 16.0f;
  }
  return out;
}

}  // namespace

bool EqualizeSubpixel(cv::Mat* disparity, int min_pixels, double min_span_px) {
  CV_Assert(disparity != nullptr && disparity->type() == CV_32F);
  constexpr int kSteps = 16;  // SGBM's fixed point: sub-pixel parts (j − 8) / 16, j = 0…15
  // A known disparity d ≥ 0 as q + 8 = 16·d + 8 in 1/16 px: its nearest integer (halves up) is
  // (q + 8) >> 4 and its sub-pixel value j = (q + 8) & 15.
  const auto shifted = [](float d) { return static_cast<int>(d * kSteps + 0.5f) + kSteps / 2; };
  std::array<long, kSteps> count{};
  std::vector<long> whole;  // known pixels per integer disparity (the span test)
  long n = 0;
  for (int r = 0; r < disparity->rows; ++r) {
    const auto* d = disparity->ptr<float>(r);
    for (int c = 0; c < disparity->cols; ++c) {
      if (!(d[c] >= 0.0f && d[c] < 1e6f)) continue;  // unknown (NaN) or nonsense
      const int q8 = shifted(d[c]);
      ++count[static_cast<std::size_t>(q8 & (kSteps - 1))];
      const auto i = static_cast<std::size_t>(q8 >> 4);
      if (i >= whole.size()) whole.resize(i + 1, 0);
      ++whole[i];
      ++n;
    }
  }
  if (n < min_pixels) return false;
  long seen = 0, lo = -1, hi = -1;
  for (std::size_t i = 0; i < whole.size(); ++i) {
    seen += whole[i];
    if (lo < 0 && seen > n / 20) lo = static_cast<long>(i);
    if (hi < 0 && seen >= n - n / 20) hi = static_cast<long>(i);
  }
  if (hi - lo < min_span_px) return false;
  // Each value goes to the middle of its quantile interval, measured from the middle of value 0
  // (the half-integer, a fixed point of the locking: it pulls towards the integers on both sides,
  // and this is the least populated value, so that anchoring there costs least).
  std::array<float, kSteps> moved{};
  long below = 0;
  for (int j = 0; j < kSteps; ++j) {
    moved[static_cast<std::size_t>(j)] = static_cast<float>(
        -0.5 + (below + 0.5 * (count[static_cast<std::size_t>(j)] - count[0])) / static_cast<double>(n));
    below += count[static_cast<std::size_t>(j)];
  }
  for (int r = 0; r < disparity->rows; ++r) {
    auto* d = disparity->ptr<float>(r);
    for (int c = 0; c < disparity->cols; ++c) {
      if (!(d[c] >= 0.0f && d[c] < 1e6f)) continue;
      const int q8 = shifted(d[c]);
      d[c] = static_cast<float>(q8 >> 4) + moved[static_cast<std::size_t>(q8 & (kSteps - 1))];
    }
  }
  return true;
}

StereoMatcher::StereoMatcher(const StereoMatcherParams& p) : params_(p) {
  if (p.num_disparities <= 0) throw ConfigError("stereo matcher: num_disparities must be positive");
  if (p.block_size < 1 || p.block_size % 2 == 0) throw ConfigError("stereo matcher: block_size must be odd and positive");
  if (p.min_disparity_px < 0) throw ConfigError("stereo matcher: min_disparity_px must be >= 0");
  if (p.discontinuity_band_px < 0 || !(p.discontinuity_jump > 0.0))
    throw ConfigError("stereo matcher: discontinuity_band_px must be >= 0 and discontinuity_jump > 0");
  if (p.wls && p.consistency != ConsistencyCheck::kLeftRight)
    throw ConfigError("stereo matcher: wls needs consistency = left_right");
  params_.num_disparities = RoundUp16(p.num_disparities);
}

cv::Mat StereoMatcher::Compute(const cv::Mat& left_rect, const cv::Mat& right_rect) const {
  if (left_rect.size() != right_rect.size() || left_rect.type() != right_rect.type() || left_rect.empty())
    throw ConfigError("stereo matcher: the rectified images differ in size or type");
  const StereoMatcherParams& p = params_;
  cv::Mat gl = Grey(left_rect), gr = Grey(right_rect);
  const int pad = p.pad_left_border ? p.min_disparity_px + p.num_disparities : 0;
  cv::Mat guide = left_rect;
  if (pad > 0) {
    cv::copyMakeBorder(gl, gl, 0, 0, pad, 0, cv::BORDER_CONSTANT, 0);
    cv::copyMakeBorder(gr, gr, 0, 0, pad, 0, cv::BORDER_CONSTANT, 0);
    cv::copyMakeBorder(left_rect, guide, 0, 0, pad, 0, cv::BORDER_REPLICATE);
  }
  const int cn = 1, bs2 = p.block_size * p.block_size;
  auto left = cv::StereoSGBM::create(p.min_disparity_px, p.num_disparities, p.block_size,
                                     int(p.p1_per_pixel * cn * bs2), int(p.p2_per_pixel * cn * bs2),
                                     /*disp12MaxDiff=*/-1, /*preFilterCap=*/63, p.uniqueness_ratio,
                                     p.speckle_window_px, p.speckle_range_px,
                                     p.three_way ? cv::StereoSGBM::MODE_SGBM_3WAY : cv::StereoSGBM::MODE_SGBM);
  cv::Mat dl16;
  left->compute(gl, gr, dl16);

  cv::Mat disparity;
  if (p.consistency == ConsistencyCheck::kLeftRight) {
    auto right = cv::ximgproc::createRightMatcher(left);
    cv::Mat dr16;
    right->compute(gr, gl, dr16);
    if (p.wls) {
      auto wls = cv::ximgproc::createDisparityWLSFilter(left);
      wls->setLambda(p.wls_lambda);
      wls->setSigmaColor(p.wls_sigma_colour);
      wls->setLRCthresh(static_cast<int>(std::lround(p.left_right_tolerance_px * 16)));
      cv::Mat filtered16;
      wls->filter(dl16, guide, filtered16, dr16);
      const cv::Mat conf = wls->getConfidenceMap();
      disparity = ToFloat(filtered16, p.min_disparity_px);
      for (int r = 0; r < disparity.rows; ++r) {
        auto* d = disparity.ptr<float>(r);
        const auto* c = conf.ptr<float>(r);
        for (int col = 0; col < disparity.cols; ++col)
          if (c[col] < p.min_wls_confidence) d[col] = kNaN;
      }
    } else {
      disparity = ToFloat(dl16, p.min_disparity_px);
      // dr16 holds −d_right (ximgproc's right matcher); a left pixel x with disparity d must find
      // the same disparity at x − d in the right view.
      for (int r = 0; r < disparity.rows; ++r) {
        auto* d = disparity.ptr<float>(r);
        const auto* s = dr16.ptr<short>(r);
        for (int c = 0; c < disparity.cols; ++c) {
          if (std::isnan(d[c])) continue;
          const int xr = static_cast<int>(std::lround(c - d[c]));
          if (xr < 0 || xr >= disparity.cols) { d[c] = kNaN; continue; }
          const float dr = -s[xr] / 16.0f;
          if (!(std::abs(dr - d[c]) <= p.left_right_tolerance_px)) d[c] = kNaN;
        }
      }
      if (p.max_fill_px > 0) FillOcclusions(&disparity, p.max_fill_px);
    }
  } else {
    disparity = ToFloat(dl16, p.min_disparity_px);
    if (p.consistency == ConsistencyCheck::kOcclusion) RejectOccluded(&disparity, p.left_right_tolerance_px);
    if (p.max_fill_px > 0) FillOcclusions(&disparity, p.max_fill_px);
  }
  if (p.discontinuity_band_px > 0) RejectNearSideOfEdges(&disparity, p.discontinuity_band_px, p.discontinuity_jump);
  if (pad > 0) {
    disparity = disparity.colRange(pad, disparity.cols).clone();
    gl = gl.colRange(pad, gl.cols);
  }
  // Nothing is known where the rectified left image is the black border.
  for (int r = 0; r < disparity.rows; ++r) {
    const auto* g = gl.ptr<unsigned char>(r);
    auto* d = disparity.ptr<float>(r);
    for (int c = 0; c < disparity.cols; ++c)
      if (g[c] == 0) d[c] = kNaN;
  }
  if (p.equalize_subpixel) (void)EqualizeSubpixel(&disparity);
  return disparity;
}

cv::Mat OpenCvDefaultSgbm(const cv::Mat& left_rect, const cv::Mat& right_rect, int min_disparity_px,
                          int num_disparities) {
  auto sgbm = cv::StereoSGBM::create(min_disparity_px, RoundUp16(num_disparities));
  cv::Mat d16;
  sgbm->compute(Grey(left_rect), Grey(right_rect), d16);
  return ToFloat(d16, min_disparity_px);
}

}  // namespace trocar::perception
