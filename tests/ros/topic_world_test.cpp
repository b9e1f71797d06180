// The planner node's world from the perception node's topics (roslink::TopicWorld): a sequence of
// tissue maps, each applied as the voxels that flipped since the previous one, must give the depth
// maps of a scene built from scratch from that map with the same capsules; the snapshots carry the
// tracks with stamps on the planner's clock. And the map's binary stream (what an
// octomap_msgs/Octomap carries) reads back to the same occupancy as OctoMap's `.bt` file.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <set>
#include <sstream>
#include <thread>

#include "node_parts.hpp"
#include "trocar/control/world.hpp"
#include "trocar/mapping/raycast_scene.hpp"
#include "trocar/mapping/synthetic_scenes.hpp"
#include "trocar/mapping/tissue_map.hpp"

namespace trocar::roslink {
namespace {

using mapping::DepthMap;
using mapping::RaycastScene;
using mapping::TissueMap;

constexpr double kRes = 0.002;

// A slab with a bump that moves between maps (a few hundred voxels flip each time).
TissueMap MapAt(const Vec3& bump, std::mt19937& rng) {
  TissueMap map({.resolution_m = kRes});
  map.MarkOccupied(mapping::synthetic::Slab(kRes, 0.10, 0.004, 0.06));
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<Vec3> pts;
  for (int i = 0; i < 3000; ++i) {
    const Vec3 d = Vec3(u(rng), u(rng), u(rng)).normalized();
    if (d.z() < 0) pts.push_back(bump + 0.012 * d);
  }
  map.MarkOccupied(pts);
  return map;
}

mapping::DepthMapSpec Spec(double r_tool) {
  mapping::DepthMapSpec s;
  s.rcm_W = Vec3::Zero();
  s.axis_W = Vec3::UnitZ();
  s.theta_max_rad = 0.9;
  s.n_theta = 30;
  s.n_phi = 90;
  s.r_max_m = 0.2;
  s.r_tool_m = r_tool;
  return s;
}

double MaxDifference(const DepthMap& a, const DepthMap& b) {
  double d = 0.0;
  for (std::size_t i = 0; i < a.data().size(); ++i) d = std::max(d, double(std::abs(a.data()[i] - b.data()[i])));
  return d;
}

std::string Data(const TissueMap& map) {
  std::ostringstream out;
  map.WriteBinaryData(out);
  return out.str();
}

std::set<std::tuple<long, long, long>> Keys(const TissueMap& map) {
  std::set<std::tuple<long, long, long>> s;
  for (const mapping::VoxelBox& b : map.OccupiedVoxels()) {
    s.insert({std::lround(std::floor(b.centre_W.x() / kRes)), std::lround(std::floor(b.centre_W.y() / kRes)),
              std::lround(std::floor(b.centre_W.z() / kRes))});
  }
  return s;
}

TEST(TopicWorld, IncrementalMapsGiveTheDepthMapsOfFullRebuilds) {
  std::mt19937 rng(21);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  TopicWorld world(0.003, Vec3::Zero());
  EXPECT_FALSE(world.WaitForWorld(0.01));
  world.SetInstruments({}, 0.0);  // before a map: nothing to publish
  EXPECT_EQ(world.snapshots(), 0);
  world.StartClock();
  Vec3 bump(0.0, 0.0, 0.10);
  std::set<std::tuple<long, long, long>> last_keys;
  for (int k = 0; k < 10; ++k) {
    bump += Vec3(0.006 * u(rng), 0.006 * u(rng), 0.0);
    const TissueMap map = MapAt(bump, rng);
    world.SetTissueMap(Data(map), kRes);
    last_keys = Keys(map);
    std::vector<mapping::InstrumentTrack> tracks(2);
    std::vector<Capsule> capsules;
    for (std::size_t i = 0; i < tracks.size(); ++i) {
      tracks[i].id = static_cast<int>(i);
      tracks[i].rcm_W = Vec3(0.05 * u(rng), 0.05 * u(rng), 0.0);
      tracks[i].tip_W = Vec3(0.04 * u(rng), 0.04 * u(rng), 0.07 + 0.01 * u(rng));
      tracks[i].radius_m = 0.0025;
      capsules.push_back(tracks[i].capsule());
    }
    world.SetInstruments(tracks, 0.02);
    ASSERT_TRUE(world.WaitForWorld(1.0));
    const auto w = world.mailbox()->Latest();
    ASSERT_TRUE(w && w->scene);
    EXPECT_EQ(w->version, static_cast<std::uint64_t>(k + 1));
    ASSERT_EQ(w->instruments.size(), tracks.size());
    EXPECT_EQ(w->instruments[1].tip_W, tracks[1].tip_W);
    EXPECT_LT(w->stamp_s, 60.0);  // on the planner's clock (seconds since StartClock), 20 ms back
    EXPECT_DOUBLE_EQ(w->instruments[0].stamp_s, w->stamp_s);
    RaycastScene full({.max_tool_radius_m = 0.003, .view_origin_W = Vec3::Zero()});
    full.SetVoxels(map.OccupiedVoxels());
    full.SetCapsules(capsules);
    full.Commit();
    for (double r_tool : {0.0, 0.002}) {
      EXPECT_LE(MaxDifference(w->scene->ComputeDepthMap(Spec(r_tool)), full.ComputeDepthMap(Spec(r_tool))), 1e-6)
          << "map " << k << ", r_tool " << r_tool;
    }
  }
  // The last map back as a .bt has the last map's voxels.
  std::istringstream bt(world.last_map_bt());
  EXPECT_EQ(Keys(TissueMap::ReadBinary(bt)), last_keys);
}

TEST(TopicWorld, BinaryDataReadsBackAsTheBtFileDoes) {
  std::mt19937 rng(3);
  const TissueMap map = MapAt(Vec3(0.01, -0.01, 0.1), rng);
  std::istringstream data(Data(map));
  const TissueMap back = TissueMap::ReadBinaryData(data, kRes);
  std::ostringstream bt;
  map.WriteBinary(bt);
  std::istringstream bt_in(bt.str());
  EXPECT_EQ(Keys(back), Keys(TissueMap::ReadBinary(bt_in)));
  EXPECT_EQ(Keys(back), Keys(map));
  EXPECT_GT(Keys(back).size(), 1000u);
  std::istringstream garbage("not an octree");
  EXPECT_THROW(TissueMap::ReadBinaryData(garbage, kRes), Error);
  std::istringstream again(Data(map));
  EXPECT_THROW(TissueMap::ReadBinaryData(again, 0.0), Error);
}

}  // namespace
}  // namespace trocar::roslink
