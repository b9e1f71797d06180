// The stereo depth pipeline: on the SCARED da Vinci Xi pair (EndoVis 2019, dataset 1 keyframe 1;
// see ../shared/data/MANIFEST.md) with its calibration, and on an exactly known synthetic pair.
#include <gtest/gtest.h>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <filesystem>
#include <random>

#include "scared_pair.hpp"
#include "test_config.hpp"
#include "trocar/common/status.hpp"
#include "trocar/datasets/calibration_io.hpp"
#include "trocar/datasets/frame_io.hpp"
#include "trocar/perception/stereo_depth.hpp"

namespace trocar::perception {
namespace {

using test::Scared;
using test::ScaredPair;

/// Pixels of the output grid seen by both cameras: inside the rectified left image, and at the
/// far end of the working range still inside the rectified right image.
double FractionKnownWhereBothSee(const StereoDepth& depth, const DepthFrame& f) {
  const cv::Mat& q = depth.rectifier().left_pixels_rectified();
  const cv::Size ws = depth.rectifier().working_size();
  long both = 0, known = 0;
  for (int v = 0; v < ws.height; ++v)
    for (int u = 0; u < ws.width; ++u) {
      const cv::Vec2f p = q.at<cv::Vec2f>(v, u);
      if (p[0] < 0 || p[1] < 0 || p[0] > ws.width - 1 || p[1] > ws.height - 1) continue;
      if (p[0] - depth.max_disparity_px() < 0) continue;
      ++both;
      known += std::isfinite(f.depth_m.at<float>(v, u));
    }
  return double(known) / double(both);
}

TEST(StereoDepthScared, RectifiedResidualAndDensity) {
  const ScaredPair& s = Scared();
  StereoDepth depth(s.calib);
  const DepthFrame f = depth.Process(s.left, s.right);
  ASSERT_TRUE(f.check.ran && f.check.valid);
  std::printf("SCARED: residual %.3f px (%d matches), known depth on %.3f of the pixels both cameras see\n",
              f.check.residual_before_px, f.check.matches, FractionKnownWhereBothSee(depth, f));
  EXPECT_LE(f.check.residual_before_px, 0.5);
  EXPECT_FALSE(f.check.corrected);
  EXPECT_GE(FractionKnownWhereBothSee(depth, f), 0.85);
  // Porcine abdomen 5–20 cm from the lens: every depth inside the working range, median plausible.
  std::vector<float> z;
  for (int v = 0; v < f.depth_m.rows; ++v)
    for (int u = 0; u < f.depth_m.cols; ++u)
      if (std::isfinite(f.depth_m.at<float>(v, u))) z.push_back(f.depth_m.at<float>(v, u));
  std::nth_element(z.begin(), z.begin() + z.size() / 2, z.end());
  EXPECT_GT(z[z.size() / 2], 0.04);
  EXPECT_LT(z[z.size() / 2], 0.25);
}

// A nearest depth whose disparity exceeds the working image (the shared bad input --min-depth 1e-6,
// which allocated 24 GB of SGBM cost volume) is a ConfigError naming the field and the bound:
// f·B / width, from the calibration (f of the working image, the SCARED pair's 4.14 mm baseline).
TEST(StereoDepthScared, ANearestDepthBeyondTheImageIsRefused) {
  const ScaredPair& s = Scared();
  StereoDepthParams p;
  p.min_depth_m = 1e-6;
  try {
    StereoDepth depth(s.calib, p);
    FAIL() << "accepted min_depth_m = 1e-6";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("StereoDepthParams.min_depth_m = 1e-06: gives disparities up to"), std::string::npos)
        << e.what();
  }
  const StereoDepth ok(s.calib);  // the default 35 mm searches well inside the image
  EXPECT_LT(ok.max_disparity_px(), ok.rectifier().working_size().width);
}

TEST(StereoDepthScared, PointsReprojectOntoTheirUnrectifiedLeftPixels) {
  // Independent of the rectification: OpenCV's projectPoints through the left camera's own
  // intrinsics and distortion must land each point on the pixel it was reported at.
  const ScaredPair& s = Scared();
  StereoDepth depth(s.calib);
  const DepthFrame f = depth.Process(s.left, s.right);
  std::vector<cv::Point3f> pts;
  std::vector<cv::Point2f> px;
  for (int v = 0; v < f.points_C.rows; v += 7)
    for (int u = 0; u < f.points_C.cols; u += 7) {
      const cv::Vec3f p = f.points_C.at<cv::Vec3f>(v, u);
      if (!std::isfinite(p[2])) continue;
      pts.emplace_back(p[0], p[1], p[2]);
      px.emplace_back(float(u), float(v));
    }
  ASSERT_GT(pts.size(), 1000u);
  cv::Mat K(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) K.at<double>(r, c) = f.camera.K(r, c);
  std::vector<cv::Point2f> proj;
  cv::projectPoints(pts, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), K, f.camera.distortion, proj);
  double worst = 0.0;
  for (std::size_t i = 0; i < proj.size(); ++i) worst = std::max(worst, double(cv::norm(proj[i] - px[i])));
  EXPECT_LT(worst, 0.01);  // float rays; undistortPoints iterates to ~1e-3 px
}

/// R rotated by `deg` about `axis` (the corrupted calibration of the acceptance test).
StereoCalibration Corrupted(StereoCalibration c, const Vec3& axis, double deg) {
  c.R_right_left = Eigen::AngleAxisd(deg * M_PI / 180.0, axis.normalized()).toRotationMatrix() * c.R_right_left;
  return c;
}

TEST(StereoDepthScared, SelfCheckRepairsARotationCorruptedByHalfADegree) {
  const ScaredPair& s = Scared();
  for (const Vec3& axis : std::vector<Vec3>{Vec3::UnitX(), Vec3::UnitZ(), Vec3(1, 0, 1)}) {
    SCOPED_TRACE(::testing::Message() << "axis " << axis.transpose());
    StereoDepth depth(Corrupted(s.calib, axis, 0.5));
    const DepthFrame f = depth.Process(s.left, s.right);
    std::printf("R corrupted by 0.5 deg about (%g %g %g): residual %.3f -> %.3f px\n", axis.x(), axis.y(), axis.z(),
                f.check.residual_before_px, f.check.residual_after_px);
    EXPECT_GT(f.check.residual_before_px, 1.0);
    EXPECT_TRUE(f.check.corrected);
    EXPECT_LT(f.check.residual_after_px, 1.0);
    // The next checked frame starts from the corrected rectification.
    const DepthFrame g = depth.Process(s.left, s.right);
    EXPECT_FALSE(g.check.ran);
    EXPECT_DOUBLE_EQ(g.check.residual_after_px, f.check.residual_after_px);
  }
}

// The self-check off the frame path (job → check on any thread → apply) makes the same correction
// as the synchronous check on the same frame: the next frames' depth is identical, bit for bit.
TEST(StereoDepthScared, SelfCheckOffTheFramePathEqualsTheSynchronousOne) {
  const ScaredPair& s = Scared();
  const StereoCalibration bad = Corrupted(s.calib, Vec3(1, 0, 1), 0.5);
  StereoDepthParams sync_p, async_p;
  sync_p.check_every_n_frames = 1000;  // frame 0 only
  async_p.check_every_n_frames = 0;
  StereoDepth sync(bad, sync_p), async(bad, async_p);
  (void)sync.Process(s.left, s.right);
  (void)async.Process(s.left, s.right);
  const SelfCheckResult r = StereoDepth::RunSelfCheck(async.MakeSelfCheckJob());
  ASSERT_TRUE(r.report.ran);
  ASSERT_TRUE(r.correction.has_value());
  async.ApplySelfCheck(r);
  ASSERT_EQ(sync.state().corrections.size(), 1u);
  ASSERT_EQ(async.state().corrections.size(), 1u);
  EXPECT_EQ(sync.state().corrections[0].shift_px, async.state().corrections[0].shift_px);
  EXPECT_EQ(sync.state().corrections[0].slope_x, async.state().corrections[0].slope_x);
  EXPECT_EQ(sync.state().corrections[0].slope_y, async.state().corrections[0].slope_y);
  const DepthFrame a = sync.Process(s.left, s.right), b = async.Process(s.left, s.right);
  EXPECT_EQ(cv::norm(a.disparity_px != b.disparity_px, cv::NORM_L1), 0.0);
  EXPECT_LT(b.check.residual_after_px, 1.0);  // the applied check's report
}

TEST(StereoDepthSynthetic, RecoversTheDepthOfAFrontoParallelPlane) {
  // Ideal rig: identical pinhole cameras, no distortion, 4 mm baseline, f = 500 px at 640×480.
  // The right image of a plane at depth z is the left one shifted by exactly f·B/z pixels.
  StereoCalibration c;
  c.width = 640;
  c.height = 480;
  c.left.K << 500, 0, 319.5, 0, 500, 239.5, 0, 0, 1;
  c.right.K = c.left.K;
  c.left.distortion.assign(5, 0.0);
  c.right.distortion.assign(5, 0.0);
  c.t_right_left_m = Vec3(-0.004, 0, 0);
  std::mt19937 rng(test::Seed());
  for (const int d : {10, 20, 40}) {
    const double z = 500 * 0.004 / d;
    cv::Mat tex(480, 640 + d, CV_8UC3);
    cv::theRNG().state = rng();
    cv::randu(tex, cv::Scalar::all(0), cv::Scalar::all(255));
    cv::GaussianBlur(tex, tex, cv::Size(0, 0), 1.0);
    const cv::Mat left = tex.colRange(0, 640).clone(), right = tex.colRange(d, 640 + d).clone();
    StereoDepthParams p;
    p.rectifier.working_width_px = 0;
    StereoDepth depth(c, p);
    const DepthFrame f = depth.Process(left, right);
    int known = 0, good = 0;
    for (int v = 0; v < 480; ++v)
      for (int u = 0; u < 640; ++u) {
        const float zz = f.depth_m.at<float>(v, u);
        if (!std::isfinite(zz)) continue;
        ++known;
        good += std::abs(zz - z) <= 0.01 * z;  // 1 % of depth
      }
    SCOPED_TRACE(::testing::Message() << "disparity " << d);
    EXPECT_GT(known, 0.8 * 640 * 480);
    EXPECT_GT(good, 0.99 * known);
  }
}

TEST(StereoDepthInput, WrongImageSizeForTheCalibrationIsAnInputError) {
  const ScaredPair& s = Scared();
  StereoDepth depth(s.calib);
  cv::Mat small;
  cv::resize(s.right, small, cv::Size(640, 512));
  EXPECT_THROW((void)depth.Process(s.left, small), ConfigError);
  StereoCalibration no_size = s.calib;
  no_size.width = no_size.height = 0;
  EXPECT_THROW(StereoDepth{no_size}, ConfigError);
}

}  // namespace
}  // namespace trocar::perception
