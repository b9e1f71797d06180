// Stereo matching against independent truth: Middlebury 2006 "Aloe" ground truth (Scharstein &
// Pal, CVPR 2007; OpenCV samples copy in ../shared/data/middlebury_aloe) and seeded random-dot
// stereograms with an exactly known disparity.
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <filesystem>
#include <random>

#include "stereo_metrics.hpp"
#include "test_config.hpp"
#include "trocar/common/status.hpp"
#include "trocar/perception/stereo_matcher.hpp"

namespace trocar::perception {
namespace {

const std::filesystem::path kAloe = std::filesystem::path(TROCAR_SHARED_DATA) / "middlebury_aloe";

TEST(StereoMatcherAloe, BothProfilesClearlyBeatOpenCvDefaults) {
  const cv::Mat l = cv::imread((kAloe / "aloeL.jpg").string()), r = cv::imread((kAloe / "aloeR.jpg").string());
  const cv::Mat gt = cv::imread((kAloe / "aloeGT.png").string(), cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(l.empty() || r.empty() || gt.empty()) << "missing " << kAloe;
  const auto base = ScoreDisparity(OpenCvDefaultSgbm(l, r, kAloeMinDisparity, kAloeNumDisparities), gt);
  const auto fast = ScoreDisparity(StereoMatcher(AloeParams(StereoMatcherParams{})).Compute(l, r), gt);
  const auto accurate = ScoreDisparity(StereoMatcher(AloeParams(StereoMatcherParams::Accurate())).Compute(l, r), gt);
  std::printf("Aloe bad2 (unknown = bad) / bad2 over known / MAE px / density:\n"
              "  opencv defaults %.4f / %.4f / %.3f / %.3f\n  trocar fast     %.4f / %.4f / %.3f / %.3f\n"
              "  trocar accurate %.4f / %.4f / %.3f / %.3f\n",
              base.bad2, base.bad2_known, base.mae_px, base.density, fast.bad2, fast.bad2_known, fast.mae_px,
              fast.density, accurate.bad2, accurate.bad2_known, accurate.mae_px, accurate.density);
  // "Clearly better": at most 65 % of the baseline's bad-pixel rate (unknown counted as bad; the
  // accurate profile reports fewer pixels than the fast one, so it gains less here), at most a
  // third of its errors among the pixels each reports, a quarter of its mean error.
  for (const auto& ours : {fast, accurate}) {
    EXPECT_LT(ours.bad2, 0.65 * base.bad2);
    EXPECT_LT(ours.bad2_known, base.bad2_known / 3.0);
    EXPECT_LT(ours.mae_px, 0.25 * base.mae_px);
  }
  EXPECT_LT(accurate.mae_px, fast.mae_px);  // what the slower profile is for
}

/// A random-dot stereogram of a plane with disparity d(x, y) = d0 + gx·x + gy·y: the right image
/// samples the left texture at x − d (bilinear on a blurred dot pattern, so sub-pixel exact).
struct Stereogram {
  cv::Mat left, right, truth;
};

Stereogram MakeStereogram(std::mt19937& rng, double d0, double gx, double gy) {
  const int w = 320, h = 240;
  cv::Mat tex(h, w + 200, CV_32F);
  cv::theRNG().state = rng();
  cv::randu(tex, 0, 255);
  cv::GaussianBlur(tex, tex, cv::Size(0, 0), 1.0);
  Stereogram s;
  s.truth.create(h, w, CV_32F);
  cv::Mat mapx(h, w, CV_32F), mapy(h, w, CV_32F);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      s.truth.at<float>(y, x) = float(d0 + gx * x + gy * y);
      mapy.at<float>(y, x) = float(y);
    }
  // Left pixel x shows texture at x + 100; the right pixel xr shows the surface point whose left
  // position x satisfies x − d(x) = xr, solved exactly for the linear d.
  for (int y = 0; y < h; ++y)
    for (int xr = 0; xr < w; ++xr) mapx.at<float>(y, xr) = float((xr + d0 + gy * y) / (1.0 - gx) + 100.0);
  cv::Mat lx(h, w, CV_32F);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) lx.at<float>(y, x) = float(x + 100);
  cv::Mat lf, rf;
  cv::remap(tex, lf, lx, mapy, cv::INTER_LINEAR);
  cv::remap(tex, rf, mapx, mapy, cv::INTER_LINEAR);
  lf.convertTo(s.left, CV_8U);
  rf.convertTo(s.right, CV_8U);
  return s;
}

TEST(StereoMatcherProperty, RecoversPlanarDisparityOfRandomDotStereograms) {
  std::mt19937 rng(test::Seed());
  std::uniform_real_distribution<double> d0(8.0, 40.0), slope(-0.03, 0.03);
  const int cases = 16;  // images, not scalars: 16 seeded planes
  for (int k = 0; k < cases; ++k) {
    const double a = d0(rng), gx = slope(rng), gy = slope(rng);
    const Stereogram s = MakeStereogram(rng, a, gx, gy);
    StereoMatcherParams p;
    p.min_disparity_px = 0;
    p.num_disparities = 64;
    const cv::Mat d = StereoMatcher(p).Compute(s.left, s.right);
    int known = 0, good = 0;
    for (int y = 0; y < d.rows; ++y)
      for (int x = 0; x < d.cols; ++x) {
        const float v = d.at<float>(y, x);
        if (!std::isfinite(v)) continue;
        ++known;
        good += std::abs(v - s.truth.at<float>(y, x)) <= 0.5f;
      }
    SCOPED_TRACE(::testing::Message() << "case " << k << " d = " << a << " + " << gx << " x + " << gy << " y");
    // Tolerance: SGBM's sub-pixel parabola on a 1-px blurred texture is good to a few tenths.
    EXPECT_GT(known, 0.85 * d.total());
    EXPECT_GT(good, 0.97 * known);
  }
}

// Pixel-locking correction against its own model (EqualizeSubpixel): 200 seeded cases of
// 40,000 true disparities uniform over 10–40 px reported through a random locking function
// g(φ) = φ − a·sin(2πφ)/(2π) (a ∈ [0, 0.9]: increasing, fixed at the integers and halves; a = 0.9
// moves φ = 0.14 by 0.13 px) and quantised to 1/16 px as SGBM reports. Afterwards the estimate
// is unbiased given what was reported: for every sub-pixel value with at least 500 pixels, the mean
// error of its pixels is within 0.01 px (sampling: the spread of φ within one value, ≤ 0.1 px, over
// √500); the RMS error is never worse than the reported one's by more than 0.002 px, and with
// a ≥ 0.5 at most 0.6 of it. A frame whose disparities span
// less than 4 px, or with fewer than 2,000 known pixels, is left as it is.
TEST(StereoMatcherSubpixel, EqualisationUndoesARandomLockingFunction) {
  std::mt19937 rng(test::Seed());
  std::uniform_real_distribution<double> truth(10.0, 40.0), strength(0.0, 0.9);
  double worst_bias = 0.0, worst_ratio = 0.0;
  for (int k = 0; k < 200; ++k) {
    const double a = strength(rng);
    cv::Mat d(200, 200, CV_32F), t(200, 200, CV_32F);
    for (int i = 0; i < d.rows * d.cols; ++i) {
      const double x = truth(rng), n = std::round(x), phi = x - n;
      const double g = phi - a * std::sin(2.0 * M_PI * phi) / (2.0 * M_PI);
      t.at<float>(i) = static_cast<float>(x);
      d.at<float>(i) = static_cast<float>(std::round((n + g) * 16.0) / 16.0);
    }
    if (k % 10 == 0) d.at<float>(k) = NAN;  // unknown pixels stay unknown
    const cv::Mat before = d.clone();
    ASSERT_TRUE(EqualizeSubpixel(&d));
    std::array<double, 16> sum{};
    std::array<int, 16> count{};
    double se_before = 0.0, se_after = 0.0;
    int n = 0;
    for (int i = 0; i < d.rows * d.cols; ++i) {
      if (!std::isfinite(before.at<float>(i))) {
        EXPECT_TRUE(std::isnan(d.at<float>(i)));
        continue;
      }
      const double q = before.at<float>(i) * 16.0;
      const int j = static_cast<int>(std::lround(q - 16.0 * std::floor((q + 8.0) / 16.0))) + 8;
      const double e = d.at<float>(i) - t.at<float>(i);
      sum[static_cast<std::size_t>(j % 16)] += e;
      ++count[static_cast<std::size_t>(j % 16)];
      se_before += std::pow(before.at<float>(i) - t.at<float>(i), 2);
      se_after += e * e;
      ++n;
    }
    SCOPED_TRACE(::testing::Message() << "case " << k << " a " << a);
    for (int j = 0; j < 16; ++j) {
      if (count[static_cast<std::size_t>(j)] < 500) continue;
      const double bias = std::abs(sum[static_cast<std::size_t>(j)] / count[static_cast<std::size_t>(j)]);
      EXPECT_LE(bias, 0.01) << "sub-pixel value " << j;
      worst_bias = std::max(worst_bias, bias);
    }
    const double rms_before = std::sqrt(se_before / n), rms_after = std::sqrt(se_after / n);
    // Without locking (a near 0) the error is the 1/16 px quantisation's (0.018 px RMS) and the
    // remapping adds its sampling noise, a few 10^-4 px; with strong locking it removes most of it.
    EXPECT_LE(rms_after, rms_before + 0.002);
    if (a >= 0.5) {
      EXPECT_LE(rms_after, 0.6 * rms_before);
      worst_ratio = std::max(worst_ratio, rms_after / rms_before);
    }
  }
  std::printf("[subpixel] 200 locking functions: conditional bias after <= %.4f px; for a >= 0.5 RMS after / "
              "before <= %.3f\n", worst_bias, worst_ratio);
  // A frame of one plane 0.8 px deep, and a frame of too few pixels: untouched.
  cv::Mat flat(100, 100, CV_32F), few(10, 10, CV_32F);
  for (int i = 0; i < flat.rows * flat.cols; ++i) flat.at<float>(i) = std::round((20.0 + 0.8 * i / 10000.0) * 16.0) / 16.0f;
  few.setTo(12.25f);
  const cv::Mat flat0 = flat.clone(), few0 = few.clone();
  EXPECT_FALSE(EqualizeSubpixel(&flat));
  EXPECT_FALSE(EqualizeSubpixel(&few));
  EXPECT_EQ(cv::norm(flat, flat0, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(few, few0, cv::NORM_INF), 0.0);
}

// And through the matcher: on the 16 seeded random-dot planes of the property test above, the
// RMS sub-pixel error (pixels within 1 px of the truth) with the correction is below that of
// SGBM's own sub-pixel values, summed over the planes whose disparities span at least 4 px.
TEST(StereoMatcherSubpixel, TheCorrectionLowersTheSubpixelErrorOnSlantedPlanes) {
  std::mt19937 rng(test::Seed());
  std::uniform_real_distribution<double> d0(8.0, 40.0), slope(-0.03, 0.03);
  double se_on = 0.0, se_off = 0.0;
  long n_on = 0, n_off = 0;
  int used = 0;
  for (int k = 0; k < 16; ++k) {
    const double a = d0(rng), gx = slope(rng), gy = slope(rng);
    const Stereogram s = MakeStereogram(rng, a, gx, gy);
    StereoMatcherParams on, off;
    off.equalize_subpixel = false;
    const cv::Mat d_on = StereoMatcher(on).Compute(s.left, s.right), d_off = StereoMatcher(off).Compute(s.left, s.right);
    cv::Mat probe = d_off.clone();
    if (!EqualizeSubpixel(&probe)) continue;  // spans less than 4 px: the matcher left it alone too
    ++used;
    for (int i = 0; i < d_on.rows * d_on.cols; ++i) {
      const float t = s.truth.at<float>(i);
      const float e_on = d_on.at<float>(i) - t, e_off = d_off.at<float>(i) - t;
      if (std::abs(e_on) < 1.0f) se_on += e_on * e_on, ++n_on;
      if (std::abs(e_off) < 1.0f) se_off += e_off * e_off, ++n_off;
    }
  }
  ASSERT_GE(used, 4);
  const double rms_on = std::sqrt(se_on / n_on), rms_off = std::sqrt(se_off / n_off);
  std::printf("[subpixel] %d random-dot planes: RMS sub-pixel error %.3f px with the correction, %.3f px without\n", used,
              rms_on, rms_off);
  EXPECT_LT(rms_on, rms_off);
}

TEST(StereoMatcherOcclusion, RejectsTheBackgroundHiddenBehindAForegroundStep) {
  // Background disparity 10 on the left half, a foreground block of disparity 30 on the right:
  // the background pixels just left of the step are visible in the left view only.
  std::mt19937 rng(test::Seed());
  const int w = 320, h = 120;
  cv::Mat tex(h, w + 100, CV_8U);
  cv::theRNG().state = rng();
  cv::randu(tex, 0, 255);
  cv::Mat left(h, w, CV_8U), right(h, w, CV_8U), truth(h, w, CV_32F);
  const int step = 200;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) truth.at<float>(y, x) = x >= step ? 30.f : 10.f;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) left.at<unsigned char>(y, x) = tex.at<unsigned char>(y, x + 50 + (x >= step ? 40 : 0));
  // Right pixel xr sees the foreground when xr + 30 >= step, else the background.
  for (int y = 0; y < h; ++y)
    for (int xr = 0; xr < w; ++xr) {
      const int xf = xr + 30, xb = xr + 10;
      const int x = xf >= step && xf < w ? xf : xb;
      right.at<unsigned char>(y, xr) = x < w ? left.at<unsigned char>(y, x) : 0;
    }
  StereoMatcherParams p;
  p.min_disparity_px = 0;
  p.num_disparities = 48;
  const cv::Mat d = StereoMatcher(p).Compute(left, right);
  // Left pixels in [step − 20, step) are occluded: reported as unknown, or (never) as wrong.
  int wrong = 0, occluded_reported = 0;
  for (int y = 10; y < h - 10; ++y)
    for (int x = 0; x < w; ++x) {
      const float v = d.at<float>(y, x);
      if (!std::isfinite(v)) continue;
      if (x >= step - 20 && x < step - 2) ++occluded_reported;
      else if (std::abs(v - truth.at<float>(y, x)) > 1.5f && std::abs(x - step) > 3) ++wrong;
    }
  EXPECT_LT(occluded_reported, 0.1 * 18 * (h - 20));
  EXPECT_LT(wrong, 0.01 * w * (h - 20));
}

TEST(StereoMatcherInput, MismatchedImagesAndBadParamsThrowInputError) {
  EXPECT_THROW((void)StereoMatcher().Compute(cv::Mat(10, 20, CV_8U), cv::Mat(10, 21, CV_8U)), ConfigError);
  StereoMatcherParams even;
  even.block_size = 4;
  EXPECT_THROW(StereoMatcher{even}, ConfigError);
  StereoMatcherParams wls_without_lr;
  wls_without_lr.wls = true;
  EXPECT_THROW(StereoMatcher{wls_without_lr}, ConfigError);
}

}  // namespace
}  // namespace trocar::perception
