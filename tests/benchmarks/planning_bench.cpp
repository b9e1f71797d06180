// One DS modulation step (paper §III) with 1 and 5 obstacles, the barrier on, and as a baseline in
// the same run the five capsule distances alone through FCL. Scenes are seeded; every obstacle is
// within the modulation's reach (Γ in [1.05, 4]) so no early exit hides the cost.
#include <benchmark/benchmark.h>

#include <random>
#include <vector>

#include "fcl_oracle.hpp"
#include "trocar/planning/ds_modulation.hpp"

namespace {

using trocar::Vec3;
using trocar::planning::DsObstacle;

struct Scene {
  trocar::planning::DsInput input;
  std::vector<DsObstacle> obstacles;
  std::vector<trocar::test::FclCapsule> fcl;
  trocar::test::FclCapsule tool;
};

std::vector<Scene> MakeScenes(int n_obstacles) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const trocar::planning::DsParams p;
  std::vector<Scene> scenes(256);
  for (Scene& s : scenes) {
    s.input.rcm = Vec3::Zero();
    s.input.tip = Vec3(0.02 * u(rng), 0.02 * u(rng), 0.1);
    s.input.desired_tip_velocity = Vec3(0.03 * u(rng), 0.03 * u(rng), 0.01 * u(rng));
    const Vec3 axis = s.input.tip.normalized();
    for (int k = 0; k < n_obstacles; ++k) {
      DsObstacle o;
      const double r_o = 0.002 + 0.002 * std::abs(u(rng));
      const double r = p.tool_radius_m + r_o + p.safety_margin_m;
      const Vec3 on_rod = (0.05 + 0.05 * std::abs(u(rng))) * axis;
      const Vec3 side = axis.cross(Vec3(u(rng), u(rng), u(rng))).normalized();
      const Vec3 c = on_rod + r * (1.03 + std::abs(u(rng))) * side;
      const Vec3 dir = side.cross(axis).normalized();
      o.capsule = {{c - 0.02 * dir, c + 0.02 * dir}, r_o};
      o.velocity_a = o.velocity_b = 0.02 * Vec3(u(rng), u(rng), u(rng));
      s.obstacles.push_back(o);
      s.fcl.push_back(trocar::test::ToFcl(o.capsule));
    }
    s.input.obstacles = s.obstacles;
    s.tool = trocar::test::ToFcl({{s.input.rcm, s.input.tip}, p.tool_radius_m});
  }
  return scenes;
}

void BM_DsStep(benchmark::State& state) {
  const auto scenes = MakeScenes(static_cast<int>(state.range(0)));
  const trocar::planning::DsModulator ds{trocar::planning::DsParams{}};
  auto out = ds.MakeOutput();
  std::size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(ds.Update(scenes[i].input, &out));
    benchmark::DoNotOptimize(out.tip_velocity);
    i = (i + 1) & 255;
  }
}
BENCHMARK(BM_DsStep)->Arg(1)->Arg(5);

void BM_Fcl_CapsuleDistances(benchmark::State& state) {
  const auto scenes = MakeScenes(static_cast<int>(state.range(0)));
  std::size_t i = 0;
  for (auto _ : state) {
    double sum = 0.0;
    for (const auto& f : scenes[i].fcl) sum += trocar::test::FclCapsuleDistance(scenes[i].tool, f);
    benchmark::DoNotOptimize(sum);
    i = (i + 1) & 255;
  }
}
BENCHMARK(BM_Fcl_CapsuleDistances)->Arg(5);

}  // namespace

BENCHMARK_MAIN();
