// Perception speed and accuracy, baselines in the same run:
//  - the stereo depth pipeline on the SCARED pair (1280×1024 matched at 640×512: resize, rectify,
//    self-check amortised over its 30-frame period, disparity, depth, organised cloud) and at full
//    resolution; plain OpenCV StereoSGBM (documented defaults, same search range) on the same
//    rectified 640×512 pair;
//  - Middlebury Aloe accuracy (label: bad-pixel rate > 2 px with unknown counted as bad, MAE) for
//    our two profiles and OpenCV's defaults;
//  - segmentation of a rendered 640×512 frame (tests/lib/synthetic_frame.hpp);
//  - the background self-check (StereoDepth::RunSelfCheck: match, refine the extrinsics, rebuild
//    the rectification, measure again) on the SCARED pair with R off by 2° about (1, 1, 1), against
//    the image-space correction alone on the same pair in the same run.
#include <benchmark/benchmark.h>

#include <opencv2/imgcodecs.hpp>

#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include <cstdio>
#include <cstring>
#include <filesystem>
#include <random>

#include "scared_pair.hpp"
#include "stereo_metrics.hpp"
#include "synthetic_frame.hpp"
#include "trocar/datasets/calibration_io.hpp"
#include "trocar/datasets/frame_io.hpp"
#include "trocar/perception/pcl_cloud.hpp"
#include "trocar/perception/segmentation.hpp"
#include "trocar/perception/stereo_depth.hpp"

namespace {

namespace fs = std::filesystem;
using namespace trocar;
using namespace trocar::perception;

const fs::path kData(TROCAR_SHARED_DATA);

using Scared = test::ScaredPair;
const Scared& ScaredPair() { return test::Scared(); }

void RunDepth(benchmark::State& state, int working_width, const StereoMatcherParams& matcher) {
  const Scared& s = ScaredPair();
  StereoDepthParams p;
  p.rectifier.working_width_px = working_width;
  p.matcher = matcher;
  StereoDepth depth(s.calib, p);
  pcl::PointCloud<pcl::PointXYZRGB> cloud;
  for (auto _ : state) {
    const DepthFrame f = depth.Process(s.left, s.right);
    ToPclCloud(f.points_C, f.colour, &cloud);
    benchmark::DoNotOptimize(cloud.points.data());
  }
}

void BM_Depth_Scared_640_Fast(benchmark::State& state) { RunDepth(state, 640, {}); }
// The same without the pixel-locking correction (StereoMatcherParams::equalize_subpixel): its cost.
void BM_Depth_Scared_640_Fast_NoSubpixelCorrection(benchmark::State& state) {
  StereoMatcherParams p;
  p.equalize_subpixel = false;
  RunDepth(state, 640, p);
}
void BM_Depth_Scared_640_Accurate(benchmark::State& state) { RunDepth(state, 640, StereoMatcherParams::Accurate()); }
void BM_Depth_Scared_1280_Fast(benchmark::State& state) { RunDepth(state, 0, {}); }

void BM_OpenCvSgbmDefaults_Scared_640(benchmark::State& state) {
  const Scared& s = ScaredPair();
  StereoDepth depth(s.calib);
  cv::Mat lr, rr;
  depth.rectifier().Rectify(s.left, s.right, &lr, &rr);
  const int d0 = int(depth.min_disparity_px()), n = int(depth.max_disparity_px()) - d0 + 1;
  for (auto _ : state) benchmark::DoNotOptimize(OpenCvDefaultSgbm(lr, rr, d0, n).data);
}

void RunSelfCheck(benchmark::State& state, bool refine) {
  const Scared& s = ScaredPair();
  StereoCalibration bad = s.calib;
  bad.R_right_left = Eigen::AngleAxisd(2.0 * M_PI / 180.0, Vec3(1, 1, 1).normalized()).toRotationMatrix() * bad.R_right_left;
  StereoDepthParams p;
  p.check_every_n_frames = 0;  // the loops' setting: the check runs in its own thread
  p.refine_extrinsics = refine;
  StereoDepth depth(bad, p);
  (void)depth.Process(s.left, s.right);
  const SelfCheckJob job = depth.MakeSelfCheckJob();
  for (auto _ : state) {
    const SelfCheckResult r = StereoDepth::RunSelfCheck(job);
    benchmark::DoNotOptimize(r.report.residual_after_px);
  }
}
void BM_SelfCheck_Scared_R2degXYZ_Refine(benchmark::State& state) { RunSelfCheck(state, true); }
void BM_SelfCheck_Scared_R2degXYZ_ImageSpaceOnly(benchmark::State& state) { RunSelfCheck(state, false); }

void BM_Aloe(benchmark::State& state, int which) {
  const fs::path a = kData / "middlebury_aloe";
  const cv::Mat l = cv::imread((a / "aloeL.jpg").string()), r = cv::imread((a / "aloeR.jpg").string());
  const cv::Mat gt = cv::imread((a / "aloeGT.png").string(), cv::IMREAD_UNCHANGED);
  cv::Mat d;
  for (auto _ : state) {
    d = which == 0 ? OpenCvDefaultSgbm(l, r, kAloeMinDisparity, kAloeNumDisparities)
                   : StereoMatcher(AloeParams(which == 1 ? StereoMatcherParams{} : StereoMatcherParams::Accurate()))
                         .Compute(l, r);
    benchmark::DoNotOptimize(d.data);
  }
  const DisparityScore sc = ScoreDisparity(d, gt);
  char label[160];
  std::snprintf(label, sizeof label, "bad2=%.3f bad2_known=%.3f mae_px=%.2f density=%.3f", sc.bad2, sc.bad2_known,
                sc.mae_px, sc.density);
  state.SetLabel(label);
}
void BM_Aloe_OpenCvDefaults(benchmark::State& state) { BM_Aloe(state, 0); }
void BM_Aloe_TrocarFast(benchmark::State& state) { BM_Aloe(state, 1); }
void BM_Aloe_TrocarAccurate(benchmark::State& state) { BM_Aloe(state, 2); }

void BM_Segment_Rendered_640(benchmark::State& state) {
  std::mt19937 rng(20261213u);
  const test::SyntheticFrame f = test::RenderSyntheticFrame(rng);
  const Segmenter seg;
  for (auto _ : state) benchmark::DoNotOptimize(seg.Segment(f.points_C, f.colour).labels.data);
}

void BM_Segment_Scared_640(benchmark::State& state) {
  const Scared& s = ScaredPair();
  StereoDepth depth(s.calib);
  const DepthFrame f = depth.Process(s.left, s.right);
  const Segmenter seg;
  for (auto _ : state) benchmark::DoNotOptimize(seg.Segment(f.points_C, f.colour).labels.data);
}

BENCHMARK(BM_Depth_Scared_640_Fast)->Unit(benchmark::kMillisecond)->MinTime(1.0);
BENCHMARK(BM_Depth_Scared_640_Fast_NoSubpixelCorrection)->Unit(benchmark::kMillisecond)->MinTime(1.0);
BENCHMARK(BM_Depth_Scared_640_Accurate)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Depth_Scared_1280_Fast)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_OpenCvSgbmDefaults_Scared_640)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Aloe_OpenCvDefaults)->Unit(benchmark::kMillisecond)->Iterations(1);
BENCHMARK(BM_Aloe_TrocarFast)->Unit(benchmark::kMillisecond)->Iterations(1);
BENCHMARK(BM_Aloe_TrocarAccurate)->Unit(benchmark::kMillisecond)->Iterations(1);
BENCHMARK(BM_Segment_Rendered_640)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Segment_Scared_640)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_SelfCheck_Scared_R2degXYZ_Refine)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_SelfCheck_Scared_R2degXYZ_ImageSpaceOnly)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
