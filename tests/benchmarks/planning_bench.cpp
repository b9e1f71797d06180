// One DS modulation step (paper §III) with 1 and 5 obstacles, the barrier on, and as a baseline in
// the same run the five capsule distances alone through FCL. Scenes are seeded; every obstacle is
// within the modulation's reach (Γ in [1.05, 4]) so no early exit hides the cost.
#include <benchmark/benchmark.h>

#include <string>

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

#include "trocar/mapping/depth_map.hpp"
#include "trocar/planning/dtr.hpp"

namespace {

// The global planner at 100 Hz: one reconfiguration step with 20 CPs, 5 capsules near the path and
// a 90 × 360 depth map; and the collision-risk estimator alone (20 CPs × 5 obstacles).
struct DtrBench {
  trocar::planning::DtrPlanner dtr;
  std::vector<trocar::planning::DtrObstacle> obstacles;
  trocar::mapping::DepthMap dm{trocar::mapping::DepthMapSpec{}};
  DtrBench() : dtr([] {
      trocar::planning::DtrParams p;
      p.cp_spacing_m = 0.0046;  // 20 CPs on this trajectory
      return p;
    }()) {
    const trocar::planning::TrajectoryGoal goal{Vec3(0.02, 0.0, 0.15), Vec3(0, 0, 1), true};
    (void)dtr.Plan(Vec3::Zero(), Vec3(-0.02, 0.0, 0.08), Vec3(0, 0, 1), goal);
    for (int j = 0; j < 5; ++j) {
      const double z = 0.09 + 0.012 * j;
      obstacles.push_back({{{Vec3(-0.03, 0.008 + 0.002 * j, z), Vec3(0.03, 0.01, z + 0.005)}, 0.002},
                           Vec3::Zero(), Vec3(0, -0.01, 0)});
    }
    for (int i = 0; i < dm.rows(); ++i) {
      for (int j = 0; j < dm.cols(); ++j) dm.at(i, j) = 0.12f + 0.01f * static_cast<float>(j % 3);
    }
  }
};

void BM_DtrStep20Cps5Capsules(benchmark::State& state) {
  DtrBench b;
  state.SetLabel(std::to_string(b.dtr.cps().size()) + " CPs");
  for (auto _ : state) {
    benchmark::DoNotOptimize(b.dtr.Step(b.dtr.cps().front(), b.obstacles, &b.dm, 0.01));
  }
}
BENCHMARK(BM_DtrStep20Cps5Capsules);

void BM_CollisionRisk20x5(benchmark::State& state) {
  DtrBench b;
  trocar::planning::DtrStepReport report;
  for (auto _ : state) {
    b.dtr.UpdateCollisionRisk(b.obstacles, 0.05, &report);
    benchmark::DoNotOptimize(report);
  }
}
BENCHMARK(BM_CollisionRisk20x5);

}  // namespace

BENCHMARK_MAIN();
