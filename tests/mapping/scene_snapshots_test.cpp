#include "trocar/mapping/scene_snapshots.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <future>
#include <thread>
#include <vector>

#include "trocar/mapping/synthetic_scenes.hpp"
#include "trocar/mapping/tissue_map.hpp"

namespace trocar::mapping {
namespace {

// A writer publishes 300 snapshots, each with the instrument capsule one step closer; two readers
// cast against whatever is latest. Every read must see one whole snapshot: the depth its own
// version implies (never a mix of two), and versions never go backwards for a reader.
TEST(SceneSnapshots, ReadersSeeWholeSnapshotsWhileTheWriterPublishes) {
  TissueMap map({.resolution_m = 0.001});
  map.MarkOccupied(synthetic::Slab(0.001, 0.15, 0.002, 0.05));
  RaycastScene base({.max_tool_radius_m = 0.003, .num_threads = 1});
  base.SetVoxels(map.OccupiedLeaves());
  base.Commit();

  const auto capsule_at = [](std::uint64_t v) {
    const double z = 0.12 - 0.0002 * static_cast<double>(v);
    return Capsule{{Vec3(-0.03, 0.0, z), Vec3(0.03, 0.0, z)}, 0.002};
  };
  SceneSnapshots snapshots;
  std::atomic<bool> done{false};
  std::atomic<long> reads{0}, bad{0};
  const auto reader = [&] {
    std::uint64_t last = 0;
    while (!done.load()) {
      const auto snap = snapshots.Latest();
      if (!snap) continue;
      const double d = snap->scene->Cast(Vec3::Zero(), Vec3::UnitZ(), 0.3, 0.0);
      const Capsule c = capsule_at(snap->version);
      if (std::abs(d - (c.axis.a.z() - c.radius_m)) > 1e-9 || snap->version < last) ++bad;
      // The tool scene of the same snapshot agrees: a 1 mm cylinder meets the capsule's lowest
      // line (y = 0, under the z axis) at the same depth.
      if (std::abs(snap->scene->Cast(Vec3::Zero(), Vec3::UnitZ(), 0.3, 0.001) -
                   (c.axis.a.z() - c.radius_m)) > 1e-9) {
        ++bad;
      }
      last = snap->version;
      ++reads;
    }
  };
  std::thread r1(reader), r2(reader);
  for (std::uint64_t v = 1; v <= 300; ++v) {
    const Capsule c = capsule_at(v);
    const std::uint64_t got = snapshots.Publish(base.WithCapsules({&c, 1}), 0.05 * static_cast<double>(v));
    ASSERT_EQ(got, v);
  }
  // Let the readers see the last one.
  while (reads.load() < 1000) std::this_thread::yield();
  done = true;
  r1.join();
  r2.join();
  EXPECT_EQ(bad.load(), 0);
  EXPECT_GT(reads.load(), 1000);
  // The base scene is untouched by WithCapsules: no capsule in it.
  EXPECT_NEAR(base.Cast(Vec3::Zero(), Vec3::UnitZ(), 0.3, 0.0), 0.15, 1e-6);
}

// Two threads use the process-wide worker pool at once, as the planner's map thread (depth maps)
// and a scene update (ApplyVoxelChanges on another thread) do: every map must equal the one
// computed alone, bit for bit, and both threads must finish. The pool once let a second caller
// overwrite the running job's state, which deadlocked both (seen in trocar_planner_node); a
// deadlock here ends the test binary after 120 s rather than hanging CTest.
TEST(SceneSnapshots, ConcurrentMapsAndUpdatesShareTheWorkerPool) {
  TissueMap map({.resolution_m = 0.002});
  map.MarkOccupied(synthetic::Slab(0.002, 0.10, 0.004, 0.08));
  DepthMapSpec spec;
  spec.rcm_W = Vec3::Zero();
  spec.axis_W = Vec3::UnitZ();
  spec.theta_max_rad = 0.8;
  spec.n_theta = 20;
  spec.n_phi = 60;
  spec.r_max_m = 0.2;
  spec.r_tool_m = 0.002;
  RaycastScene a({.max_tool_radius_m = 0.003, .num_threads = 4});
  a.SetVoxels(map.OccupiedVoxels());
  a.Commit();
  const DepthMap reference = a.ComputeDepthMap(spec);
  RaycastScene b({.max_tool_radius_m = 0.003, .num_threads = 4});
  b.SetVoxels(map.OccupiedVoxels());
  b.Commit();
  // b toggles a 10 × 10 patch of voxels just above the slab (and back), so its maps alternate.
  std::vector<VoxelChange> on, off;
  for (int i = 0; i < 10; ++i) {
    for (int j = 0; j < 10; ++j) {
      const Vec3 c(0.001 + 0.002 * i, 0.001 + 0.002 * j, 0.095);
      on.push_back({c, true});
      off.push_back({c, false});
    }
  }
  std::atomic<long> bad{0};
  auto maps = std::async(std::launch::async, [&] {
    for (int k = 0; k < 200; ++k) bad += a.ComputeDepthMap(spec).data() != reference.data();
  });
  auto updates = std::async(std::launch::async, [&] {
    for (int k = 0; k < 200; ++k) {
      b.ApplyVoxelChanges(k % 2 == 0 ? on : off, 0.002);
      (void)b.ComputeDepthMap(spec);
    }
    b.ApplyVoxelChanges(off, 0.002);
    bad += b.ComputeDepthMap(spec).data() != reference.data();
  });
  for (auto* f : {&maps, &updates}) {
    if (f->wait_for(std::chrono::seconds(120)) != std::future_status::ready) {
      std::fprintf(stderr, "ConcurrentMapsAndUpdatesShareTheWorkerPool: deadlocked\n");
      std::_Exit(1);
    }
  }
  EXPECT_EQ(bad.load(), 0);
}

}  // namespace
}  // namespace trocar::mapping
