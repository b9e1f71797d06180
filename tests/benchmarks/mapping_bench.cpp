// RCM depth maps on a 1 mm synthetic abdomen (trocar/mapping/synthetic_scenes.hpp): the Embree scene
// against OctoMap's castRay over the same 32,400 rays (90 × 360, θ_max 90°), in the same run; the
// scene build; the swept-cylinder map (r_tool = 2.5 mm); integrating a 640 × 512 cloud.
#include <benchmark/benchmark.h>

#include <string>

#include <octomap/OcTree.h>

#include "trocar/mapping/raycast_scene.hpp"
#include "trocar/mapping/synthetic_scenes.hpp"
#include "trocar/mapping/tissue_map.hpp"

namespace {

using trocar::Vec3;
using namespace trocar::mapping;

const TissueMap& Abdomen() {
  static const TissueMap map = [] {
    TissueMap m({.resolution_m = 0.001});
    m.MarkOccupied(trocar::mapping::synthetic::Abdomen(0.001));
    return m;
  }();
  return map;
}

const std::vector<VoxelBox>& Leaves() {
  static const auto leaves = Abdomen().OccupiedLeaves();
  return leaves;
}

DepthMapSpec Spec(double r_tool) {
  DepthMapSpec s;
  s.rcm_W = trocar::mapping::synthetic::kAbdomenTrocar;
  s.axis_W = -Vec3::UnitZ();
  s.theta_max_rad = 1.5707963267948966;
  s.n_theta = 90;
  s.n_phi = 360;
  s.r_tool_m = r_tool;
  s.r_max_m = 0.3;
  return s;
}

const RaycastScene& Scene() {
  static const RaycastScene scene = [] {
    RaycastScene s({.max_tool_radius_m = 0.005, .num_threads = 2});
    s.SetVoxels(Leaves());
    s.Commit();
    return s;
  }();
  return scene;
}

void BM_DepthMap_Embree(benchmark::State& state) {
  const RaycastScene& scene = Scene();
  const auto spec = Spec(0.0);
  for (auto _ : state) benchmark::DoNotOptimize(scene.ComputeDepthMap(spec).data().data());
  // A label, not counters: the CSV reporter of scripts/bench needs the same columns in every row.
  state.SetLabel(std::to_string(Leaves().size()) + " leaves, " + std::to_string(scene.num_quads()) +
                 " quads");
}
BENCHMARK(BM_DepthMap_Embree)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_DepthMap_Embree1Thread(benchmark::State& state) {
  RaycastScene s({.max_tool_radius_m = 0.0, .num_threads = 1});
  s.SetVoxels(Leaves());
  s.Commit();
  const auto spec = Spec(0.0);
  for (auto _ : state) benchmark::DoNotOptimize(s.ComputeDepthMap(spec).data().data());
}
BENCHMARK(BM_DepthMap_Embree1Thread)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_DepthMap_OctomapCastRay(benchmark::State& state) {
  const TissueMap& map = Abdomen();
  const auto spec = Spec(0.0);
  const DepthMap grid(spec);
  for (auto _ : state) {
    double sum = 0.0;
    for (int i = 0; i < grid.rows(); ++i) {
      for (int j = 0; j < grid.cols(); ++j) {
        const auto end = map.CastRayOctomap(spec.rcm_W, grid.Direction_W(i, j), spec.r_max_m);
        sum += end ? (*end - spec.rcm_W).norm() : spec.r_max_m;
      }
    }
    benchmark::DoNotOptimize(sum);
  }
}
BENCHMARK(BM_DepthMap_OctomapCastRay)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_DepthMap_Tool2_5mm(benchmark::State& state) {
  const RaycastScene& scene = Scene();
  const auto spec = Spec(0.0025);
  for (auto _ : state) benchmark::DoNotOptimize(scene.ComputeDepthMap(spec).data().data());
}
BENCHMARK(BM_DepthMap_Tool2_5mm)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_SceneBuild(benchmark::State& state) {
  for (auto _ : state) {
    RaycastScene s({.max_tool_radius_m = 0.005, .num_threads = 2});
    s.SetVoxels(Leaves());
    s.Commit();
    benchmark::DoNotOptimize(s.num_quads());
  }
}
BENCHMARK(BM_SceneBuild)->Unit(benchmark::kMillisecond)->UseRealTime();

// A 640 × 512 organised cloud of the abdomen seen from the trocar (a 90° field of view).
const std::vector<Vec3>& Cloud() {
  static const std::vector<Vec3> cloud = [] {
    std::vector<Vec3> pts;
    const Vec3 o = trocar::mapping::synthetic::kAbdomenTrocar;
    for (int v = 0; v < 512; ++v) {
      for (int u = 0; u < 640; ++u) {
        const Vec3 d = Vec3((u - 319.5) / 320.0, (v - 255.5) / 320.0, -1.0).normalized();
        pts.push_back(o + Scene().Cast(o, d, 0.3, 0.0) * d);
      }
    }
    return pts;
  }();
  return cloud;
}

void BM_Integrate640x512(benchmark::State& state) {
  const auto& cloud = Cloud();
  for (auto _ : state) {
    state.PauseTiming();
    TissueMap m({.resolution_m = 0.001});
    state.ResumeTiming();
    m.Integrate(cloud, {}, trocar::mapping::synthetic::kAbdomenTrocar);
    benchmark::DoNotOptimize(m.NumOccupiedLeaves());
  }
}
BENCHMARK(BM_Integrate640x512)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_Octomap_InsertPointCloud640x512(benchmark::State& state) {
  const auto& cloud = Cloud();
  octomap::Pointcloud pc;
  for (const auto& p : cloud) {
    pc.push_back(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()));
  }
  const auto& o = trocar::mapping::synthetic::kAbdomenTrocar;
  for (auto _ : state) {
    state.PauseTiming();
    octomap::OcTree tree(0.001);
    state.ResumeTiming();
    tree.insertPointCloud(pc, octomap::point3d(static_cast<float>(o.x()), static_cast<float>(o.y()),
                                               static_cast<float>(o.z())),
                          0.25);
    benchmark::DoNotOptimize(tree.size());
  }
}
BENCHMARK(BM_Octomap_InsertPointCloud640x512)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

namespace {

// Moving one instrument capsule until the next map sees it: UpdateCapsules (top-level rebuild)
// and one cast that hits the moved capsule.
void BM_MoveCapsuleUntilSeen(benchmark::State& state) {
  static RaycastScene scene = [] {
    RaycastScene s({.max_tool_radius_m = 0.005, .num_threads = 2});
    s.SetVoxels(Leaves());
    s.Commit();
    return s;
  }();
  const Vec3 o = trocar::mapping::synthetic::kAbdomenTrocar;
  double z = 0.04;
  for (auto _ : state) {
    z = z > 0.05 ? 0.04 : z + 1e-4;
    const trocar::Capsule cap{{Vec3(-0.03, 0.0, z), Vec3(0.03, 0.0, z)}, 0.004};
    scene.UpdateCapsules({&cap, 1});
    benchmark::DoNotOptimize(scene.Cast(o, -Vec3::UnitZ(), 0.3, 0.0));
  }
}
BENCHMARK(BM_MoveCapsuleUntilSeen)->Unit(benchmark::kMicrosecond)->UseRealTime();

// Closest tissue to a 10 cm instrument inserted 4 cm from the bladder.
void BM_DistanceToTissue(benchmark::State& state) {
  const Vec3 o = trocar::mapping::synthetic::kAbdomenTrocar;
  const trocar::Capsule cap{{o, Vec3(0.01, 0.0, -0.0)}, 0.0025};
  for (auto _ : state) benchmark::DoNotOptimize(Scene().DistanceToTissue(cap, 0.05));
}
BENCHMARK(BM_DistanceToTissue)->Unit(benchmark::kMicrosecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
