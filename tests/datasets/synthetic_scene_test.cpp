// The synthetic scene against independent truth: a brute-force ray cast of its own triangles
// (Möller–Trumbore over every triangle) and capsules (closed form), written in this test.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <limits>
#include <random>

#include <opencv2/imgproc.hpp>

#include "trocar/common/labels.hpp"
#include "trocar/common/status.hpp"
#include "trocar/datasets/dvrk_io.hpp"
#include "trocar/datasets/synthetic_scene.hpp"

namespace trocar::datasets {
namespace {

struct Oracle {
  double t = std::numeric_limits<double>::infinity();
  std::uint16_t label = kLabelUnknown;
};

/// Brute force: the nearest of every triangle and capsule along o + t d.
Oracle CastBruteForce(const SyntheticRenderer& r, const Vec3& o, const Vec3& d,
                      const std::vector<SyntheticRenderer::LabelledTriangle>& tris,
                      const std::vector<SyntheticRenderer::LabelledCapsule>& caps) {
  Oracle best;
  for (const auto& tr : tris) {  // Möller–Trumbore
    const Vec3 e1 = tr.b - tr.a, e2 = tr.c - tr.a, p = d.cross(e2);
    const double det = e1.dot(p);
    if (std::abs(det) < 1e-18) continue;
    const Vec3 s = o - tr.a;
    const double u = s.dot(p) / det;
    if (u < 0 || u > 1) continue;
    const Vec3 q = s.cross(e1);
    const double v = d.dot(q) / det;
    if (v < 0 || u + v > 1) continue;
    const double t = e2.dot(q) / det;
    if (t > 0 && t < best.t) best = {t, tr.label};
  }
  for (const auto& lc : caps) {
    // Capsule: the distance from o + t d to the axis segment is convex in t, so the points
    // inside form one interval: golden-section search for the nearest approach, then bisection
    // for the entry (independent of the renderer's closed form).
    const Capsule& c = lc.capsule;
    auto gap = [&](double t) {
      const Vec3 x = o + t * d;
      const Vec3 ab = c.axis.b - c.axis.a;
      const double s = std::clamp((x - c.axis.a).dot(ab) / ab.squaredNorm(), 0.0, 1.0);
      return (x - c.axis.At(s)).norm() - c.radius_m;
    };
    double lo = 0.0, hi = 0.5;
    for (int k = 0; k < 200; ++k) {
      const double m1 = lo + 0.381966 * (hi - lo), m2 = hi - 0.381966 * (hi - lo);
      (gap(m1) < gap(m2) ? hi : lo) = (gap(m1) < gap(m2) ? m2 : m1);
    }
    const double tmin = 0.5 * (lo + hi);
    if (gap(tmin) > 0.0 || gap(0.0) <= 0.0) continue;
    double a = 0.0, b = tmin;
    for (int k = 0; k < 80; ++k) (gap(0.5 * (a + b)) <= 0.0 ? b : a) = 0.5 * (a + b);
    if (b < best.t) best = {b, lc.label};
  }
  (void)r;
  return best;
}

TEST(SyntheticScene, GroundTruthDepthAndLabelsEqualABruteForceRayCast) {
  SyntheticRenderer r(DefaultScenario());
  const StereoFrame f = r.Render(0, 3.2);  // both instruments in view, breathing mid-cycle
  const auto tris = r.Triangles();
  const auto caps = r.Capsules();
  const StereoCalibration& c = r.calibration();
  const double fx = c.left.K(0, 0), cx = c.left.K(0, 2), cy = c.left.K(1, 2);
  std::mt19937 rng(20261213u);
  std::uniform_int_distribution<int> U(0, c.width - 1), V(0, c.height - 1);
  int tool_pixels = 0, edge_mismatch = 0, interior_mismatch = 0;
  double worst_depth = 0.0;
  for (int k = 0; k < 300; ++k) {
    const int u = U(rng), v = V(rng);
    auto ray = [&](double uu, double vv) {
      return Vec3(r.T_W_C().linear() * Vec3((uu - cx) / fx, (vv - cy) / fx, 1.0));
    };
    const Oracle o = CastBruteForce(r, r.T_W_C().translation(), ray(u, v), tris, caps);
    const float z = f.depth_m.at<float>(v, u);
    const std::uint16_t l = f.labels.at<std::uint16_t>(v, u);
    tool_pixels += o.label < kLabelTissue && o.label != kLabelUnknown;
    if (o.label == l) {
      ASSERT_TRUE(std::isfinite(z));
      // Float rays and vertices: 1e-5 m (the oracles are exact to ~1e-12 m).
      worst_depth = std::max(worst_depth, std::abs(z - o.t));
      EXPECT_NEAR(z, o.t, 1e-5) << u << "," << v;
    } else {
      // A different label is allowed only within one pixel of an edge: some ray of the pixel's
      // ±1 px neighbourhood must see the renderer's label.
      bool near_edge = false;
      for (int dv = -1; dv <= 1 && !near_edge; ++dv)
        for (int du = -1; du <= 1 && !near_edge; ++du)
          near_edge = CastBruteForce(r, r.T_W_C().translation(), ray(u + du, v + dv), tris, caps).label == l;
      (near_edge ? edge_mismatch : interior_mismatch)++;
    }
  }
  std::printf("300 pixels: worst depth difference %.2g m, %d label mismatches at edges, %d inside; %d tool pixels\n",
              worst_depth, edge_mismatch, interior_mismatch, tool_pixels);
  EXPECT_EQ(interior_mismatch, 0);
  EXPECT_GT(tool_pixels, 10);  // the check covers instruments, not only tissue
}

TEST(SyntheticScene, InstrumentEdgesInTheLabelsMatchTheCapsulesWithinOnePixel) {
  // Along image rows crossing each shaft, the label boundary must lie within one pixel of where
  // the analytic capsule's silhouette is (first row pixel whose ray hits the capsule, by brute force).
  SyntheticRenderer r(DefaultScenario());
  const StereoFrame f = r.Render(0, 3.2);
  const auto caps = r.Capsules();
  const StereoCalibration& c = r.calibration();
  const double fx = c.left.K(0, 0), cx = c.left.K(0, 2), cy = c.left.K(1, 2);
  int checked = 0;
  for (int v = 20; v < c.height - 20; v += 37) {
    for (int u = 1; u < c.width; ++u) {
      const std::uint16_t a = f.labels.at<std::uint16_t>(v, u - 1), b = f.labels.at<std::uint16_t>(v, u);
      if (a == b || (a >= kLabelTissue && b >= kLabelTissue)) continue;
      // A label edge involving an instrument: the analytic capsule hit must change within ±1 px.
      const std::uint16_t tool = a < kLabelTissue ? a : b;
      auto hits_tool = [&](double uu) {
        const Vec3 d = r.T_W_C().linear() * Vec3((uu - cx) / fx, (v - cy) / fx, 1.0);
        const Vec3 o = r.T_W_C().translation();
        for (const auto& lc : caps) {
          if (lc.label != tool) continue;
          const Capsule& cp = lc.capsule;
          // Distance between the ray (a line from o) and the capsule axis segment, exactly.
          const Segment ray_seg{o, o + 0.5 * d};
          if (Distance(Capsule{ray_seg, 0.0}, cp).distance_m <= 0.0) return true;
        }
        return false;
      };
      bool changes = false;
      for (double uu = u - 2.0; uu <= u + 1.0 && !changes; uu += 1.0) changes = hits_tool(uu) != hits_tool(uu + 1.0);
      EXPECT_TRUE(changes) << "row " << v << " col " << u;
      ++checked;
    }
  }
  EXPECT_GT(checked, 4);
}

TEST(SyntheticScene, DeterministicBreathingAndPoses) {
  SyntheticRenderer r(DefaultScenario());
  const StereoFrame a = r.Render(5, 1.0), b = r.Render(5, 1.0);
  EXPECT_EQ(cv::norm(a.left, b.left, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(a.right, b.right, cv::NORM_INF), 0.0);
  // A quarter breathing period later the tissue has moved, by at most twice the amplitude.
  const StereoFrame q = r.Render(6, 2.0);
  double moved = 0.0;
  for (int v = 0; v < a.depth_m.rows; v += 8)
    for (int u = 0; u < a.depth_m.cols; u += 8)
      if (a.labels.at<std::uint16_t>(v, u) >= kLabelFirstOrgan && q.labels.at<std::uint16_t>(v, u) == a.labels.at<std::uint16_t>(v, u))
        moved = std::max(moved, double(std::abs(a.depth_m.at<float>(v, u) - q.depth_m.at<float>(v, u))));
  EXPECT_GT(moved, 0.0005);
  EXPECT_LT(moved, 0.02);
  // Poses in C: the commanded tool's RCM lies on its shaft line through the tip.
  ASSERT_EQ(a.instruments.size(), 2u);
  for (const auto& p : a.instruments) {
    const Vec3 axis = (p.tip_C - p.rcm_C).normalized();
    const Vec3 w = p.wrist_C - p.rcm_C;
    EXPECT_LT((w - w.dot(axis) * axis).norm(), 1e-9);
  }
}

// The sensor noise, from two renders of the same instant under different frame indices (only the
// noise differs): the difference of two noisy 8-bit images has variance 2σ² + 2/12 (the noise
// and the rounding of each), zero mean, and is uncorrelated between neighbouring pixels and
// between the two views at any horizontal shift a stereo matcher would search (a noise field
// shared by the views, shifted, would be matched as if it were texture). Pixels near 0 or 255
// (clipped) are left out. Tolerances: 5 % on the standard deviation and |r| < 0.03, over
// ~10⁵ samples per statistic (the sampling error of r is ~0.003).
TEST(SyntheticScene, SensorNoiseHasItsVarianceAndIsIndependentAcrossPixelsAndViews) {
  Scenario sc = DefaultScenario();
  sc.endoscope.width = 320;
  sc.endoscope.height = 256;
  SyntheticRenderer r(sc);
  const StereoFrame a = r.Render(3, 0.7), b = r.Render(4, 0.7);
  cv::Mat dl, dr;
  cv::subtract(a.left, b.left, dl, cv::noArray(), CV_32F);
  cv::subtract(a.right, b.right, dr, cv::noArray(), CV_32F);
  const auto usable = [](const cv::Mat& x, const cv::Mat& y, int v, int u, int c) {
    const int p = x.at<cv::Vec3b>(v, u)[c], q = y.at<cv::Vec3b>(v, u)[c];
    return p > 8 && p < 247 && q > 8 && q < 247;
  };
  double sum = 0, sum2 = 0;
  long n = 0;
  for (int v = 0; v < dl.rows; ++v)
    for (int u = 0; u < dl.cols; ++u)
      for (int c = 0; c < 3; ++c)
        if (usable(a.left, b.left, v, u, c)) {
          const double d = dl.at<cv::Vec3f>(v, u)[c];
          sum += d, sum2 += d * d, ++n;
        }
  ASSERT_GT(n, 50000);
  const double sigma = sc.endoscope.noise_levels, mean = sum / n, sd = std::sqrt(sum2 / n - mean * mean);
  EXPECT_NEAR(mean, 0.0, 0.05);
  EXPECT_NEAR(sd, std::sqrt(2 * sigma * sigma + 2.0 / 12.0), 0.05 * std::sqrt(2 * sigma * sigma));
  // Correlation of x(v, u) with y(v, u + shift), channel by channel.
  // x, y: differences of the pairs (xa, xb) and (ya, yb).
  const auto corr = [&](const cv::Mat& x, const cv::Mat& xa, const cv::Mat& xb, const cv::Mat& y,
                        const cv::Mat& ya, const cv::Mat& yb, int shift) {
    double sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0;
    long m = 0;
    for (int v = 0; v < x.rows; ++v)
      for (int u = 0; u + shift < x.cols; ++u)
        for (int c = 0; c < 3; ++c) {
          if (!usable(xa, xb, v, u, c) || !usable(ya, yb, v, u + shift, c)) continue;
          const double p = x.at<cv::Vec3f>(v, u)[c], q = y.at<cv::Vec3f>(v, u + shift)[c];
          sx += p, sy += q, sxx += p * p, syy += q * q, sxy += p * q, ++m;
        }
    const double cov = sxy / m - sx / m * sy / m;
    return cov / std::sqrt((sxx / m - sx / m * sx / m) * (syy / m - sy / m * sy / m));
  };
  EXPECT_LT(std::abs(corr(dl, a.left, b.left, dl, a.left, b.left, 1)), 0.03);
  for (int shift = 0; shift <= 64; shift += 4) {
    EXPECT_LT(std::abs(corr(dl, a.left, b.left, dr, a.right, b.right, shift)), 0.03) << "shift " << shift;
  }
}

// Each degradation of ImageDegradations does what it says, against the same frame rendered
// without it: ground truth (depth, labels) unchanged; a change confined to the view it names.
TEST(SyntheticScene, DegradationsChangeTheImagesAsSpecified) {
  const Scenario base = DefaultScenario();
  const StereoFrame clean = SyntheticRenderer(base).Render(0, 1.0);
  const auto render = [&](auto&& set) {
    Scenario sc = base;
    set(sc.endoscope.degradations);
    return SyntheticRenderer(sc).Render(0, 1.0);
  };
  const auto grey_mean = [](const cv::Mat& bgr, const cv::Rect& roi) {
    const cv::Scalar m = cv::mean(bgr(roi));
    return m[0] + m[1] + m[2];
  };
  const cv::Size sz = clean.left.size();
  const cv::Rect centre(sz.width / 2 - 40, sz.height / 2 - 40, 80, 80), corner(0, 0, 80, 80);
  const auto truth_kept = [&](const StereoFrame& f) {
    EXPECT_EQ(cv::norm(f.labels, clean.labels, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::countNonZero((f.depth_m == clean.depth_m) | (f.depth_m != f.depth_m)),
              static_cast<int>(f.depth_m.total()));
  };
  {  // vignetting: the corners darken by far more than the centre
    SCOPED_TRACE("vignetting");
    const StereoFrame f = render([](ImageDegradations& d) { d.vignetting = 0.5; });
    truth_kept(f);
    const double c = grey_mean(f.left, centre) / grey_mean(clean.left, centre);
    const double k = grey_mean(f.left, corner) / grey_mean(clean.left, corner);
    std::printf("vignetting 0.5: centre x%.3f, corner x%.3f\n", c, k);
    EXPECT_GT(c, 0.97);
    EXPECT_LT(k, 0.85);
  }
  {  // the right camera's gain: the left view is untouched, the right one's red halved
    SCOPED_TRACE("right gain");
    const StereoFrame f = render([](ImageDegradations& d) { d.right_gain_rgb = Vec3(0.5, 1.0, 1.0); });
    truth_kept(f);
    EXPECT_EQ(cv::norm(f.left, clean.left, cv::NORM_INF), 0.0);
    const cv::Scalar a = cv::mean(f.right), b = cv::mean(clean.right);
    std::printf("right red gain 0.5: B x%.3f G x%.3f R x%.3f (8-bit, after the tone curve)\n", a[0] / b[0], a[1] / b[1], a[2] / b[2]);
    EXPECT_NEAR(a[0] / b[0], 1.0, 0.01);
    EXPECT_NEAR(a[1] / b[1], 1.0, 0.01);
    EXPECT_LT(a[2] / b[2], 0.85);
  }
  {  // dense smoke: every pixel tends to the airlight; thin smoke lowers the contrast
    SCOPED_TRACE("haze");
    const StereoFrame dense = render([](ImageDegradations& d) { d.haze_per_m = 500.0; });
    const StereoFrame thin = render([](ImageDegradations& d) { d.haze_per_m = 5.0; });
    truth_kept(dense);
    cv::Scalar m, sd_dense, sd_thin, sd_clean;
    cv::meanStdDev(dense.left, m, sd_dense);
    cv::meanStdDev(thin.left, m, sd_thin);
    cv::meanStdDev(clean.left, m, sd_clean);
    std::printf("haze: colour std clean %.1f, thin %.1f, dense %.1f levels\n", sd_clean[1], sd_thin[1], sd_dense[1]);
    EXPECT_LT(sd_dense[1], 3.0 * base.endoscope.noise_levels);  // only the sensor noise is left
    EXPECT_LT(sd_thin[1], sd_clean[1]);
  }
  {  // specular gain: more saturated highlights on the tissue
    SCOPED_TRACE("specular");
    const StereoFrame f = render([](ImageDegradations& d) { d.specular_gain = 5.0; });
    truth_kept(f);
    const auto saturated = [](const cv::Mat& bgr) {
      cv::Mat g;
      cv::cvtColor(bgr, g, cv::COLOR_BGR2GRAY);
      return cv::countNonZero(g >= 250);
    };
    std::printf("specular gain 5: saturated pixels %d -> %d\n", saturated(clean.left), saturated(f.left));
    EXPECT_GT(saturated(f.left), saturated(clean.left) + 100);
  }
  {  // defocus: the image is the clean one through a Gaussian of that sigma
    SCOPED_TRACE("blur");
    const StereoFrame f = render([](ImageDegradations& d) { d.defocus_blur_px = 1.5; });
    truth_kept(f);
    cv::Mat expect;
    cv::GaussianBlur(clean.right, expect, cv::Size(0, 0), 1.5 * sz.width / 640.0, 1.5 * sz.width / 640.0,
                     cv::BORDER_REFLECT);
    EXPECT_EQ(cv::norm(f.right, expect, cv::NORM_INF), 0.0);
  }
}

// The surgeon's instrument held by the dVRK PSM (shared arm and tool files) instead of its script:
// joint keys through the arm's kinematics. Truth: with yaw = pitch = 0 the shaft points at the
// aim point; the wrist sits (insertion − 0.4318 + 0.4162) m from the RCM (the PSM's geometry:
// insertion offset and tool length); a pure insertion step slides the wrist along the shaft by
// that step; a wrist joint bends the jaws off the shaft line; and the rendered frame's depth and
// labels agree with the brute-force cast of the scene's own geometry.
TEST(SyntheticScene, APsmDrivenInstrumentFollowsTheArmsKinematics) {
  Scenario sc = DefaultScenario();
  InstrumentSpec& surgeon = sc.instruments[1];
  const Vec3 aim = surgeon.keys[2].tip_W;  // in the middle of the view
  const double reach = (aim - surgeon.trocar_W).norm();
  const std::filesystem::path dvrk = std::filesystem::path(TROCAR_SHARED_DATA) / "dvrk";
  PsmDrive d;
  d.arm_file = (dvrk / "kinematic_PSM.json").string();
  d.tool_file = (dvrk / "tool_LARGE_NEEDLE_DRIVER_400006.json").string();
  d.chain = ReadDvrkArmWithTool(d.arm_file, d.tool_file);
  d.aim_W = aim;
  const double q3 = reach + 0.4318 - 0.4162 - 0.03;  // the wrist 3 cm short of the aim point
  d.keys = {{0.0, {0, 0, q3, 0, 0, 0}, 0.3}, {1.0, {0, 0, q3 + 0.01, 0, 0, 0}, 0.3},
            {2.0, {0.1, -0.05, q3 + 0.01, 0.5, 0.4, -0.3}, 0.5}};
  surgeon.keys.clear();
  surgeon.psm = d;
  ASSERT_NO_THROW(sc.Validate());
  SyntheticRenderer r(sc);
  const auto wrist_at = [&](double t) { return r.ScriptedStates(t)[1].wrist->wrist_W; };
  const Vec3 w0 = wrist_at(0.0), w1 = wrist_at(1.0);
  EXPECT_LT(((w0 - surgeon.trocar_W).normalized() - (aim - surgeon.trocar_W).normalized()).norm(), 1e-9);
  EXPECT_NEAR((w0 - surgeon.trocar_W).norm(), q3 - 0.4318 + 0.4162, 1e-9);
  EXPECT_LT((w1 - w0 - 0.01 * (aim - surgeon.trocar_W).normalized()).norm(), 1e-9);
  // Straight at t = 0 (jaws along the shaft), bent at t = 2 by the wrist joints.
  const auto straight = r.ScriptedStates(0.0)[1], bent = r.ScriptedStates(2.0)[1];
  const Vec3 axis0 = (straight.wrist->wrist_W - surgeon.trocar_W).normalized();
  // (The files give π/2 as 1.5708: the straight jaws are off the shaft by ~1e-5 rad.)
  EXPECT_LT(((straight.tip_W - straight.wrist->jaw_base_W).normalized() - axis0).norm(), 1e-4);
  EXPECT_NEAR((straight.wrist->jaw_base_W - straight.wrist->wrist_W).norm(), 0.0091, 1e-9);
  const Vec3 axis2 = (bent.wrist->wrist_W - surgeon.trocar_W).normalized();
  EXPECT_GT(((bent.tip_W - bent.wrist->jaw_base_W).normalized() - axis2).norm(), 0.1);
  // The rendered frame against the brute-force cast, over the instrument's own pixels.
  const StereoFrame f = r.Render(0, 2.0);
  const auto tris = r.Triangles();
  const auto caps = r.Capsules();
  const StereoCalibration& c = r.calibration();
  const double fx = c.left.K(0, 0), cx = c.left.K(0, 2), cy = c.left.K(1, 2);
  const std::uint16_t label = kLabelFirstInstrument + 1;
  int checked = 0;
  for (int v = 2; v < c.height - 2 && checked < 40; v += 3)
    for (int u = 2; u < c.width - 2 && checked < 40; u += 3) {
      bool interior = true;  // all 5 × 5 neighbours carry the instrument's label
      for (int dv = -2; dv <= 2; ++dv)
        for (int du = -2; du <= 2; ++du) interior &= f.labels.at<std::uint16_t>(v + dv, u + du) == label;
      if (!interior) continue;
      const Vec3 ray = r.T_W_C().linear() * Vec3((u - cx) / fx, (v - cy) / fx, 1.0);
      const Oracle o = CastBruteForce(r, r.T_W_C().translation(), ray, tris, caps);
      EXPECT_EQ(o.label, label) << u << "," << v;
      EXPECT_NEAR(f.depth_m.at<float>(v, u), o.t, 1e-5) << u << "," << v;
      ++checked;
    }
  EXPECT_GE(checked, 40) << cv::countNonZero(f.labels == label) << " pixels of the instrument";  // in view
}

TEST(SyntheticScene, PsmJointKeysOutsideTheLimitsNameTheJoint) {
  Scenario sc = DefaultScenario();
  const std::filesystem::path dvrk = std::filesystem::path(TROCAR_SHARED_DATA) / "dvrk";
  PsmDrive d;
  d.chain = ReadDvrkArmWithTool(dvrk / "kinematic_PSM.json", dvrk / "tool_LARGE_NEEDLE_DRIVER_400006.json");
  d.aim_W = Vec3::Zero();
  d.keys = {{0.0, {0, 0, 0.3, 0, 0, 0}, 0.0}};  // insertion beyond its 0.24 m
  sc.instruments[1].keys.clear();
  sc.instruments[1].psm = d;
  try {
    sc.Validate();
    ADD_FAILURE() << "no error";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("joint_keys[0]: insertion = 0.3"), std::string::npos) << e.what();
  }
  sc.instruments[1].psm->keys[0].q = {0, 0, 0.1};
  EXPECT_THROW(sc.Validate(), ConfigError);
}

TEST(SyntheticScene, InvalidScenariosNameTheField) {
  Scenario s = DefaultScenario();
  s.task.commanded_instrument = "nobody";
  try {
    SyntheticRenderer r(s);
    ADD_FAILURE();
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("commanded_instrument 'nobody'"), std::string::npos) << e.what();
  }
  s = DefaultScenario();
  s.instruments[0].keys[1].t_s = -1.0;
  EXPECT_THROW(SyntheticRenderer{s}, ConfigError);
  s = DefaultScenario();
  s.organs[0].radii_m.x() = 0.0;
  EXPECT_THROW(SyntheticRenderer{s}, ConfigError);
}

}  // namespace
}  // namespace trocar::datasets
