#include "trocar/mapping/tissue_map.hpp"

#include <gtest/gtest.h>
#include <octomap/OcTree.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <random>
#include <sstream>

#include "trocar/common/status.hpp"
#include "trocar/mapping/raycast_scene.hpp"
#include "voxel_traversal.hpp"

namespace trocar::mapping {
namespace {

octomap::point3d ToOctoPoint(const Vec3& v) {
  return {static_cast<float>(v.x()), static_cast<float>(v.y()), static_cast<float>(v.z())};
}

const octomap::OcTree& Tree(const TissueMap& m) {
  return *static_cast<const octomap::OcTree*>(m.octree());
}

// An organised 60 × 60 "depth image" of the plane z = depth seen from the origin, one point per
// 1 mm voxel, at voxel centres (so that float rounding never moves a point across a voxel face).
std::vector<Vec3> PlaneCloud(double depth) {
  std::vector<Vec3> pts;
  for (int i = 0; i < 60; ++i) {
    for (int j = 0; j < 60; ++j) pts.emplace_back(-0.0295 + 0.001 * i, -0.0295 + 0.001 * j, depth);
  }
  return pts;
}

TEST(TissueMap, IntegratesASurfaceAndClearsFreeSpace) {
  TissueMap map({.free_space = FreeSpace::kRayTraversal});
  map.Integrate(PlaneCloud(0.0805), {}, Vec3::Zero());
  EXPECT_TRUE(map.IsOccupied(Vec3(0.0005, 0.0005, 0.0805)));
  EXPECT_FALSE(map.IsOccupied(Vec3(0.0, 0.0, 0.05)));  // free along the rays
  const auto* free_node = Tree(map).search(0.0, 0.0, 0.05);
  ASSERT_NE(free_node, nullptr);  // known free, not unknown
  EXPECT_GT(map.NumOccupiedLeaves(), 1000u);
  EXPECT_EQ(map.NumOccupiedVoxels(), map.NumOccupiedLeaves());
}

// Projective carving leaves space it has no reason to touch unknown, and agrees with the ray
// traversal on what is occupied.
TEST(TissueMap, ProjectiveIntegrationMatchesRayTraversalOnASurface) {
  TissueMap projective;
  TissueMap rays({.free_space = FreeSpace::kRayTraversal});
  projective.Integrate(PlaneCloud(0.0805), {}, Vec3::Zero());
  rays.Integrate(PlaneCloud(0.0805), {}, Vec3::Zero());
  EXPECT_EQ(Tree(projective).search(0.0, 0.0, 0.05), nullptr);  // unknown
  EXPECT_EQ(projective.NumOccupiedVoxels(), rays.NumOccupiedVoxels());
  for (const VoxelBox& v : rays.OccupiedVoxels()) ASSERT_TRUE(projective.IsOccupied(v.centre_W));
}

TEST(TissueMap, SkipsInstrumentPoints) {
  TissueMap map;
  auto pts = PlaneCloud(0.0805);
  std::vector<PointLabel> labels(pts.size(), PointLabel::kTissue);
  for (std::size_t k = 0; k < pts.size(); ++k) {
    if (pts[k].x() > 0.0) labels[k] = PointLabel::kInstrument;
  }
  map.Integrate(pts, labels, Vec3::Zero());
  EXPECT_TRUE(map.IsOccupied(Vec3(-0.0095, 0.0005, 0.0805)));
  EXPECT_FALSE(map.IsOccupied(Vec3(0.0105, 0.0005, 0.0805)));
  EXPECT_THROW(map.Integrate(pts, std::span(labels).first(3), Vec3::Zero()), Error);
}

// No ghosts: after a surface seen for 30 frames moves 1 cm away, its old voxels are cleared within
// the bound the clamping implies (4 frames with the defaults; see TissueMapParams), with either
// way of clearing free space.
class MovingSurface : public ::testing::TestWithParam<FreeSpace> {};
INSTANTIATE_TEST_SUITE_P(BothModes, MovingSurface,
                         ::testing::Values(FreeSpace::kProjective, FreeSpace::kRayTraversal));
TEST_P(MovingSurface, LeavesNoGhost) {
  TissueMap map({.free_space = GetParam()});
  for (int f = 0; f < 30; ++f) map.Integrate(PlaneCloud(0.0805), {}, Vec3::Zero());
  ASSERT_TRUE(map.IsOccupied(Vec3(0.0005, 0.0005, 0.0805)));
  int frames = 0;
  while (map.IsOccupied(Vec3(0.0005, 0.0005, 0.0805)) && frames < 50) {
    map.Integrate(PlaneCloud(0.0905), {}, Vec3::Zero());
    ++frames;
  }
  EXPECT_LE(frames, 4);
  // ... and everywhere on the old surface (within the new surface's field of view).
  for (double x = -0.0195; x <= 0.02; x += 0.005) {
    EXPECT_FALSE(map.IsOccupied(Vec3(x, 0.0005, 0.0805))) << x;
  }
  EXPECT_TRUE(map.IsOccupied(Vec3(0.0005, 0.0005, 0.0905)));
}

TEST(TissueMap, RoundTripsBothFormats) {
  TissueMap map;
  map.Integrate(PlaneCloud(0.0705), {}, Vec3::Zero());
  std::stringstream bt, ot;
  map.WriteBinary(bt);
  map.WriteFull(ot);
  const TissueMap a = TissueMap::ReadBinary(bt);
  const TissueMap b = TissueMap::ReadFull(ot);
  EXPECT_EQ(a.NumOccupiedLeaves(), map.NumOccupiedLeaves());
  EXPECT_EQ(b.NumOccupiedLeaves(), map.NumOccupiedLeaves());
  EXPECT_DOUBLE_EQ(a.resolution_m(), 0.001);
  std::stringstream garbage("this is not an octree");
  EXPECT_THROW(TissueMap::ReadBinary(garbage), Error);
  std::stringstream garbage2("# Octomap OcTree file\nnonsense");
  EXPECT_THROW(TissueMap::ReadFull(garbage2), Error);
}

// A .bt whose header lies is refused with the stream and the header field named (OctoMap's own
// reader takes another tree type's id, a size of 0 with data after it, and any resolution).
TEST(TissueMap, BinaryHeadersAreChecked) {
  TissueMap map;
  map.Integrate(PlaneCloud(0.0705), {}, Vec3::Zero());
  std::stringstream bt;
  map.WriteBinary(bt);
  const std::string good = bt.str();
  const auto replaced = [&](const std::string& from, const std::string& to) {
    std::string s = good;
    const std::size_t at = s.find(from);
    EXPECT_NE(at, std::string::npos) << from;
    return s.replace(at, from.size(), to);
  };
  const auto error = [](const std::string& bytes) -> std::string {
    std::istringstream in(bytes);
    try {
      (void)TissueMap::ReadBinary(in, "m.bt");
    } catch (const ConfigError& e) {
      return e.what();
    }
    return "no error";
  };
  std::string size_line = good.substr(good.find("\nsize ") + 1);
  size_line = size_line.substr(0, size_line.find('\n'));
  EXPECT_EQ(error(replaced("id OcTree", "id Bogus")), "m.bt: id 'Bogus': trocar reads OcTree .bt files only");
  EXPECT_EQ(error(replaced("res 0.001", "res 1e+300")), "m.bt: res 1e+300: must be in [0.0001, 10] m");
  EXPECT_NE(error(replaced(size_line, "size 0")).find("m.bt: size 0 in the header but"), std::string::npos);
  EXPECT_NE(error(good.substr(0, good.find("data"))).find("m.bt: .bt header without a `data` line"), std::string::npos);
  std::istringstream ok(good);
  EXPECT_EQ(TissueMap::ReadBinary(ok, "m.bt").NumOccupiedLeaves(), map.NumOccupiedLeaves());
}

// The tree data is walked before OctoMap reads it (tissue_map.cpp WalkTreeData): over random
// trees OctoMap wrote (.bt and .ot), the walk agrees with OctoMap (the file reads, nothing is
// printed); cut anywhere in its data, a file is refused naming it, and OctoMap prints nothing
// (it used to print "ERROR: Tree size mismatch" on stderr); a crafted stream deeper than the
// tree's 16 levels (OctoMap would recurse as deep as the bytes say) is refused.
TEST(TissueMap, TreeDataIsWalkedBeforeOctoMapReadsIt) {
  std::mt19937 rng(20261217);
  std::uniform_real_distribution<double> u(-0.05, 0.05);
  int cuts = 0;
  for (int k = 0; k < 20; ++k) {
    octomap::OcTree tree(0.002 + 0.001 * (k % 4));
    for (int i = 0; i < 300; ++i) {
      tree.updateNode(octomap::point3d(u(rng), u(rng), u(rng)), i % 3 != 0);  // occupied and free
    }
    tree.updateInnerOccupancy();
    std::stringstream bt, ot;
    tree.writeBinaryConst(bt);
    tree.write(ot);
    for (const bool binary : {true, false}) {
      const std::string good = binary ? bt.str() : ot.str();
      const auto read = [&](const std::string& bytes) {
        std::istringstream in(bytes);
        if (binary) {
          (void)TissueMap::ReadBinary(in, "m.bt");
        } else {
          (void)TissueMap::ReadFull(in, "m.ot");
        }
      };
      testing::internal::CaptureStderr();
      EXPECT_NO_THROW(read(good)) << k;
      EXPECT_EQ(testing::internal::GetCapturedStderr(), "") << k;
      const std::size_t data = good.find("\ndata\n") + 6;
      for (int c = 0; c < 10; ++c, ++cuts) {
        const std::size_t at = std::uniform_int_distribution<std::size_t>(data, good.size() - 1)(rng);
        testing::internal::CaptureStderr();
        try {
          read(good.substr(0, at));
          ADD_FAILURE() << "tree " << k << " cut at " << at << " of " << good.size() << " read";
        } catch (const ConfigError& e) {
          EXPECT_NE(std::string(e.what()).find(binary ? "m.bt: tree data" : "m.ot: tree data"), std::string::npos) << e.what();
        }
        EXPECT_EQ(testing::internal::GetCapturedStderr(), "") << k;
      }
    }
  }
  EXPECT_EQ(cuts, 400);
  // Every child inner, at every level: deeper than 16 levels.
  std::stringstream bt;
  octomap::OcTree one(0.01);
  one.updateNode(octomap::point3d(0, 0, 0), true);
  one.writeBinaryConst(bt);
  std::string deep = bt.str();
  deep = deep.substr(0, deep.find("\ndata\n") + 6) + std::string(200, '\xff');
  std::istringstream in(deep);
  try {
    (void)TissueMap::ReadBinary(in, "deep.bt");
    ADD_FAILURE() << "a 17-level stream read";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("deeper than OctoMap's 16 levels"), std::string::npos) << e.what();
  }
}

// A full .ot read with the sensor model continues exactly as the map it was written from: the
// same voxels flip on the same next frames (two-hit threshold, clamping), whatever the file lacks.
TEST(TissueMap, FullReadWithParamsContinuesAsTheOriginal) {
  TissueMapParams p;
  p.occupancy_threshold = 0.75;
  p.clamp_max = 0.9;
  TissueMap map(p);
  map.Integrate(PlaneCloud(0.0705), {}, Vec3::Zero());
  EXPECT_EQ(map.NumOccupiedVoxels(), 0u);  // one hit is not enough at 0.75
  std::stringstream ot;
  map.WriteFull(ot);
  TissueMap copy = TissueMap::ReadFull(ot, p);
  for (double z : {0.0705, 0.0805, 0.0805, 0.0805, 0.0805, 0.0705}) {
    std::vector<VoxelChange> a, b;
    map.Integrate(PlaneCloud(z), {}, Vec3::Zero(), &a);
    copy.Integrate(PlaneCloud(z), {}, Vec3::Zero(), &b);
    ASSERT_EQ(a.size(), b.size()) << z;
    EXPECT_EQ(map.NumOccupiedVoxels(), copy.NumOccupiedVoxels()) << z;
  }
  std::stringstream x, y;
  map.WriteFull(x);
  copy.WriteFull(y);
  EXPECT_EQ(x.str(), y.str());
  std::stringstream ot2;
  TissueMap(TissueMapParams{.resolution_m = 0.002}).WriteFull(ot2);
  EXPECT_THROW((void)TissueMap::ReadFull(ot2, p), Error);  // another resolution
}

// Real data: OctoMap's geb079.bt (a laser scan of a building, 0.08 m; ../shared/data/octomap,
// BSD licence). Every cell of a 90 × 360 map agrees with the exact traversal within 1e-4 m.
TEST(TissueMap, Geb079DepthMapMatchesExactTraversal) {
  const std::string path = std::string(TROCAR_SHARED_DATA) + "/octomap/geb079.bt";
  if (!std::filesystem::exists(path)) GTEST_SKIP() << path << " not found";
  std::ifstream in(path, std::ios::binary);
  const TissueMap map = TissueMap::ReadBinary(in);
  const auto leaves = map.OccupiedLeaves();
  ASSERT_GT(leaves.size(), 10000u);
  RaycastScene scene({.max_tool_radius_m = 0.0, .num_threads = 2});
  scene.SetVoxels(leaves);
  scene.Commit();
  // An origin in the middle of the scan, away from every occupied voxel.
  Vec3 lo = Vec3::Constant(INFINITY), hi = Vec3::Constant(-INFINITY);
  for (const auto& v : leaves) lo = lo.cwiseMin(v.centre_W), hi = hi.cwiseMax(v.centre_W);
  Vec3 origin = 0.5 * (lo + hi) + Vec3(0.013, 0.017, 0.011);
  for (int k = 0; map.IsOccupied(origin) && k < 100; ++k) origin.z() += 0.08;
  ASSERT_FALSE(map.IsOccupied(origin));
  DepthMapSpec spec;
  spec.rcm_W = origin;
  spec.axis_W = Vec3(0.3, 0.2, -1.0);
  spec.theta_max_rad = std::numbers::pi / 2;
  spec.n_theta = 90;
  spec.n_phi = 360;
  spec.r_max_m = 30.0;
  const DepthMap dm = scene.ComputeDepthMap(spec);
  int hits = 0;
  double worst = 0.0;
  for (int i = 0; i < dm.rows(); ++i) {
    for (int j = 0; j < dm.cols(); ++j) {
      const double truth =
          test::TraverseFirstOccupied(Tree(map), origin, dm.Direction_W(i, j), spec.r_max_m);
      worst = std::max(worst, std::abs(dm.at(i, j) - truth));
      ASSERT_NEAR(dm.at(i, j), truth, 1e-4) << "cell " << i << "," << j;
      hits += truth < spec.r_max_m;
    }
  }
  std::printf("[geb079] %zu leaves, %zu quads, %d of %d cells hit, worst |error| = %.2e m\n",
              leaves.size(), scene.num_quads(), hits, dm.rows() * dm.cols(), worst);
  EXPECT_GT(hits, dm.rows() * dm.cols() / 2);
}

}  // namespace
}  // namespace trocar::mapping

namespace trocar::mapping {
namespace {

// Oracle: with the whole ray cleared and no discretisation, Integrate is OctoMap's own
// insertPointCloud: the same occupied and free voxels, over frames of a slanted noisy surface.
TEST(TissueMap, WholeRayIntegrationEqualsOctomapInsertPointCloud) {
  TissueMap ours({.resolution_m = 0.001,
                  .max_range_m = 0.1,
                  .free_space = FreeSpace::kRayTraversal,
                  .clear_band_m = 0.0,
                  .discretize = false});
  octomap::OcTree ref(0.001);
  ref.setProbHit(0.7);
  ref.setProbMiss(0.4);
  ref.setClampingThresMin(0.12);
  ref.setClampingThresMax(0.8);
  std::mt19937_64 rng(7);
  std::normal_distribution<double> noise(0.0, 0.0005);
  for (int frame = 0; frame < 3; ++frame) {
    std::vector<Vec3> pts;
    octomap::Pointcloud pc;
    for (int i = 0; i < 40; ++i) {
      for (int j = 0; j < 40; ++j) {
        const double x = -0.02 + 0.001 * i, y = -0.02 + 0.001 * j;
        const Vec3 p(x, y, 0.06 + 0.3 * x + noise(rng) + (frame == 2 ? 0.005 : 0.0));
        pts.push_back(p);
        pc.push_back(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()));
      }
    }
    ours.Integrate(pts, {}, Vec3::Zero());
    ref.insertPointCloud(pc, octomap::point3d(0, 0, 0), 0.1, false, false);
  }
  std::size_t compared = 0;
  for (auto it = ref.begin_leafs(), end = ref.end_leafs(); it != end; ++it) {
    const auto* n = Tree(ours).search(it.getKey());
    ASSERT_NE(n, nullptr);
    ASSERT_FLOAT_EQ(n->getLogOdds(), it->getLogOdds());
    ++compared;
  }
  // ... and the other way round (OctoMap prunes equal siblings as it goes; we do not, so leaf counts
  // differ while every voxel agrees).
  for (auto it = Tree(ours).begin_leafs(), end = Tree(ours).end_leafs(); it != end; ++it) {
    const auto* n = ref.search(it.getKey());
    ASSERT_NE(n, nullptr);
    ASSERT_FLOAT_EQ(n->getLogOdds(), it->getLogOdds());
  }
  EXPECT_GT(compared, 10000u);
}

// Confidence-weighted hits (TissueMap::Integrate's weights), both free-space modes. Oracle:
// OctoMap's own log-odds arithmetic. Weights of 1 give exactly the unweighted map; a plane whose
// points all weigh w holds, after k frames, the log-odds k·max(w, min_hit_weight)·logit(p_hit)
// (until the clamp); the mean over a voxel's points is what counts (half its points at 1, half at 0
// weigh ½); NaN weighs 0; mismatched sizes throw.
TEST(TissueMap, ConfidenceWeightsHitsByTheMeanOfAVoxelsPoints) {
  for (const FreeSpace mode : {FreeSpace::kProjective, FreeSpace::kRayTraversal}) {
    SCOPED_TRACE(mode == FreeSpace::kProjective ? "projective" : "rays");
    const TissueMapParams p{.occupancy_threshold = 0.75, .free_space = mode};
    const auto plane = PlaneCloud(0.0805);
    const float l_hit = static_cast<float>(std::log(p.prob_hit / (1.0 - p.prob_hit)));
    TissueMap plain(p), ones(p);
    const std::vector<float> one(plane.size(), 1.0f);
    for (int k = 0; k < 3; ++k) {
      plain.Integrate(plane, {}, Vec3::Zero());
      ones.Integrate(plane, {}, Vec3::Zero(), nullptr, one);
    }
    for (const VoxelBox& v : plain.OccupiedVoxels()) {
      ASSERT_EQ(Tree(plain).search(ToOctoPoint(v.centre_W))->getLogOdds(),
                Tree(ones).search(ToOctoPoint(v.centre_W))->getLogOdds());
    }
    EXPECT_EQ(plain.NumOccupiedVoxels(), ones.NumOccupiedVoxels());
    const Vec3 probe(0.0005, 0.0005, 0.0805);
    for (const double w : {0.0, 0.1, 0.3, 0.5, 0.8}) {
      SCOPED_TRACE(w);
      TissueMap m(p);
      const std::vector<float> weights(plane.size(), static_cast<float>(w));
      const double step = std::max(w, p.min_hit_weight) * l_hit;
      const double threshold = std::log(p.occupancy_threshold / (1.0 - p.occupancy_threshold));
      const double clamp = std::log(p.clamp_max / (1.0 - p.clamp_max));
      for (int k = 1; k <= 8; ++k) {
        m.Integrate(plane, {}, Vec3::Zero(), nullptr, weights);
        const double expected = std::min(clamp, k * step);
        EXPECT_NEAR(Tree(m).search(ToOctoPoint(probe))->getLogOdds(), expected, 1e-5) << "frame " << k;
        EXPECT_EQ(m.IsOccupied(probe), expected > threshold + 1e-6) << "frame " << k;
      }
    }
    // Two points in every voxel, weights 1 and 0 (or NaN): a hit of weight ½.
    std::vector<Vec3> doubled;
    std::vector<float> mixed;
    for (const Vec3& q : plane) {
      doubled.push_back(q), mixed.push_back(1.0f);
      doubled.push_back(q + Vec3(0.0002, 0.0002, 0.0)), mixed.push_back(doubled.size() % 4 == 0 ? NAN : 0.0f);
    }
    TissueMap half(p);
    half.Integrate(doubled, {}, Vec3::Zero(), nullptr, mixed);
    EXPECT_NEAR(Tree(half).search(ToOctoPoint(probe))->getLogOdds(), 0.5 * l_hit, 1e-5);
    EXPECT_THROW(half.Integrate(plane, {}, Vec3::Zero(), nullptr, std::span<const float>(one.data(), 3)), Error);
  }
  EXPECT_THROW(TissueMap({.min_hit_weight = 0.0}), ConfigError);
  EXPECT_THROW(TissueMap({.min_hit_weight = 1.5}), ConfigError);
}

// The default band clears only near the surface: space 6 cm in front of it stays unknown.
TEST(TissueMap, ClearBandBoundsTheClearedSegment) {
  TissueMap banded({.free_space = FreeSpace::kRayTraversal, .clear_band_m = 0.04});
  TissueMap whole({.free_space = FreeSpace::kRayTraversal, .clear_band_m = 0.0});
  banded.Integrate(PlaneCloud(0.0805), {}, Vec3::Zero());
  whole.Integrate(PlaneCloud(0.0805), {}, Vec3::Zero());
  EXPECT_EQ(Tree(banded).search(0.0005, 0.0005, 0.0205), nullptr);   // unknown
  EXPECT_NE(Tree(whole).search(0.0005, 0.0005, 0.0205), nullptr);    // known free
  EXPECT_NE(Tree(banded).search(0.0005, 0.0005, 0.0505), nullptr);   // inside the band
  EXPECT_EQ(banded.NumOccupiedLeaves(), whole.NumOccupiedLeaves());
}

}  // namespace
}  // namespace trocar::mapping
