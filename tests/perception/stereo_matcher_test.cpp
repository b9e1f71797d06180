// Stereo matching against independent truth: Middlebury 2006 "Aloe" ground truth (Scharstein &
// Pal, CVPR 2007; OpenCV samples copy in ../shared/data/middlebury_aloe) and seeded random-dot
// stereograms with an exactly known disparity.
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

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
