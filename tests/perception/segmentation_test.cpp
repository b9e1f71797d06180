#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <set>

#include "synthetic_frame.hpp"
#include "test_config.hpp"
#include "trocar/common/segment.hpp"
#include "trocar/common/status.hpp"
#include "trocar/perception/pcl_cloud.hpp"
#include "trocar/perception/segmentation.hpp"

#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

namespace trocar::perception {
namespace {

double AngleDeg(const Vec3& a, const Vec3& b) {
  return std::acos(std::min(1.0, std::abs(a.normalized().dot(b.normalized())))) * 180.0 / M_PI;
}

// How far `p` lies outside the shaft `s` (negative inside).
double GapToShaft(const Capsule& s, const Vec3& p) { return Distance(s, Capsule{{p, p}, 0.0}).distance_m; }

TEST(Segmentation, InstrumentIouAndShaftAxisOnRenderedFrames) {
  std::mt19937 rng(test::Seed());
  const Segmenter seg;
  double worst_iou = 1.0, worst_angle = 0.0;
  for (int k = 0; k < 12; ++k) {
    const test::SyntheticFrame f = test::RenderSyntheticFrame(rng);
    const SegmentationResult r = seg.Segment(f.points_C, f.colour);
    SCOPED_TRACE(::testing::Message() << "frame " << k);
    ASSERT_EQ(r.instruments.size(), 1u);
    long inter = 0, uni = 0;
    for (int v = 0; v < f.truth.rows; ++v)
      for (int u = 0; u < f.truth.cols; ++u) {
        const bool t = f.truth.at<unsigned char>(v, u) == 2;
        const bool p = r.labels.at<std::uint16_t>(v, u) == kLabelFirstInstrument;
        inter += t && p;
        uni += t || p;
      }
    const double iou = double(inter) / double(uni);
    const InstrumentDetection& d = r.instruments[0];
    const double angle = AngleDeg(d.axis_dir_C, f.shaft_tip - f.shaft_base);
    worst_iou = std::min(worst_iou, iou);
    worst_angle = std::max(worst_angle, angle);
    EXPECT_GE(iou, 0.8);
    EXPECT_LE(angle, 2.0);
    EXPECT_NEAR(d.radius_m, f.shaft_radius, 0.0005);
    // The axis points from the border (trocar side) towards the tip.
    EXPECT_GT(d.axis_dir_C.dot(f.shaft_tip - f.shaft_base), 0.0);
    // The fitted tip lies on the true axis near the true tip (the rounded end is partly hidden).
    EXPECT_LT((d.tip_C - f.shaft_tip).norm(), 2.0 * f.shaft_radius + 0.002);
    // The labelled end reaches at least the fitted tip; this shaft has no jaws, so no farther than
    // the label margin past its true tip.
    EXPECT_GE((d.end_C - d.base_C).dot(d.axis_dir_C), (d.tip_C - d.base_C).norm() - 1e-9);
    EXPECT_LT((d.end_C - f.shaft_tip).norm(), 2.0 * f.shaft_radius + 0.002 + seg.params().label_margin_m);
    // Wall and bladder are different organ clusters.
    std::set<int> wall, bladder;
    for (int v = 0; v < f.truth.rows; v += 4)
      for (int u = 0; u < f.truth.cols; u += 4) {
        const int l = r.labels.at<std::uint16_t>(v, u);
        if (l < kLabelFirstOrgan) continue;
        (f.truth.at<unsigned char>(v, u) == 0 ? wall : f.truth.at<unsigned char>(v, u) == 1 ? bladder : wall).insert(l);
      }
    EXPECT_GE(r.organs, 2);
    for (const int l : bladder) EXPECT_EQ(wall.count(l), 0u) << "label " << l << " in both organs";
  }
  std::printf("instrument IoU >= %.3f, shaft axis within %.3f deg over 12 rendered frames\n", worst_iou, worst_angle);
}

// A known tool (the commanded one, its pose from the arm) is no instrument to find: with the true
// shaft given as known, the rendered frames have no detection; with a capsule elsewhere in view,
// the shaft is found as before (same axis within 2 deg).
TEST(Segmentation, AKnownToolIsLeftOutOfTheFits) {
  std::mt19937 rng(test::Seed());
  const Segmenter seg;
  for (int k = 0; k < 6; ++k) {
    const test::SyntheticFrame f = test::RenderSyntheticFrame(rng);
    SCOPED_TRACE(::testing::Message() << "frame " << k);
    // From well behind the visible base (towards the trocar) to the tip.
    const Capsule shaft{{f.shaft_base - 0.05 * (f.shaft_tip - f.shaft_base).normalized(), f.shaft_tip}, f.shaft_radius};
    const Capsule elsewhere{{f.shaft_base + Vec3(0.0, 0.0, 0.5), f.shaft_tip + Vec3(0.0, 0.0, 0.5)}, f.shaft_radius};
    EXPECT_TRUE(seg.Segment(f.points_C, f.colour, std::span<const Capsule>(&shaft, 1)).instruments.empty());
    const SegmentationResult r = seg.Segment(f.points_C, f.colour, std::span<const Capsule>(&elsewhere, 1));
    ASSERT_EQ(r.instruments.size(), 1u);
    EXPECT_LE(AngleDeg(r.instruments[0].axis_dir_C, f.shaft_tip - f.shaft_base), 2.0);
  }
}

// The scene `a` with the shaft of `b` as well (rendered apart, the nearer surface kept per pixel;
// the second shaft's pixels are truth 3).
test::SyntheticFrame RenderTwoShafts(const test::SyntheticScene& a, const test::SyntheticScene& b, std::mt19937& rng) {
  test::SyntheticFrame f = test::RenderSyntheticScene(a, rng);
  const test::SyntheticFrame fb = test::RenderSyntheticScene(b, rng);
  for (int r = 0; r < f.truth.rows; ++r)
    for (int c = 0; c < f.truth.cols; ++c) {
      if (fb.truth.at<unsigned char>(r, c) != 2) continue;
      if (f.truth.at<unsigned char>(r, c) == 2 &&
          cv::norm(f.points_C.at<cv::Vec3f>(r, c)) <= cv::norm(fb.points_C.at<cv::Vec3f>(r, c)))
        continue;
      f.points_C.at<cv::Vec3f>(r, c) = fb.points_C.at<cv::Vec3f>(r, c);
      f.colour.at<cv::Vec3b>(r, c) = fb.colour.at<cv::Vec3b>(r, c);
      f.truth.at<unsigned char>(r, c) = 3;
    }
  return f;
}

// Whether both visible ends of `d` lie within `tol` of the surface of shaft `c`.
bool OnShaft(const Capsule& c, const InstrumentDetection& d, double tol) {
  return GapToShaft(c, d.base_C) <= tol && GapToShaft(c, d.tip_C) <= tol;
}
bool OnOneShaft(std::span<const Capsule> shafts, const InstrumentDetection& d, double tol) {
  return std::any_of(shafts.begin(), shafts.end(), [&](const Capsule& c) { return OnShaft(c, d, tol); });
}

// A second shaft (radius 2.5–4 mm) crossing the line of `a`'s shaft at `x`, at 15–40° to it on
// either side, its tip `tip_before_m` short of the line and its base 12 cm beyond.
test::SyntheticScene CrossingAt(const test::SyntheticScene& a, const Vec3& x, double tip_before_m, std::mt19937& rng) {
  std::uniform_real_distribution<double> U(0.0, 1.0);
  const Vec3 w = (a.shaft_tip - a.shaft_base).normalized();
  const Vec3 side = w.cross(Vec3(0.0, 0.0, 1.0)).normalized();
  const double ang = (15.0 + 25.0 * U(rng)) * M_PI / 180.0 * (U(rng) < 0.5 ? -1.0 : 1.0);
  const Vec3 v = (std::cos(ang) * w + std::sin(ang) * side).normalized();
  test::SyntheticScene b = a;
  b.shaft_radius = 0.0025 + 0.0015 * U(rng);
  b.shaft_tip = x - tip_before_m * v;
  b.shaft_base = x + 0.12 * v;
  return b;
}

// Two shafts in one frame: the second continues the first's line 2–3 cm beyond its tip, or crosses
// that line there at 15–40° (the commanded tool and another instrument seen in line: the bridge of
// the closed-loop scenes). Truth: every detection's visible ends lie on one of the two shafts (within
// its radius + 3 mm of its axis segment); the first shaft is found. Without the contiguity rule
// (max_inlier_gap_m unbounded) a fit spans both in some of the same frames, which the test asserts
// too, so that it shows the frames do test the rule.
TEST(Segmentation, AFitDoesNotBridgeTwoShaftsOnOneLine) {
  std::mt19937 rng(test::Seed() + 11);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  SegmentationParams unbounded;
  unbounded.max_inlier_gap_m = 1e9;
  const Segmenter seg, seg_unbounded(unbounded);
  const int n = 24;
  int bridged = 0, bridged_unbounded = 0, found = 0;
  for (int k = 0; k < n; ++k) {
    const test::SyntheticScene a = test::RandomSyntheticScene(rng);
    const Vec3 w = (a.shaft_tip - a.shaft_base).normalized();
    const Vec3 x = a.shaft_tip + (0.02 + 0.01 * U(rng)) * w;
    test::SyntheticScene b = a;
    if (k % 2 == 0) {  // in line
      b.shaft_tip = x;
      b.shaft_base = x + 0.12 * w;
    } else {  // crossing the line at x
      b = CrossingAt(a, x, 0.03, rng);
    }
    const test::SyntheticFrame f = RenderTwoShafts(a, b, rng);
    const Capsule shafts[2] = {{{a.shaft_base, a.shaft_tip}, a.shaft_radius}, {{b.shaft_base, b.shaft_tip}, b.shaft_radius}};
    const auto on_one_shaft = [&](const InstrumentDetection& d) { return OnOneShaft(shafts, d, 0.003); };
    const SegmentationResult r = seg.Segment(f.points_C, f.colour);
    const SegmentationResult ru = seg_unbounded.Segment(f.points_C, f.colour);
    SCOPED_TRACE(::testing::Message() << "frame " << k << (k % 2 == 0 ? " in line" : " crossing"));
    for (const InstrumentDetection& d : r.instruments) {
      EXPECT_TRUE(on_one_shaft(d)) << "base " << d.base_C.transpose() << " tip " << d.tip_C.transpose();
      bridged += !on_one_shaft(d);
    }
    for (const InstrumentDetection& d : ru.instruments) bridged_unbounded += !on_one_shaft(d);
    found += std::any_of(r.instruments.begin(), r.instruments.end(),
                         [&](const InstrumentDetection& d) { return OnShaft(shafts[0], d, 0.003); });
  }
  std::printf("two shafts on one line, %d frames: %d fits span both (%d without the contiguity rule); the first found in %d\n",
              n, bridged, bridged_unbounded, found);
  EXPECT_EQ(bridged, 0);
  EXPECT_GT(bridged_unbounded, 0);
  EXPECT_EQ(found, n);
}

// An instrument that crosses a known tool in the image (in front of it, 2 cm short of its tip, at
// 50–90°) is found with the tool given as known: the union of the two in the colour mask is a
// cross, not a band, and the blob filter drops it (as it did, in the closed loop, the commanded
// tool and an instrument crossing it near the lens), unless the known tool's pixels are left out
// of the blobs. Truth: a detection with both ends on the second shaft, in every frame; without the
// tool given as known, the counts of frames where neither or only one shaft is found are printed.
TEST(Segmentation, AnInstrumentCrossingAKnownToolIsFound) {
  std::mt19937 rng(test::Seed() + 13);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  const Segmenter seg;
  SegmentationParams fitting;
  fitting.fit_known_tools = true;
  const Segmenter seg_fitting(fitting);
  const int n = 16;
  int found = 0, found_unknown = 0, found_fitting = 0, tool_fitted = 0;
  for (int k = 0; k < n; ++k) {
    const test::SyntheticScene a = test::RandomSyntheticScene(rng);
    const Vec3 w = (a.shaft_tip - a.shaft_base).normalized();
    const Vec3 x = a.shaft_tip - 0.02 * w;
    const Vec3 ray = x.normalized();
    test::SyntheticScene b = a;
    b.shaft_radius = 0.0025 + 0.0015 * U(rng);
    const Vec3 side = ray.cross(w).normalized();  // across A in the image
    const double ang = (50.0 + 40.0 * U(rng)) * M_PI / 180.0;
    const Vec3 v = (std::cos(ang) * w + std::sin(ang) * side).normalized();
    const Vec3 centre = x - (a.shaft_radius + b.shaft_radius + 0.002) * ray;  // just in front of A
    b.shaft_tip = centre - 0.015 * v;
    b.shaft_base = centre + 0.12 * v;
    const test::SyntheticFrame f = RenderTwoShafts(a, b, rng);
    const Capsule known{{a.shaft_base, a.shaft_tip}, a.shaft_radius};
    const Capsule second{{b.shaft_base, b.shaft_tip}, b.shaft_radius};
    const auto on_second = [&](const InstrumentDetection& d) { return OnShaft(second, d, 0.003); };
    const SegmentationResult r = seg.Segment(f.points_C, f.colour, std::span<const Capsule>(&known, 1));
    const SegmentationResult ru = seg.Segment(f.points_C, f.colour);
    SCOPED_TRACE(::testing::Message() << "frame " << k);
    const bool hit = std::any_of(r.instruments.begin(), r.instruments.end(), on_second);
    EXPECT_TRUE(hit);
    found += hit;
    found_unknown += std::any_of(ru.instruments.begin(), ru.instruments.end(), on_second);
    // Nothing is found on the known tool.
    for (const InstrumentDetection& d : r.instruments)
      EXPECT_FALSE(GapToShaft(known, d.base_C) <= 0.0 && GapToShaft(known, d.tip_C) <= 0.0);
    // With fit_known_tools the blobs are judged the same way, and the tool is fitted as well.
    const SegmentationResult rf = seg_fitting.Segment(f.points_C, f.colour, std::span<const Capsule>(&known, 1));
    const bool hit_fitting = std::any_of(rf.instruments.begin(), rf.instruments.end(), on_second);
    const bool tool = std::any_of(rf.instruments.begin(), rf.instruments.end(),
                                  [&](const InstrumentDetection& d) { return OnShaft(known, d, 0.003); });
    EXPECT_TRUE(hit_fitting);
    EXPECT_TRUE(tool);
    found_fitting += hit_fitting;
    tool_fitted += tool;
  }
  std::printf("an instrument crossing a known tool: found in %d of %d frames (%d with the tool not given as known); with "
              "fit_known_tools found in %d, the tool fitted in %d\n",
              found, n, found_unknown, found_fitting, tool_fitted);
}

// An instrument mostly hidden behind a known tool in the image (parallel to it, just behind it and
// a little to one side, its tip 1–2 cm past the tool's): what shows of it is a sliver along the
// tool and a short stub past its tip. Left out with the tool's pixels, the sliver goes, and the
// stub alone is often too small a blob; judged with them, it is part of a band. The blobs are
// judged both ways. Truth: a detection with both ends on the hidden shaft, in at least a quarter
// of 16 seeded frames (5 measured; judged without the tool's pixels only, 1; the rest have too
// few points for a cylinder fit), and no detection off both shafts.
TEST(Segmentation, AnInstrumentMostlyHiddenBehindAKnownToolIsFound) {
  std::mt19937 rng(test::Seed() + 17);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  const Segmenter seg;
  const int n = 16;
  int found = 0, stub_passes = 0, found_unknown = 0;
  for (int k = 0; k < n; ++k) {
    const test::SyntheticScene a = test::RandomSyntheticScene(rng);
    const Vec3 w = (a.shaft_tip - a.shaft_base).normalized();
    const Vec3 ray = a.shaft_tip.normalized();
    const Vec3 side = ray.cross(w).normalized();
    test::SyntheticScene b = a;
    b.shaft_radius = 0.0025 + 0.0010 * U(rng);
    const Vec3 offset = (a.shaft_radius + b.shaft_radius + 0.001) * (ray - ray.dot(w) * w).normalized() +
                        (U(rng) < 0.5 ? 1.0 : -1.0) * 0.4 * a.shaft_radius * side;
    b.shaft_base = a.shaft_base + offset;
    b.shaft_tip = a.shaft_tip + offset + (0.010 + 0.010 * U(rng)) * w;
    const test::SyntheticFrame f = RenderTwoShafts(a, b, rng);
    const Capsule known{{a.shaft_base, a.shaft_tip}, a.shaft_radius};
    const Capsule hidden{{b.shaft_base, b.shaft_tip}, b.shaft_radius};
    const SegmentationResult r = seg.Segment(f.points_C, f.colour, std::span<const Capsule>(&known, 1));
    SCOPED_TRACE(::testing::Message() << "frame " << k);
    const auto on_hidden = [&](const InstrumentDetection& d) { return OnShaft(hidden, d, 0.003); };
    found += std::any_of(r.instruments.begin(), r.instruments.end(), on_hidden);
    for (const InstrumentDetection& d : r.instruments)
      EXPECT_TRUE(on_hidden(d) || OnShaft(known, d, 0.003)) << "base " << d.base_C.transpose() << " tip " << d.tip_C.transpose();
    const SegmentationResult ru = seg.Segment(f.points_C, f.colour);
    found_unknown += std::any_of(ru.instruments.begin(), ru.instruments.end(), on_hidden);
    // The stub's own blob: the hidden shaft's pixels outside the known tool's exclusion.
    cv::Mat stub(f.truth.size(), CV_8UC1, cv::Scalar(0));
    for (int v = 0; v < stub.rows; ++v)
      for (int u = 0; u < stub.cols; ++u) {
        if (f.truth.at<unsigned char>(v, u) != 3) continue;
        const cv::Vec3f q = f.points_C.at<cv::Vec3f>(v, u);
        if (GapToShaft(known, Vec3(q[0], q[1], q[2])) > 2.0 * SegmentationParams{}.label_margin_m) stub.at<unsigned char>(v, u) = 255;
      }
    stub_passes += cv::countNonZero(stub) >= SegmentationParams{}.min_blob_fraction * stub.total();
  }
  std::printf("an instrument mostly hidden behind a known tool: found in %d of %d frames (%d with the tool not given as "
              "known); its stub alone as large as a blob must be in %d\n", found, n, found_unknown, stub_passes);
  EXPECT_GE(found, n / 4);
}

// Fitted with the known tools (fit_known_tools), a fit is of a known tool or of another shaft,
// never both: an instrument whose jaws lie beside the known tool's tip (its shaft crossing the
// tool's line within 1 cm past the tip, at 15–40°, no gap between the two for the contiguity rule
// to split at). Truth: every detection's visible ends lie on one shaft (within its radius + 5 mm:
// the tool's fit may end where the two meet, 3–3.5 mm past its surface). The same frames with the
// tool not given as known (so the rule cannot apply) have fits spanning both, which the test
// counts and asserts, so that it shows the frames test the rule.
TEST(Segmentation, AFitWithTheKnownToolsIsOfOneShaft) {
  std::mt19937 rng(test::Seed() + 19);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  SegmentationParams fitting;
  fitting.fit_known_tools = true;
  const Segmenter seg(fitting);
  const int n = 24;
  int bridged = 0, bridged_unknown = 0;
  for (int k = 0; k < n; ++k) {
    const test::SyntheticScene a = test::RandomSyntheticScene(rng);
    const Vec3 w = (a.shaft_tip - a.shaft_base).normalized();
    const Vec3 x = a.shaft_tip + 0.01 * U(rng) * w;
    const test::SyntheticScene b = CrossingAt(a, x, 0.02, rng);
    const test::SyntheticFrame f = RenderTwoShafts(a, b, rng);
    const Capsule shafts[2] = {{{a.shaft_base, a.shaft_tip}, a.shaft_radius}, {{b.shaft_base, b.shaft_tip}, b.shaft_radius}};
    const auto on_one_shaft = [&](const InstrumentDetection& d) { return OnOneShaft(shafts, d, 0.005); };
    const SegmentationResult r = seg.Segment(f.points_C, f.colour, std::span<const Capsule>(&shafts[0], 1));
    const SegmentationResult ru = seg.Segment(f.points_C, f.colour);
    SCOPED_TRACE(::testing::Message() << "frame " << k);
    for (const InstrumentDetection& d : r.instruments) {
      EXPECT_TRUE(on_one_shaft(d)) << "base " << d.base_C.transpose() << " tip " << d.tip_C.transpose();
      bridged += !on_one_shaft(d);
    }
    for (const InstrumentDetection& d : ru.instruments) bridged_unknown += !on_one_shaft(d);
  }
  std::printf("a fit with the known tools, %d frames: %d span a known tool and another shaft (%d with the tool not given as "
              "known)\n", n, bridged, bridged_unknown);
  EXPECT_EQ(bridged, 0);
  EXPECT_GT(bridged_unknown, 0);
}

TEST(Segmentation, NoInstrumentOnTissueOnly) {
  std::mt19937 rng(test::Seed() + 1);
  test::SyntheticFrame f = test::RenderSyntheticFrame(rng);
  // Replace the tool's pixels by the wall behind: a frame of tissue only.
  for (int v = 0; v < f.truth.rows; ++v)
    for (int u = 0; u < f.truth.cols; ++u)
      if (f.truth.at<unsigned char>(v, u) == 2) f.points_C.at<cv::Vec3f>(v, u) = cv::Vec3f::all(NAN);
  const SegmentationResult r = Segmenter().Segment(f.points_C, f.colour);
  EXPECT_TRUE(r.instruments.empty());
}

TEST(Segmentation, FewerCandidatesThanAnInstrumentNeedsIsNoInstrument) {
  // Depth only on a few of the tool's pixels (its mask is still there, from colour): fewer
  // candidate points than min_instrument_points, so no normals are computed and none may be read
  // (it read past an empty normal cloud: SIGSEGV in a live loop whose tool left the view).
  for (const int keep : {20, 40, 59}) {
    std::mt19937 rng(test::Seed() + 7);
    test::SyntheticFrame f = test::RenderSyntheticFrame(rng);
    int kept = 0;
    for (int v = 0; v < f.truth.rows; ++v)
      for (int u = 0; u < f.truth.cols; ++u) {
        const bool tool = f.truth.at<unsigned char>(v, u) == 2;
        if (!tool || kept >= keep) f.points_C.at<cv::Vec3f>(v, u) = cv::Vec3f::all(NAN);
        if (tool && kept < keep) ++kept;
      }
    ASSERT_EQ(kept, keep);
    ASSERT_LT(keep, SegmentationParams{}.min_instrument_points);
    const SegmentationResult r = Segmenter().Segment(f.points_C, f.colour);
    EXPECT_TRUE(r.instruments.empty()) << keep;
  }
}

TEST(RcmEstimate, RecoversTheTrocarFromNoisyAxesAndRejectsParallelLines) {
  std::mt19937 rng(test::Seed());
  std::normal_distribution<double> n(0.0, 1.0);
  for (int trial = 0; trial < 200; ++trial) {
    const Vec3 rcm(0.05 * n(rng), 0.05 * n(rng), 0.05 * n(rng));
    std::vector<Vec3> pts, dirs;
    for (int i = 0; i < 10; ++i) {
      // Axes through the trocar within a 40° cone, seen with 0.3 mm / 0.2° errors.
      const Vec3 d = (Vec3(0, 0, 1) + 0.35 * Vec3(n(rng), n(rng), 0)).normalized();
      const Vec3 noisy_d = (d + 0.0035 * Vec3(n(rng), n(rng), n(rng))).normalized();
      pts.push_back(rcm + 0.08 * d + 0.0003 * Vec3(n(rng), n(rng), n(rng)));
      dirs.push_back(noisy_d);
    }
    const RcmEstimate e = EstimateRcm(pts, dirs);
    ASSERT_TRUE(e.valid);
    EXPECT_LT((e.point - rcm).norm(), 0.003) << trial;  // ~3σ of the propagated axis errors
    EXPECT_LT(e.rms_distance_m, 0.002);
  }
  EXPECT_FALSE(EstimateRcm({Vec3(0, 0, 0), Vec3(1, 0, 0)}, {Vec3(0, 0, 1), Vec3(0, 0, 2)}).valid);
  EXPECT_FALSE(EstimateRcm({Vec3(0, 0, 0)}, {Vec3(0, 0, 1)}).valid);
  // Two exact lines crossing at (1, 2, 3).
  const RcmEstimate x = EstimateRcm({Vec3(1, 2, 0), Vec3(0, 2, 3)}, {Vec3(0, 0, 1), Vec3(1, 0, 0)});
  ASSERT_TRUE(x.valid);
  EXPECT_LT((x.point - Vec3(1, 2, 3)).norm(), 1e-12);
}

TEST(RcmTracker, FindsTheTrocarOfAShaftPivotingAcrossRenderedFrames) {
  // One instrument pivots about a fixed trocar 12 cm from its tip (outside the view), its tip
  // sweeping a ±1.5 cm loop in 20 frames (4.7 mm per frame, within the tracker's 1 cm gate);
  // every frame is rendered, segmented, and its axis handed to the tracker.
  std::mt19937 rng(test::Seed() + 7);
  test::SyntheticScene sc = test::RandomSyntheticScene(rng);
  const Vec3 trocar = sc.shaft_base;
  const Vec3 tip0 = sc.shaft_tip;
  RcmTracker tracker;
  const Segmenter seg;
  for (int k = 0; k < 20; ++k) {
    const double a = 2.0 * M_PI * k / 20.0;
    sc.shaft_tip = tip0 + 0.015 * Vec3(std::cos(a), std::sin(a), 0.3 * std::sin(2 * a));
    sc.shaft_base = trocar;
    const test::SyntheticFrame f = test::RenderSyntheticScene(sc, rng);
    SegmentationResult r = seg.Segment(f.points_C, f.colour);
    ASSERT_EQ(r.instruments.size(), 1u) << "frame " << k;
    const std::vector<int> ids = tracker.Add(&r.instruments);
    EXPECT_EQ(ids[0], 0) << "the shaft must stay one track";
  }
  ASSERT_EQ(tracker.tracks().size(), 1u);
  const RcmEstimate& e = tracker.tracks()[0].rcm;
  ASSERT_TRUE(e.valid);
  std::printf("RCM from 20 rendered frames: error %.2f mm, rms line distance %.2f mm\n",
              1e3 * (e.point - trocar).norm(), 1e3 * e.rms_distance_m);
  // Axis errors of ~0.2° over a 12 cm lever with a ±7° sweep: a few millimetres at worst.
  EXPECT_LT((e.point - trocar).norm(), 0.005);
}

// A sighting whose base and tip the segmenter swapped (both visible ends inside the image) joins
// its shaft's track and is turned round to it; two shafts through different trocars stay two
// tracks whichever way they are seen. Analytic detections of shafts pivoting about their trocars,
// 200 seeded sequences of 20 frames, each frame after the first swapped with probability 0.3.
TEST(RcmTracker, ASightingSeenTheWrongWayRoundJoinsItsTrackAndIsTurnedRound) {
  std::mt19937 rng(test::Seed() + 29);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  int sequences_with_a_swap = 0, swapped_frames = 0;
  for (int n = 0; n < 200; ++n) {
    // Two trocars 8–16 cm apart, 10–14 cm above the scene; each shaft's tip wanders round its own
    // point of the scene (3 cm apart or more) by up to 4 mm per frame.
    const Vec3 trocar[2] = {Vec3(-0.06 + 0.02 * U(rng), 0.01 * U(rng), -0.02), Vec3(0.06 + 0.02 * U(rng), 0.01 * U(rng), -0.02)};
    Vec3 tip[2] = {Vec3(-0.015 + 0.005 * U(rng), 0.01 * U(rng), 0.10 + 0.02 * U(rng)),
                   Vec3(0.015 + 0.005 * U(rng), 0.01 * U(rng), 0.10 + 0.02 * U(rng))};
    RcmTracker tracker;
    bool swapped_any = false;
    for (int k = 0; k < 20; ++k) {
      std::vector<InstrumentDetection> ds(2);
      bool swapped[2] = {false, false};
      for (int i = 0; i < 2; ++i) {
        tip[i] += 0.0023 * Vec3(U(rng), U(rng), U(rng));
        const Vec3 dir = (tip[i] - trocar[i]).normalized();
        InstrumentDetection& d = ds[i];
        d.tip_C = tip[i];
        d.base_C = tip[i] - (0.03 + 0.02 * (U(rng) + 1.0)) * dir;  // 3–7 cm of shaft in view
        d.axis_dir_C = dir;
        d.axis_point_C = d.base_C;
        d.end_C = d.tip_C + 0.01 * dir;
        d.radius_m = 0.004;
        swapped[i] = k > 0 && U(rng) < -0.4;  // probability 0.3
        if (swapped[i]) TurnRound(&d);
        swapped_any |= swapped[i];
        swapped_frames += swapped[i];
      }
      const std::vector<int> ids = tracker.Add(&ds);
      ASSERT_EQ(ids.size(), 2u);
      for (int i = 0; i < 2; ++i) {
        EXPECT_EQ(ids[i], i) << "sequence " << n << " frame " << k << (swapped[i] ? " (seen the wrong way round)" : "");
        // Turned round to its track: pointing away from its trocar, the true tip its tip again.
        EXPECT_GT(ds[i].axis_dir_C.dot(tip[i] - trocar[i]), 0.0) << "sequence " << n << " frame " << k;
        EXPECT_LT((ds[i].tip_C - tip[i]).norm(), 1e-12) << "sequence " << n << " frame " << k;
      }
    }
    sequences_with_a_swap += swapped_any;
    ASSERT_EQ(tracker.tracks().size(), 2u) << "sequence " << n;
    for (int i = 0; i < 2; ++i) {
      ASSERT_TRUE(tracker.tracks()[i].rcm.valid) << "sequence " << n;
      EXPECT_LT((tracker.tracks()[i].rcm.point - trocar[i]).norm(), 1e-6) << "sequence " << n;  // exact lines
    }
  }
  EXPECT_GE(sequences_with_a_swap, 190);
  std::printf("shafts seen the wrong way round: %d frames in %d of 200 sequences, every one joined its track\n",
              swapped_frames, sequences_with_a_swap);
}

TEST(PclCloud, IsOrganisedAndCarriesPointsAndColour) {
  std::mt19937 rng(test::Seed());
  const test::SyntheticFrame f = test::RenderSyntheticFrame(rng);
  pcl::PointCloud<pcl::PointXYZRGB> cloud;
  ToPclCloud(f.points_C, f.colour, &cloud);
  ASSERT_TRUE(cloud.isOrganized());
  EXPECT_EQ(cloud.width, 640u);
  EXPECT_EQ(cloud.height, 512u);
  const cv::Vec3f p = f.points_C.at<cv::Vec3f>(100, 200);
  const cv::Vec3b c = f.colour.at<cv::Vec3b>(100, 200);
  EXPECT_EQ(cloud.at(200, 100).x, p[0]);
  EXPECT_EQ(cloud.at(200, 100).z, p[2]);
  EXPECT_EQ(cloud.at(200, 100).r, c[2]);
  EXPECT_EQ(cloud.at(200, 100).b, c[0]);
}

TEST(Segmentation, BadInputIsAnInputError) {
  EXPECT_THROW((void)Segmenter().Segment(cv::Mat(4, 4, CV_32FC3), cv::Mat(4, 5, CV_8UC3)), ConfigError);
  SegmentationParams p;
  p.max_radius_m = p.min_radius_m;
  EXPECT_THROW(Segmenter{p}, ConfigError);
  for (const double gap : {0.0, -0.01, std::nan("")}) {
    SegmentationParams q;
    q.max_inlier_gap_m = gap;
    EXPECT_THROW(Segmenter{q}, ConfigError) << gap;
  }
}

}  // namespace
}  // namespace trocar::perception
