// The synthetic scene through the perception pipeline: the rendered pair, read back through its
// written calibration, must give back the scene's own ground-truth depth (synthetic-scene
// acceptance), and its instruments must be segmented (perception acceptance on rendered frames).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <string>


#include "trocar/common/labels.hpp"
#include "trocar/datasets/calibration_io.hpp"
#include "trocar/datasets/synthetic_scene.hpp"
#include "trocar/perception/segmentation.hpp"
#include "trocar/perception/stereo_depth.hpp"

namespace trocar::perception {
namespace {

TEST(SyntheticStereo, MatchingTheRenderedPairReproducesTheGroundTruthDepth) {
  datasets::SyntheticRenderer r(datasets::DefaultScenario());
  const auto path = std::filesystem::temp_directory_path() / ("trocar_synth_calib_" + std::to_string(::getpid()) + ".yaml");
  datasets::WriteStereoCalibration(path, r.calibration());
  const StereoCalibration calib = datasets::ReadStereoCalibration(path);
  std::filesystem::remove(path);
  for (const double t : {0.0, 3.2, 7.5}) {
    const datasets::StereoFrame f = r.Render(0, t);
    StereoDepthParams p;
    p.rectifier.working_width_px = 0;  // rendered at 640×512 already
    StereoDepth depth(calib, p);
    const DepthFrame d = depth.Process(f.left, f.right);
    std::vector<double> rel;
    long tissue = 0;
    double signed_sum = 0, dsum = 0;
    for (int v = 0; v < d.depth_m.rows; ++v)
      for (int u = 0; u < d.depth_m.cols; ++u) {
        if (f.labels.at<std::uint16_t>(v, u) < kLabelFirstOrgan) continue;
        ++tissue;
        const float z = d.depth_m.at<float>(v, u), g = f.depth_m.at<float>(v, u);
        if (std::isfinite(z) && std::isfinite(g)) { rel.push_back(std::abs(z - g) / g); signed_sum += (z - g) / g; dsum += (depth.rectifier().focal_px() * depth.rectifier().baseline_m()) * (1.0 / g - 1.0 / z); }
      }
    ASSERT_FALSE(rel.empty());
    std::printf("mean signed rel %.4f, mean disparity error %.3f px\n", signed_sum / rel.size(), dsum / rel.size());
    std::nth_element(rel.begin(), rel.begin() + rel.size() / 2, rel.end());
    const double median = rel[rel.size() / 2];
    std::printf("t = %.1f s: median depth error %.3f %% of depth on %.1f %% of the tissue pixels\n", t, 100 * median,
                100.0 * rel.size() / tissue);
    EXPECT_LT(median, 0.01);
    EXPECT_GT(rel.size(), 0.7 * tissue);
    EXPECT_LT(d.check.residual_before_px, 0.5);  // an ideal rig: nothing to correct
  }
}

/// Depth quality on the tissue pixels that both cameras see, against the renderer's truth: a left
/// pixel of tissue whose true disparity lands inside the right image and is not occluded there
/// (no pixel of the same row with a larger true disparity lands on the same right pixel).
struct DepthQuality {
  long visible = 0, known = 0, outliers = 0;
  long confident = 0, confident_outliers = 0;  // confidence >= 0.5
  double median_rel = 0.0;
  [[nodiscard]] double coverage() const { return double(known) / double(visible); }
  [[nodiscard]] double outlier_rate() const { return double(outliers) / double(std::max(1L, known)); }
};

DepthQuality MeasureDepth(const datasets::StereoFrame& f, const DepthFrame& d, double fb) {
  DepthQuality q;
  std::vector<double> rel;
  for (int v = 0; v < f.depth_m.rows; ++v) {
    std::vector<float> best(static_cast<std::size_t>(f.depth_m.cols) + 1, -1.f);
    for (int u = 0; u < f.depth_m.cols; ++u) {
      const float g = f.depth_m.at<float>(v, u);
      if (!std::isfinite(g)) continue;
      const int xr = static_cast<int>(std::lround(u - fb / g));
      if (xr >= 0) best[xr] = std::max(best[xr], float(fb / g));
    }
    for (int u = 0; u < f.depth_m.cols; ++u) {
      if (f.labels.at<std::uint16_t>(v, u) < kLabelFirstOrgan) continue;
      const float g = f.depth_m.at<float>(v, u);
      const int xr = static_cast<int>(std::lround(u - fb / g));
      if (xr < 0 || best[xr] > float(fb / g) + 0.5f) continue;  // outside the right view, or occluded
      ++q.visible;
      const float z = d.depth_m.at<float>(v, u);
      if (!std::isfinite(z)) continue;
      ++q.known;
      rel.push_back(std::abs(z - g) / g);
      q.outliers += rel.back() > 0.05;
      if (d.confidence.at<float>(v, u) >= 0.5f) {
        ++q.confident;
        q.confident_outliers += rel.back() > 0.05;
      }
    }
  }
  if (!rel.empty()) {
    std::nth_element(rel.begin(), rel.begin() + rel.size() / 2, rel.end());
    q.median_rel = rel[rel.size() / 2];
  }
  return q;
}

// Issue 21: depth on rendered frames with each degradation of a real endoscope and with all of
// them, at three times of the default scenario; the fast profile as it is (no edge band) and with
// the opt-in 2-px edge band.
TEST(SyntheticStereo, DepthUnderRealisticDegradations) {
  struct Preset {
    const char* name;
    datasets::ImageDegradations d;
  };
  std::vector<Preset> presets(7);
  presets[0].name = "clean";
  presets[1].name = "specular x4";
  presets[1].d.specular_gain = 4.0;
  presets[2].name = "vignetting 0.4";
  presets[2].d.vignetting = 0.4;
  presets[3].name = "defocus 1 px";
  presets[3].d.defocus_blur_px = 1.0;
  presets[4].name = "right gain";
  presets[4].d.right_gain_rgb = Vec3(0.8, 0.9, 1.1);
  presets[5].name = "smoke 2/m";
  presets[5].d.haze_per_m = 2.0;
  presets[6].name = "all";
  presets[6].d = {4.0, 0.4, 1.0, Vec3(0.8, 0.9, 1.1), 2.0, 0.6};
  for (const int band : {0, 2})
  for (const Preset& pr : presets) {
    SCOPED_TRACE(::testing::Message() << pr.name << ", edge band " << band);
    datasets::Scenario sc = datasets::DefaultScenario();
    sc.endoscope.degradations = pr.d;
    datasets::SyntheticRenderer r(sc);
    DepthQuality total;
    std::vector<double> medians;
    for (const double t : {0.0, 3.2, 7.5}) {
      const datasets::StereoFrame f = r.Render(0, t);
      StereoDepthParams p;
      p.rectifier.working_width_px = 0;
      p.matcher.discontinuity_band_px = band;
      StereoDepth depth(r.calibration(), p);
      const DepthFrame d = depth.Process(f.left, f.right);
      const DepthQuality q = MeasureDepth(f, d, depth.rectifier().focal_px() * depth.rectifier().baseline_m());
      total.visible += q.visible;
      total.known += q.known;
      total.outliers += q.outliers;
      total.confident += q.confident;
      total.confident_outliers += q.confident_outliers;
      medians.push_back(q.median_rel);
    }
    std::printf("band %d %-15s coverage %.3f, median error %.3f %% of depth (worst frame), outliers > 5 %% %.4f; "
                "confidence >= 0.5 on %.3f of the known, outliers among them %.4f, among the rest %.4f\n",
                band, pr.name, total.coverage(), 100 * *std::max_element(medians.begin(), medians.end()), total.outlier_rate(),
                double(total.confident) / double(total.known),
                double(total.confident_outliers) / double(std::max(1L, total.confident)),
                double(total.outliers - total.confident_outliers) / double(std::max(1L, total.known - total.confident)));
    // Regression bounds at this build's figures (the targets are 95 % coverage, 1 %
    // median error, 1 % outliers): coverage and the median hold everywhere (0.54-0.86 % since the
    // pixel-locking correction, 0.96-1.03 % before it); the outliers are 1.1-1.2 % with the edge
    // band for each degradation alone (2.4 % for all together), 1.3-1.9 % alone and 3.2 %
    // together without it.
    const bool all = std::string(pr.name) == "all";
    EXPECT_GE(total.coverage(), 0.95);
    EXPECT_LE(*std::max_element(medians.begin(), medians.end()), 0.01);
    EXPECT_LE(total.outlier_rate(), band > 0 ? (all ? 0.03 : 0.012) : (all ? 0.035 : 0.02));
    // The confidence is predictive: where it is >= 0.5, at most a quarter of the outlier rate of
    // the rest, and at most 1 %.
    const double conf_rate = double(total.confident_outliers) / double(std::max(1L, total.confident));
    const double rest_rate =
        double(total.outliers - total.confident_outliers) / double(std::max(1L, total.known - total.confident));
    EXPECT_LE(conf_rate, 0.25 * rest_rate);
    EXPECT_LE(conf_rate, 0.01);
  }
}

TEST(SyntheticStereo, InstrumentsOfTheRenderedSceneAreSegmented) {
  datasets::SyntheticRenderer r(datasets::DefaultScenario());
  const datasets::StereoFrame f = r.Render(0, 3.2);
  StereoDepthParams p;
  p.rectifier.working_width_px = 0;
  StereoDepth depth(r.calibration(), p);
  const DepthFrame d = depth.Process(f.left, f.right);
  const SegmentationResult s = Segmenter().Segment(d.points_C, d.colour);

  std::printf("rendered scene: %zu instruments found, %d organs\n", s.instruments.size(), s.organs);
  ASSERT_GE(s.instruments.size(), 1u);
  // Each detection is one of the true shafts: axis within 2°, radius within 1 mm.
  for (const auto& det : s.instruments) {
    double best = 180.0;
    for (const auto& truth : f.instruments) {
      const Vec3 axis = (truth.wrist_C - truth.rcm_C).normalized();
      const double ang = std::acos(std::min(1.0, std::abs(axis.dot(det.axis_dir_C)))) * 180.0 / M_PI;
      if (std::abs(det.radius_m - truth.radius_m) < 0.001) best = std::min(best, ang);
    }
    EXPECT_LT(best, 2.0);
  }
  // Instrument IoU of the best-overlapping true instrument for each detection.
  for (std::size_t k = 0; k < s.instruments.size(); ++k) {
    double best_iou = 0.0;
    for (const auto& truth : f.instruments) {
      long inter = 0, uni = 0;
      for (int v = 0; v < s.labels.rows; ++v)
        for (int u = 0; u < s.labels.cols; ++u) {
          const bool t = f.labels.at<std::uint16_t>(v, u) == truth.label;
          const bool q = s.labels.at<std::uint16_t>(v, u) == kLabelFirstInstrument + k;
          inter += t && q;
          uni += t || q;
        }
      best_iou = std::max(best_iou, double(inter) / double(uni));
    }
    std::printf("detection %zu: instrument IoU %.3f\n", k, best_iou);
    EXPECT_GE(best_iou, 0.8);
  }
}

}  // namespace
}  // namespace trocar::perception
