// The golden maps of the depth-map regression suite (tests/data/depthmaps) against independent
// truths, so that `trocar depthmap-regress` compares with answers known to be right: analytic
// formulas for the slab, the sphere and the capsules; the exact voxel traversal for the voxel maps.
#include <gtest/gtest.h>
#include <octomap/OcTree.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <numbers>

#include "trocar/datasets/image_io.hpp"
#include "trocar/mapping/depth_map.hpp"
#include "trocar/mapping/synthetic_scenes.hpp"
#include "trocar/mapping/tissue_map.hpp"
#include "voxel_traversal.hpp"

namespace trocar::mapping {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
const std::string kSuite = std::string(TROCAR_SOURCE_DIR) + "/tests/data/depthmaps/";

// The grid of a golden, as its scene file states it (kept in step with the .scene.json files).
DepthMap Golden(const std::string& name, const DepthMapSpec& spec) {
  const auto img = datasets::ReadFloatTiff(kSuite + name + ".golden.tiff");
  DepthMap m(spec);
  EXPECT_EQ(img.rows, m.rows());
  EXPECT_EQ(img.cols, m.cols());
  m.data() = img.data;
  return m;
}

DepthMapSpec Spec(Vec3 rcm, Vec3 axis, double theta_deg, int nt, int np, double r_tool, double r_max) {
  DepthMapSpec s;
  s.rcm_W = rcm;
  s.axis_W = axis;
  s.theta_max_rad = theta_deg * kDeg;
  s.n_theta = nt;
  s.n_phi = np;
  s.r_tool_m = r_tool;
  s.r_max_m = r_max;
  return s;
}

// Ray entry into a sphere (centre c, radius R) from o along unit u, or +inf.
double RaySphere(const Vec3& o, const Vec3& u, const Vec3& c, double R) {
  const Vec3 w = c - o;
  const double b = w.dot(u), disc = b * b - (w.squaredNorm() - R * R);
  if (disc < 0.0) return INFINITY;
  const double t = b - std::sqrt(disc);
  return t >= 0.0 ? t : INFINITY;
}

// Ray entry into a capsule: the least of the ray–cylinder entry within the axis range and the two
// end spheres (a capsule is their union).
double RayCapsule(const Vec3& o, const Vec3& u, const Vec3& a, const Vec3& b, double R) {
  double best = std::min(RaySphere(o, u, a, R), RaySphere(o, u, b, R));
  const Vec3 d = (b - a).normalized();
  const Vec3 w = o - a;
  const Vec3 up = u - u.dot(d) * d, wp = w - w.dot(d) * d;
  const double A = up.squaredNorm(), B = up.dot(wp), C = wp.squaredNorm() - R * R;
  const double disc = B * B - A * C;
  if (A > 0.0 && disc >= 0.0) {
    const double t = (-B - std::sqrt(disc)) / A;
    const double s = (w + t * u).dot(d);
    if (t >= 0.0 && s >= 0.0 && s <= (b - a).norm()) best = std::min(best, t);
  }
  return best;
}

TEST(GoldenDepthMaps, SlabIsAnalytic) {
  for (double rho : {0.0, 0.0025}) {
    const auto spec = Spec({0.0002, -0.0003, 0.0}, Vec3::UnitZ(), 45, 45, 180, rho, 0.2);
    const DepthMap g = Golden(rho > 0 ? "plane_tool" : "plane", spec);
    for (int i = 0; i < g.rows(); ++i) {
      const double th = g.ThetaCentre(i);
      for (int j = 0; j < g.cols(); ++j) {
        ASSERT_NEAR(g.at(i, j), (0.05 - rho * std::sin(th)) / std::cos(th), 2e-6) << i << "," << j;
      }
    }
  }
}

TEST(GoldenDepthMaps, SphereAndCapsulesAreAnalytic) {
  const auto s1 = Spec(Vec3::Zero(), Vec3::UnitZ(), 40, 40, 120, 0.0, 0.2);
  const DepthMap sphere = Golden("sphere", s1);
  int hits = 0;
  for (int i = 0; i < sphere.rows(); ++i) {
    for (int j = 0; j < sphere.cols(); ++j) {
      const double t = std::min(0.2, RaySphere(Vec3::Zero(), sphere.Direction_W(i, j),
                                               Vec3(0.01, 0.005, 0.07), 0.012));
      ASSERT_NEAR(sphere.at(i, j), t, 1e-6) << i << "," << j;
      hits += t < 0.2;
    }
  }
  EXPECT_GT(hits, 200);
  const auto s2 = Spec(Vec3::Zero(), Vec3::UnitZ(), 60, 60, 180, 0.0, 0.2);
  const DepthMap caps = Golden("capsules_crossing", s2);
  hits = 0;
  for (int i = 0; i < caps.rows(); ++i) {
    for (int j = 0; j < caps.cols(); ++j) {
      const Vec3 u = caps.Direction_W(i, j);
      const double t = std::min({0.2,
                                 RayCapsule(Vec3::Zero(), u, Vec3(0.06, 0, 0), Vec3(-0.01, 0.005, 0.08), 0.004),
                                 RayCapsule(Vec3::Zero(), u, Vec3(-0.04, 0.03, 0.1), Vec3(0.04, -0.03, 0.09), 0.003)});
      ASSERT_NEAR(caps.at(i, j), t, 1e-6) << i << "," << j;
      hits += t < 0.2;
    }
  }
  EXPECT_GT(hits, 200);
}

TEST(GoldenDepthMaps, VoxelMapsMatchExactTraversal) {
  TissueMap abdomen({.resolution_m = 0.001});
  abdomen.MarkOccupied(synthetic::Abdomen(0.001));
  const auto spec = Spec(Vec3(0.0001, -0.0002, 0.08), -Vec3::UnitZ(), 80, 60, 180, 0.0, 0.3);
  const DepthMap g = Golden("abdomen", spec);
  const auto& tree = *static_cast<const octomap::OcTree*>(abdomen.octree());
  for (int i = 0; i < g.rows(); ++i) {
    for (int j = 0; j < g.cols(); ++j) {
      ASSERT_NEAR(g.at(i, j), test::TraverseFirstOccupied(tree, spec.rcm_W, g.Direction_W(i, j), 0.3),
                  1e-6) << i << "," << j;
      ASSERT_LT(g.at(i, j), 0.3);  // a closed cavity: every ray hits
    }
  }
  const std::string geb = std::string(TROCAR_SHARED_DATA) + "/octomap/geb079.bt";
  if (!std::filesystem::exists(geb)) GTEST_SKIP() << geb << " not found";
  std::ifstream in(geb, std::ios::binary);
  const TissueMap map = TissueMap::ReadBinary(in);
  const auto gspec = Spec(Vec3(0.013, 0.017, 1.011), -Vec3::UnitZ(), 90, 45, 180, 0.0, 30.0);
  const DepthMap gg = Golden("geb079", gspec);
  const auto& gtree = *static_cast<const octomap::OcTree*>(map.octree());
  for (int i = 0; i < gg.rows(); ++i) {
    for (int j = 0; j < gg.cols(); ++j) {
      ASSERT_NEAR(gg.at(i, j), test::TraverseFirstOccupied(gtree, gspec.rcm_W, gg.Direction_W(i, j), 30.0),
                  1e-4) << i << "," << j;
    }
  }
}

}  // namespace
}  // namespace trocar::mapping
