#include "trocar/mapping/raycast_scene.hpp"

#include <gtest/gtest.h>
#include <octomap/OcTree.h>

#include <cmath>
#include <fstream>
#include <numbers>
#include <random>

#include "test_config.hpp"
#include "trocar/mapping/internal/swept_cylinder.hpp"
#include "trocar/mapping/synthetic_scenes.hpp"
#include "trocar/mapping/tissue_map.hpp"
#include "voxel_traversal.hpp"

namespace trocar::mapping {
namespace {

constexpr double kPi = std::numbers::pi;

const octomap::OcTree& Tree(const TissueMap& m) {
  return *static_cast<const octomap::OcTree*>(m.octree());
}

// A random tissue-like scene: blobs of occupied 1 mm voxels in front of an RCM at the origin.
TissueMap RandomBlobs(std::mt19937_64& rng, double res, int blobs) {
  TissueMap map({.resolution_m = res});
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<Vec3> voxels;
  for (int b = 0; b < blobs; ++b) {
    const Vec3 c(0.04 * u(rng), 0.04 * u(rng), 0.06 + 0.03 * u(rng));
    const double r = 0.003 + 0.006 * std::abs(u(rng));
    for (double x = -r; x <= r; x += res) {
      for (double y = -r; y <= r; y += res) {
        for (double z = -r; z <= r; z += res) {
          if (x * x + y * y + z * z <= r * r) voxels.push_back(c + Vec3(x, y, z));
        }
      }
    }
  }
  map.MarkOccupied(voxels);
  return map;
}

RaycastScene SceneOf(const TissueMap& map, std::span<const Capsule> capsules = {}) {
  RaycastScene scene({.max_tool_radius_m = 0.005, .num_threads = 2});
  const auto leaves = map.OccupiedLeaves();
  scene.SetVoxels(leaves);
  scene.SetCapsules(capsules);
  scene.Commit();
  return scene;
}

// Oracle: r_tool = 0 maps equal the exact voxel traversal (single-precision Embree: 1e-6 m).
TEST(RaycastScene, RayDepthsMatchExactTraversal) {
  std::mt19937_64 rng(test::Seed() + 21);
  for (int trial = 0; trial < 5; ++trial) {
    const TissueMap map = RandomBlobs(rng, 0.001, 12);
    const RaycastScene scene = SceneOf(map);
    DepthMapSpec spec;
    spec.rcm_W = Vec3(1e-4, -2e-4, 3e-4);
    spec.theta_max_rad = kPi / 4;
    spec.n_theta = 30;
    spec.n_phi = 120;
    spec.r_max_m = 0.12;
    const DepthMap dm = scene.ComputeDepthMap(spec);
    int hits = 0;
    for (int i = 0; i < dm.rows(); ++i) {
      for (int j = 0; j < dm.cols(); ++j) {
        const double truth =
            test::TraverseFirstOccupied(Tree(map), spec.rcm_W, dm.Direction_W(i, j), spec.r_max_m);
        ASSERT_NEAR(dm.at(i, j), truth, 1e-6) << "cell " << i << "," << j;
        hits += truth < spec.r_max_m;
      }
    }
    EXPECT_GT(hits, 100);
  }
}

// Oracle: OctoMap's own castRay finds the same first voxel; its centre is within half a voxel
// diagonal of our entry point.
TEST(RaycastScene, RayDepthsAgreeWithOctomapCastRay) {
  std::mt19937_64 rng(test::Seed() + 22);
  const double res = 0.001;
  const TissueMap map = RandomBlobs(rng, res, 15);
  const RaycastScene scene = SceneOf(map);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int compared = 0;
  for (int k = 0; k < 20000; ++k) {
    const Vec3 o(1e-4, 2e-4, -3e-4);
    const Vec3 d = Vec3(0.6 * u(rng), 0.6 * u(rng), 1.0).normalized();
    const double ours = scene.Cast(o, d, 0.15, 0.0);
    const auto end = map.CastRayOctomap(o, d, 0.15);
    if (!end) {
      EXPECT_GE(ours, 0.15 - std::sqrt(3.0) * res);
      continue;
    }
    ++compared;
    ASSERT_NEAR((*end - o).norm(), ours, std::sqrt(3.0) / 2 * res + 1e-6) << k;
  }
  EXPECT_GT(compared, 1000);
}

// Analytic: a one-voxel slab whose lower face is the plane z = z0, seen from the RCM below it.
// Ray: z0 / cosθ. Swept cylinder of radius ρ: its rim touches first, at (z0 − ρ sinθ) / cosθ.
TEST(RaycastScene, PlaneIsExact) {
  const double res = 0.001, z0 = 0.05;
  TissueMap map({.resolution_m = res});
  map.MarkOccupied(synthetic::Slab(res, z0, res, 0.06));
  const RaycastScene scene = SceneOf(map);
  for (double rho : {0.0, 0.001, 0.0025, 0.004}) {
    DepthMapSpec spec;
    spec.theta_max_rad = 0.6;
    spec.n_theta = 12;
    spec.n_phi = 24;
    spec.r_tool_m = rho;
    const DepthMap dm = scene.ComputeDepthMap(spec);
    for (int i = 0; i < dm.rows(); ++i) {
      const double th = dm.ThetaCentre(i);
      const double truth = (z0 - rho * std::sin(th)) / std::cos(th);
      for (int j = 0; j < dm.cols(); ++j) ASSERT_NEAR(dm.at(i, j), truth, 2e-6) << rho << " " << i;
    }
  }
}

// Analytic: a capsule across the cone, ray and swept cylinder. The capsule lies along x at height
// z = 0.08, laterally offset by y0, radius r; the instrument goes up the z axis.
TEST(RaycastScene, CapsuleIsExact) {
  const double r = 0.004;
  for (double y0 : {0.0, 0.006}) {
    const Capsule cap{{Vec3(-0.05, y0, 0.08), Vec3(0.05, y0, 0.08)}, r};
    TissueMap empty;
    const RaycastScene scene = SceneOf(empty, {&cap, 1});
    for (double rho : {0.0, 0.001, 0.003, 0.0049}) {
      // Lowest capsule point within ρ of the z axis: on its circle y² + (z − 0.08)² = r² at the
      // lateral position nearest the capsule's axis that the disc reaches.
      const double e = std::max(0.0, std::abs(y0) - rho);
      const double truth = e <= r ? 0.08 - std::sqrt(r * r - e * e) : 0.2;
      EXPECT_NEAR(scene.Cast(Vec3::Zero(), Vec3::UnitZ(), 0.2, rho), truth, 1e-9)
          << "y0=" << y0 << " rho=" << rho;
    }
  }
}

// Dense sampled truth for the swept cylinder, written without trocar's contact geometry: every
// occupied leaf near the line is sampled on a 9 × 9 × 9 grid (corners and edges included); the
// depth is the least axial coordinate of a sample within ρ of the line, ahead of the RCM. Samples
// are obstacle points, so this is never shallower than the exact first contact, and at most one
// grid spacing deeper where the contact is at a cube corner (sampled exactly); at an edge or face
// with a grazing incidence it can be deeper by more.
double SampledCylinderDepth(const std::vector<VoxelBox>& leaves, const Vec3& c, const Vec3& u,
                            double rho, double r_max) {
  double best = r_max;
  for (const VoxelBox& v : leaves) {
    const Vec3 w = v.centre_W - c;
    const double ax = w.dot(u);
    const double reach = rho + std::sqrt(3.0) * 0.5 * v.size_m;
    if (ax < -reach || ax - reach > best || (w - ax * u).norm() > reach) continue;
    constexpr int n = 8;
    for (int a = 0; a <= n; ++a) {
      for (int b = 0; b <= n; ++b) {
        for (int e = 0; e <= n; ++e) {
          const Vec3 x = v.centre_W + v.size_m * (Vec3(a, b, e) / n - Vec3::Constant(0.5));
          const double t = (x - c).dot(u);
          if (t >= 0.0 && t < best && (x - c - t * u).norm() <= rho) best = t;
        }
      }
    }
  }
  return best;
}

// Property (issue acceptance): with r_tool > 0 the map is never deeper than a dense sampled check
// of the cylinder, and not more than one voxel diagonal shallower.
TEST(RaycastScene, ToolDepthNeverOptimistic) {
  std::mt19937_64 rng(test::Seed() + 23);
  const double res = 0.001;
  int compared = 0, contacts = 0;
  double worst = 0.0;
  for (int trial = 0; trial < 4; ++trial) {
    const TissueMap map = RandomBlobs(rng, res, 10);
    const RaycastScene scene = SceneOf(map);
    DepthMapSpec spec;
    spec.theta_max_rad = kPi / 5;
    spec.n_theta = 12;
    spec.n_phi = 48;
    spec.r_max_m = 0.1;
    spec.r_tool_m = 0.001 + 0.001 * trial;
    const DepthMap dm = scene.ComputeDepthMap(spec);
    const auto leaves = map.OccupiedLeaves();
    for (int i = 0; i < dm.rows(); ++i) {
      for (int j = 0; j < dm.cols(); ++j) {
        const double sampled = SampledCylinderDepth(leaves, spec.rcm_W, dm.Direction_W(i, j),
                                                    spec.r_tool_m, spec.r_max_m);
        ASSERT_LE(dm.at(i, j), sampled + 1e-6) << "deeper than the truth at " << i << "," << j;
        ASSERT_GE(dm.at(i, j), sampled - std::sqrt(3.0) * res) << "more than a voxel diagonal "
                                                                  << "shallower at " << i << "," << j;
        worst = std::max(worst, sampled - dm.at(i, j));
        ++compared;
        contacts += sampled < spec.r_max_m;
      }
    }
  }
  EXPECT_GT(contacts, compared / 10);
  std::printf("[tool depth] %d cells, %d contacts, worst shallower than sampled: %.6f m\n",
              compared, contacts, worst);
}

// Property: the exact cube–cylinder axial range contains every sampled point of cube ∩ cylinder,
// and its ends are attained (within the sampling step) over 3,000 random cases.
TEST(SweptCylinder, BoxRangeMatchesSampling) {
  std::mt19937_64 rng(test::Seed() + 24);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int nonempty = 0;
  for (int k = 0; k < 3000; ++k) {
    const Vec3 lo(0.002 * u(rng), 0.002 * u(rng), 0.05 + 0.002 * u(rng));
    const Vec3 hi = lo + Vec3::Constant(0.001);
    const Vec3 c = Vec3(0.001 * u(rng), 0.001 * u(rng), 0.0);
    const Vec3 dir = (Vec3(0.001 * u(rng), 0.001 * u(rng), 0.05) - c).normalized();
    const double rho = 0.0005 + 0.003 * std::abs(u(rng));
    double t0 = 0, t1 = 0;
    const bool ours = internal::BoxCylinderAxialRange(lo, hi, c, dir, rho, &t0, &t1);
    double smin = INFINITY, smax = -INFINITY;
    const int n = 24;
    for (int a = 0; a <= n; ++a) {
      for (int b = 0; b <= n; ++b) {
        for (int e = 0; e <= n; ++e) {
          const Vec3 x = lo + (hi - lo).cwiseProduct(Vec3(a, b, e) / n);
          const double ax = (x - c).dot(dir);
          if ((x - c - ax * dir).norm() <= rho) smin = std::min(smin, ax), smax = std::max(smax, ax);
        }
      }
    }
    if (std::isfinite(smin)) {
      ASSERT_TRUE(ours) << k;
      ++nonempty;
      ASSERT_LE(t0, smin + 1e-12) << k;
      ASSERT_GE(t1, smax - 1e-12) << k;
      ASSERT_GE(t0, smin - 0.001 * std::sqrt(3.0) / n * 2) << k;
      ASSERT_LE(t1, smax + 0.001 * std::sqrt(3.0) / n * 2) << k;
    }
  }
  EXPECT_GT(nonempty, 500);
}

}  // namespace
}  // namespace trocar::mapping

namespace trocar::mapping {
namespace {

// Oracle: brute force over every occupied cube, the axis sampled every 0.05 mm with exact
// point–cube distances (error ≤ half the spacing): the Embree point-query result matches within
// that, over 150 random capsules.
TEST(RaycastScene, DistanceToTissueMatchesBruteForce) {
  std::mt19937_64 rng(test::Seed() + 25);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const TissueMap map = RandomBlobs(rng, 0.001, 10);
  const RaycastScene scene = SceneOf(map);
  const auto leaves = map.OccupiedLeaves();
  int found = 0;
  for (int k = 0; k < 150; ++k) {
    const Vec3 a(0.05 * u(rng), 0.05 * u(rng), 0.06 + 0.04 * u(rng));
    const Vec3 b = a + 0.04 * Vec3(u(rng), u(rng), u(rng));
    const Capsule cap{{a, b}, 0.002};
    const auto ours = scene.DistanceToTissue(cap, 0.05);
    double brute = INFINITY;
    std::vector<VoxelBox> near;  // cubes that can be within 5 cm of the capsule
    for (const auto& v : leaves) {
      if ((v.centre_W - 0.5 * (a + b)).norm() < 0.5 * (b - a).norm() + 0.06) near.push_back(v);
    }
    const int n = static_cast<int>((b - a).norm() / 5e-5) + 1;
    for (int i = 0; i <= n; ++i) {
      const Vec3 p = a + (b - a) * (static_cast<double>(i) / n);
      for (const auto& v : near) {
        const Vec3 h = Vec3::Constant(0.5 * v.size_m);
        brute = std::min(brute, (p - p.cwiseMax(v.centre_W - h).cwiseMin(v.centre_W + h)).norm());
      }
    }
    brute -= cap.radius_m;
    if (brute > 0.05) {
      EXPECT_FALSE(ours.has_value()) << k;
      continue;
    }
    ASSERT_TRUE(ours.has_value()) << k << " brute=" << brute;
    ++found;
    // The scene's cubes sit on the exact grid; OctoMap's leaf centres (the brute force's) are
    // floats, up to half an ulp (~2e-9 m here) off in each coordinate.
    ASSERT_LE(ours->distance_m, brute + 5e-9) << k;
    ASSERT_GE(ours->distance_m, brute - 2.5e-5 - 5e-9) << k;
    // The reported points realise the distance.
    ASSERT_NEAR((ours->tissue_point_W - ours->axis_point_W).norm() - cap.radius_m, ours->distance_m,
                1e-9);
    ASSERT_LE(ClosestPoints(cap.axis, {ours->axis_point_W, ours->axis_point_W}).distance_m(), 1e-9);
  }
  EXPECT_GT(found, 50);
}

// A moved capsule is seen by the next cast after UpdateCapsules (which rebuilds only the top level).
TEST(RaycastScene, UpdatedCapsuleIsSeen) {
  TissueMap empty;
  RaycastScene scene = SceneOf(empty);
  const Capsule cap{{Vec3(-0.05, 0.0, 0.08), Vec3(0.05, 0.0, 0.08)}, 0.004};
  EXPECT_EQ(scene.Cast(Vec3::Zero(), Vec3::UnitZ(), 0.2, 0.0), 0.2);
  scene.UpdateCapsules({&cap, 1});
  EXPECT_NEAR(scene.Cast(Vec3::Zero(), Vec3::UnitZ(), 0.2, 0.0), 0.076, 1e-9);
  Capsule moved = cap;
  moved.axis.a.z() = moved.axis.b.z() = 0.05;
  scene.UpdateCapsules({&moved, 1});
  EXPECT_NEAR(scene.Cast(Vec3::Zero(), Vec3::UnitZ(), 0.2, 0.003), 0.05 - std::sqrt(0.004 * 0.004), 1e-9);
}

}  // namespace
}  // namespace trocar::mapping
