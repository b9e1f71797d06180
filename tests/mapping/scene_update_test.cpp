// The live world model's per-frame path: TissueMap::Integrate reports the voxels that flipped, and
// RaycastScene::ApplyVoxelChanges rebuilds only their chunks. Oracles: the set difference of the
// map's voxels before and after a frame; a scene built from scratch from the map; an unculled
// scene; OctoMap's own leaves.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <set>
#include <tuple>

#include "test_config.hpp"
#include "trocar/mapping/raycast_scene.hpp"
#include "trocar/mapping/tissue_map.hpp"

namespace trocar::mapping {
namespace {

// A 120 × 100 organised cloud seen from the origin (60° × 50° field of view): a sphere of radius
// 1.5 cm in front of a floor at z = 0.1 m, with Gaussian range noise; the sphere centre moves.
std::vector<Vec3> Frame(const Vec3& sphere, std::mt19937_64& rng) {
  std::normal_distribution<double> noise(0.0, 0.0003);
  std::vector<Vec3> pts;
  for (int v = 0; v < 100; ++v) {
    for (int u = 0; u < 120; ++u) {
      const Vec3 d = Vec3((u - 59.5) / 103.9, (v - 49.5) / 107.2, 1.0).normalized();
      double t = 0.1 / d.z();
      const double b = d.dot(sphere), c = sphere.squaredNorm() - 0.015 * 0.015;
      if (b * b - c >= 0.0 && b - std::sqrt(b * b - c) > 0.0) t = std::min(t, b - std::sqrt(b * b - c));
      pts.push_back((t + noise(rng)) * d);
    }
  }
  return pts;
}

using Key3 = std::tuple<long, long, long>;
Key3 KeyOf(const Vec3& centre) {  // the 1 mm voxel holding a centre
  return {std::lround(std::floor(centre.x() / 0.001)), std::lround(std::floor(centre.y() / 0.001)),
          std::lround(std::floor(centre.z() / 0.001))};
}
std::set<Key3> Keys(const TissueMap& m) {
  std::set<Key3> out;
  for (const VoxelBox& v : m.OccupiedVoxels()) out.insert(KeyOf(v.centre_W));
  return out;
}

DepthMap MapOf(const RaycastScene& scene, const Vec3& rcm, double r_tool) {
  DepthMapSpec spec;
  spec.rcm_W = rcm;
  spec.axis_W = Vec3::UnitZ();
  spec.theta_max_rad = 1.0;
  spec.n_theta = 40;
  spec.n_phi = 120;
  spec.r_tool_m = r_tool;
  spec.r_max_m = 0.15;
  return scene.ComputeDepthMap(spec);
}

double MaxDifference(const DepthMap& a, const DepthMap& b) {
  double worst = 0.0;
  for (std::size_t k = 0; k < a.data().size(); ++k) {
    worst = std::max(worst, static_cast<double>(std::abs(a.data()[k] - b.data()[k])));
  }
  return worst;
}

RaycastScene Built(const TissueMap& m, std::optional<Vec3> view) {
  RaycastScene s({.max_tool_radius_m = 0.003, .num_threads = 2, .view_origin_W = view});
  s.SetVoxels(m.OccupiedVoxels());
  s.Commit();
  return s;
}

// Over seeded random frames of a moving sphere: every reported flip is a real one and every real
// one is reported; the map's mirror equals OctoMap's leaves; the incrementally updated, culled
// scene gives the depth maps (ray and swept cylinder) and distances of a scene built from scratch,
// and of an unculled one; a snapshot keeps the state it was taken in.
TEST(SceneUpdate, IncrementalScenesEqualFullRebuilds) {
  for (int trial = 0; trial < 3; ++trial) {
    std::mt19937_64 rng(test::Seed() + 40 + static_cast<unsigned>(trial));
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    const Vec3 rcm(0.01 * u(rng), 0.01 * u(rng), 0.0);  // the trocar, beside the camera
    TissueMap map;
    RaycastScene scene({.max_tool_radius_m = 0.003, .num_threads = 2, .view_origin_W = rcm});
    scene.SetVoxels({});
    scene.Commit();
    Vec3 sphere(0.01 * u(rng), 0.01 * u(rng), 0.07);
    std::shared_ptr<RaycastScene> before;
    DepthMap before_map = MapOf(scene, rcm, 0.0);
    std::size_t total_flips = 0;
    for (int frame = 0; frame < 8; ++frame) {
      sphere += Vec3(0.003 * u(rng), 0.003 * u(rng), 0.002 * u(rng));
      const auto old_keys = Keys(map);
      std::vector<VoxelChange> changes;
      const IntegrateStats stats = map.Integrate(Frame(sphere, rng), {}, Vec3::Zero(), &changes);
      const auto new_keys = Keys(map);
      // The flips are exactly the set difference.
      std::set<Key3> on, off;
      for (const VoxelChange& c : changes) {
        const Key3 k = KeyOf(c.centre_W);
        ASSERT_TRUE((c.occupied ? on : off).insert(k).second) << "a voxel reported twice";
        ASSERT_EQ(new_keys.count(k), c.occupied ? 1u : 0u);
        ASSERT_EQ(old_keys.count(k), c.occupied ? 0u : 1u);
      }
      std::size_t symmetric = 0;
      for (const auto& k : new_keys) symmetric += old_keys.count(k) == 0;
      for (const auto& k : old_keys) symmetric += new_keys.count(k) == 0;
      ASSERT_EQ(symmetric, changes.size());
      ASSERT_EQ(stats.became_occupied, on.size());
      ASSERT_EQ(stats.became_free, off.size());
      total_flips += changes.size();
      // The mirror is OctoMap's own set of occupied leaves (no pruning happens in Integrate).
      ASSERT_EQ(map.NumOccupiedVoxels(), map.NumOccupiedLeaves());
      for (const VoxelBox& v : map.OccupiedLeaves()) ASSERT_EQ(new_keys.count(KeyOf(v.centre_W)), 1u);

      if (frame == 6) before = scene.Snapshot(), before_map = MapOf(*before, rcm, 0.0);
      scene.ApplyVoxelChanges(changes, 0.001);
    }
    EXPECT_GT(total_flips, 2000u);
    const RaycastScene full = Built(map, rcm);
    const RaycastScene unculled = Built(map, std::nullopt);
    for (double r_tool : {0.0, 0.002}) {
      const DepthMap a = MapOf(scene, rcm, r_tool);
      EXPECT_LE(MaxDifference(a, MapOf(full, rcm, r_tool)), 1e-6) << r_tool;
      EXPECT_LE(MaxDifference(a, MapOf(unculled, rcm, r_tool)), 1e-6) << r_tool;
      // From 3 cm away the culled faces may face the origin: the exact cubes answer instead.
      const Vec3 elsewhere = rcm + Vec3(0.03, -0.02, 0.01);
      EXPECT_LE(MaxDifference(MapOf(scene, elsewhere, r_tool), MapOf(unculled, elsewhere, r_tool)), 1e-6);
    }
    // The snapshot taken before the last frame still answers for its frame.
    EXPECT_EQ(MaxDifference(MapOf(*before, rcm, 0.0), before_map), 0.0);
    EXPECT_GT(MaxDifference(MapOf(*before, rcm, 0.0), MapOf(scene, rcm, 0.0)), 1e-4);
    // Distances agree with the full rebuild.
    for (int k = 0; k < 20; ++k) {
      const Capsule cap{{rcm, sphere + Vec3(0.03 * u(rng), 0.03 * u(rng), -0.025)}, 0.002};
      const auto a = scene.DistanceToTissue(cap, 0.05), b = full.DistanceToTissue(cap, 0.05);
      ASSERT_EQ(a.has_value(), b.has_value());
      if (a) {
        EXPECT_NEAR(a->distance_m, b->distance_m, 1e-12);
      }
    }
  }
}

}  // namespace
}  // namespace trocar::mapping
