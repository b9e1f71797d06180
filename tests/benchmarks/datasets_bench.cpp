// The synthetic scene: one 640×512 stereo pair of the default scenario with its ground truth
// (deform the tissue, place the instruments, refit the BVH, cast and shade both views, 2 threads).
#include <benchmark/benchmark.h>
#include <opencv2/core/utility.hpp>

#include "trocar/datasets/synthetic_scene.hpp"

namespace {

using namespace trocar::datasets;

void BM_Render_StereoPairWithGroundTruth_640(benchmark::State& state) {
  SyntheticRenderer r(DefaultScenario());
  double t = 0.0;
  for (auto _ : state) {
    const StereoFrame f = r.Render(0, t);
    benchmark::DoNotOptimize(f.left.data);
    t += 0.05;
  }
}
BENCHMARK(BM_Render_StereoPairWithGroundTruth_640)->Unit(benchmark::kMillisecond)->MinTime(1.0);

// The same on one thread: the work per frame, less exposed to the other core's load.
void BM_Render_StereoPairWithGroundTruth_640_1Thread(benchmark::State& state) {
  const int threads = cv::getNumThreads();
  cv::setNumThreads(1);
  BM_Render_StereoPairWithGroundTruth_640(state);
  cv::setNumThreads(threads);
}
BENCHMARK(BM_Render_StereoPairWithGroundTruth_640_1Thread)->Unit(benchmark::kMillisecond)->MinTime(1.0);

}  // namespace

BENCHMARK_MAIN();
