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
  std::printf("SCARED: residual %.3f -> %.3f px (%d matches; worst third %.2f -> %.2f px, recalibrated %d), known "
              "depth on %.3f of the pixels both cameras see\n",
              f.check.residual_before_px, f.check.residual_after_px, f.check.matches, f.check.thirds_before.worst(),
              f.check.thirds_after.worst(), int(f.check.recalibrated), FractionKnownWhereBothSee(depth, f));
  // The shipped calibration is good overall (0.40 px) and leaves about 0.5 px in the left third:
  // the self-check refines it where that third measures above 0.5 px (to about 0.2 px), leaves it
  // where it does not, and nothing is worse for it either way.
  EXPECT_LE(f.check.residual_before_px, 0.5);
  EXPECT_LE(f.check.residual_after_px, f.check.residual_before_px);
  EXPECT_LE(f.check.thirds_after.worst(), 0.5);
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

/// t rotated by `deg` about `axis` (the baseline's direction corrupted).
StereoCalibration BaselineTurned(StereoCalibration c, const Vec3& axis, double deg) {
  c.t_right_left_m = Eigen::AngleAxisd(deg * M_PI / 180.0, axis.normalized()).toRotationMatrix() * c.t_right_left_m;
  return c;
}

std::string Thirds(const ResidualByThird& t) {
  char b[160];
  std::snprintf(b, sizeof b, "cols %.2f %.2f %.2f rows %.2f %.2f %.2f", t.columns[0], t.columns[1], t.columns[2],
                t.rows[0], t.rows[1], t.rows[2]);
  return b;
}

// Issue 21's acceptance: the SCARED pair with its calibration's R corrupted by 1, 2 and 3 degrees
// about x, y, z and all three, and its baseline's direction by 2 degrees: one self-check leaves
// at most 0.5 source px of vertical residual in every third of the image (by column and by row).
// The truth is the images themselves (the residual is measured on them); the recovered rotation
// is also compared with the shipped calibration (its own residual is about 0.4 px, so it is a
// reference, not an exact truth: within 0.3 degrees about the axes the matches see).
TEST(StereoDepthScared, SelfCheckRecalibratesExtrinsicsCorruptedByUpToThreeDegrees) {
  const ScaredPair& s = Scared();
  struct Case {
    std::string what;
    StereoCalibration calib;
  };
  std::vector<Case> cases;
  const std::vector<std::pair<const char*, Vec3>> axes = {
      {"x", Vec3::UnitX()}, {"y", Vec3::UnitY()}, {"z", Vec3::UnitZ()}, {"xyz", Vec3(1, 1, 1)}};
  for (const auto& [name, axis] : axes)
    for (double deg : {1.0, 2.0, 3.0})
      cases.push_back({"R " + std::to_string(int(deg)) + " deg about " + name, Corrupted(s.calib, axis, deg)});
  cases.push_back({"t 2 deg about y", BaselineTurned(s.calib, Vec3::UnitY(), 2.0)});
  cases.push_back({"t 2 deg about z", BaselineTurned(s.calib, Vec3::UnitZ(), 2.0)});
  for (const Case& c : cases) {
    SCOPED_TRACE(c.what);
    StereoDepth depth(c.calib);
    const DepthFrame f = depth.Process(s.left, s.right);
    const StereoDepthState st = depth.state();
    double rot_err = NAN, t_err = NAN;
    if (st.extrinsics) {
      rot_err = Eigen::AngleAxisd(st.extrinsics->R_right_left * s.calib.R_right_left.transpose()).angle() * 180 / M_PI;
      const Vec3 a = st.extrinsics->t_right_left_m.normalized(), b = s.calib.t_right_left_m.normalized();
      t_err = std::atan2(a.cross(b).norm(), a.dot(b)) * 180 / M_PI;
    }
    std::printf("%-18s residual %6.2f -> %.2f px (%s -> %s), rounds %d, t estimated %d, R off the shipped one by %.3f deg, "
                "t off by %.2f deg (H leaves %.2f px), check %.0f ms\n",
                c.what.c_str(), f.check.residual_before_px, f.check.residual_after_px, Thirds(f.check.thirds_before).c_str(),
                Thirds(f.check.thirds_after).c_str(), f.check.refinement_rounds,
                int(f.check.refinement.baseline_direction_estimated), rot_err, t_err,
                f.check.refinement.homography_median_px, f.timings.check_ms);
    EXPECT_TRUE(f.check.recalibrated);
    EXPECT_LE(f.check.residual_after_px, 0.5);
    EXPECT_LT(rot_err, 0.3);
    EXPECT_LT(t_err, 1.0);
    if (c.what[0] == 't') {
      EXPECT_TRUE(f.check.refinement.baseline_direction_estimated);
    }
    for (int k = 0; k < 3; ++k) {
      EXPECT_LE(f.check.thirds_after.columns[k], 0.5) << "column third " << k;
      EXPECT_LE(f.check.thirds_after.rows[k], 0.5) << "row third " << k;
    }
  }
}

// The self-check off the frame path (job → check on any thread → apply) makes the same correction
// as the synchronous check on the same frame: the next frames' depth is identical, bit for bit;
// so does a restored state (a resumed offline run).
TEST(StereoDepthScared, SelfCheckOffTheFramePathEqualsTheSynchronousOne) {
  const ScaredPair& s = Scared();
  const StereoCalibration bad = Corrupted(s.calib, Vec3(1, 0, 1), 0.5);
  for (const bool refine : {true, false}) {
    SCOPED_TRACE(refine ? "extrinsics refined" : "image-space correction only");
    StereoDepthParams sync_p, async_p;
    sync_p.check_every_n_frames = 1000;  // frame 0 only
    async_p.check_every_n_frames = 0;
    sync_p.refine_extrinsics = async_p.refine_extrinsics = refine;
    StereoDepth sync(bad, sync_p), async(bad, async_p), restored(bad, async_p);
    (void)sync.Process(s.left, s.right);
    (void)async.Process(s.left, s.right);
    const SelfCheckResult r = StereoDepth::RunSelfCheck(async.MakeSelfCheckJob());
    ASSERT_TRUE(r.report.ran);
    ASSERT_EQ(r.extrinsics.has_value(), refine);
    async.ApplySelfCheck(r);
    const StereoDepthState a_st = sync.state(), b_st = async.state();
    ASSERT_EQ(a_st.extrinsics.has_value(), refine);
    ASSERT_EQ(b_st.extrinsics.has_value(), refine);
    if (refine) {
      EXPECT_EQ(a_st.extrinsics->R_right_left, b_st.extrinsics->R_right_left);
      EXPECT_EQ(a_st.extrinsics->t_right_left_m, b_st.extrinsics->t_right_left_m);
    } else {
      ASSERT_EQ(a_st.corrections.size(), 1u);
    }
    ASSERT_EQ(a_st.corrections.size(), b_st.corrections.size());
    for (std::size_t i = 0; i < a_st.corrections.size(); ++i) {
      EXPECT_EQ(a_st.corrections[i].shift_px, b_st.corrections[i].shift_px);
      EXPECT_EQ(a_st.corrections[i].slope_x, b_st.corrections[i].slope_x);
      EXPECT_EQ(a_st.corrections[i].slope_y, b_st.corrections[i].slope_y);
    }
    restored.Restore(b_st);
    const DepthFrame a = sync.Process(s.left, s.right), b = async.Process(s.left, s.right),
                     c = restored.Process(s.left, s.right);
    EXPECT_EQ(cv::norm(a.disparity_px != b.disparity_px, cv::NORM_L1), 0.0);
    EXPECT_EQ(cv::norm(a.depth_m != c.depth_m, cv::NORM_L1), 0.0);
    EXPECT_LT(b.check.residual_after_px, 1.0);  // the applied check's report
  }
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
