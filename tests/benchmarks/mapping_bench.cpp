// RCM depth maps on a 1 mm synthetic abdomen (trocar/mapping/synthetic_scenes.hpp): the Embree scene
// against OctoMap's castRay over the same 32,400 rays (90 × 360, θ_max 90°), in the same run; the
// scene build and its per-frame update; the swept-cylinder map (r_tool = 2.5 mm); integrating a
// 640 × 512 cloud (projective carving, ray traversal, OctoMap's insertPointCloud); moving a capsule;
// distances to the tissue (Embree point queries against OctoMap's dynamicEDT3D).
#include <benchmark/benchmark.h>

#include <array>
#include <cmath>
#include <string>

#include <octomap/OcTree.h>
#ifdef TROCAR_HAVE_DYNAMICEDT3D
#include <dynamicEDT3D/dynamicEDTOctomap.h>
#endif

#include "trocar/common/labels.hpp"
#include "trocar/datasets/synthetic_scene.hpp"
#include "trocar/mapping/raycast_scene.hpp"
#include "trocar/mapping/scene_snapshots.hpp"
#include "trocar/mapping/synthetic_scenes.hpp"
#include "trocar/mapping/tissue_map.hpp"

namespace {

using trocar::Vec3;
using namespace trocar::mapping;

constexpr double kRes = 0.001;
const Vec3 kTrocar = trocar::mapping::synthetic::kAbdomenTrocar;

const std::vector<Vec3>& AbdomenVoxels() {
  static const auto v = trocar::mapping::synthetic::Abdomen(kRes);
  return v;
}

const TissueMap& Abdomen() {
  static const TissueMap map = [] {
    TissueMap m({.resolution_m = kRes});
    m.MarkOccupied(AbdomenVoxels());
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
  s.rcm_W = kTrocar;
  s.axis_W = -Vec3::UnitZ();
  s.theta_max_rad = 1.5707963267948966;
  s.n_theta = 90;
  s.n_phi = 360;
  s.r_tool_m = r_tool;
  s.r_max_m = 0.3;
  return s;
}

// The scene of the depth maps: faces culled for rays from the trocar (the RCM).
RaycastScene MakeScene(bool cull, int threads) {
  RaycastSceneParams p{.max_tool_radius_m = 0.005, .num_threads = threads};
  if (cull) p.view_origin_W = kTrocar;
  RaycastScene s(p);
  s.SetVoxels(Leaves());
  s.Commit();
  return s;
}

const RaycastScene& Scene() {
  static const RaycastScene scene = MakeScene(true, 2);
  return scene;
}

void BM_DepthMap_Embree(benchmark::State& state) {
  const RaycastScene& scene = Scene();
  const auto spec = Spec(0.0);
  for (auto _ : state) benchmark::DoNotOptimize(scene.ComputeDepthMap(spec).data().data());
  // A label, not counters: the CSV reporter of scripts/bench needs the same columns in every row.
  state.SetLabel(std::to_string(Leaves().size()) + " voxels; " + std::to_string(scene.num_quads()) +
                 " quads; " + std::to_string(scene.num_chunks()) + " chunks");
}
BENCHMARK(BM_DepthMap_Embree)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_DepthMap_Embree1Thread(benchmark::State& state) {
  const RaycastScene s = MakeScene(true, 1);
  const auto spec = Spec(0.0);
  for (auto _ : state) benchmark::DoNotOptimize(s.ComputeDepthMap(spec).data().data());
}
BENCHMARK(BM_DepthMap_Embree1Thread)->Unit(benchmark::kMillisecond)->UseRealTime();

// Without the back-face culling (any origin): what the culling buys.
void BM_DepthMap_EmbreeNoCull(benchmark::State& state) {
  const RaycastScene s = MakeScene(false, 2);
  const auto spec = Spec(0.0);
  for (auto _ : state) benchmark::DoNotOptimize(s.ComputeDepthMap(spec).data().data());
  state.SetLabel(std::to_string(s.num_quads()) + " quads");
}
BENCHMARK(BM_DepthMap_EmbreeNoCull)->Unit(benchmark::kMillisecond)->UseRealTime();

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

// Building the whole scene from the map's voxels: what a frame would cost without the chunks.
void BM_SceneBuild(benchmark::State& state) {
  for (auto _ : state) benchmark::DoNotOptimize(MakeScene(true, 2).num_quads());
}
BENCHMARK(BM_SceneBuild)->Unit(benchmark::kMillisecond)->UseRealTime();

// A breathing sequence of 640 × 512 organised clouds of the abdomen seen from the trocar (a 90°
// field of view): frame k has every surface point moved along its ray by 2.5 % · sin(2πk / 80),
// ±2.5 mm at 10 cm, a breath every 4 s at 20 Hz (abdominal wall motion under insufflation is a few
// millimetres at 12–20 breaths per minute), so consecutive frames flip voxels as live tissue does.
constexpr int kPhases = 80;
const std::vector<Vec3>& BaseRays() {  // unit directions · depth, from the trocar
  static const std::vector<Vec3> rays = [] {
    std::vector<Vec3> out;
    for (int v = 0; v < 512; ++v) {
      for (int u = 0; u < 640; ++u) {
        const Vec3 d = Vec3((u - 319.5) / 320.0, (v - 255.5) / 320.0, -1.0).normalized();
        out.push_back(Scene().Cast(kTrocar, d, 0.3, 0.0) * d);
      }
    }
    return out;
  }();
  return rays;
}
void CloudAt(int frame, std::vector<Vec3>* out) {
  const double s = 1.0 + 0.025 * std::sin(2.0 * 3.141592653589793 * (frame % kPhases) / kPhases);
  out->resize(BaseRays().size());
  for (std::size_t i = 0; i < out->size(); ++i) (*out)[i] = kTrocar + s * BaseRays()[i];
}
const std::vector<Vec3>& Cloud(int frame) {
  thread_local std::vector<Vec3> cloud;
  CloudAt(frame, &cloud);
  return cloud;
}

std::string Describe(const IntegrateStats& s) {
  return std::to_string(s.points) + " pts; " + std::to_string(s.hit_voxels) + " hit; " +
         std::to_string(s.missed_voxels) + " missed; +" + std::to_string(s.became_occupied) + "/-" +
         std::to_string(s.became_free) + " voxels";
}

// One frame into the abdomen map (310k occupied voxels), the next phase of the breathing.
void IntegrateFrames(benchmark::State& state, const TissueMapParams& params) {
  TissueMap m(params);
  m.MarkOccupied(AbdomenVoxels());
  for (int k = 0; k < kPhases; k += 4) m.Integrate(Cloud(k), {}, kTrocar);  // a breath to settle
  int frame = 0;
  IntegrateStats last;
  std::vector<Vec3> cloud;
  for (auto _ : state) {
    state.PauseTiming();
    CloudAt(frame++, &cloud);
    state.ResumeTiming();
    last = m.Integrate(cloud, {}, kTrocar);
  }
  state.SetLabel(Describe(last));
}

void BM_Integrate640x512(benchmark::State& state) { IntegrateFrames(state, {.resolution_m = kRes}); }
BENCHMARK(BM_Integrate640x512)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_Integrate640x512_RayTraversal4cm(benchmark::State& state) {
  IntegrateFrames(state, {.resolution_m = kRes, .free_space = FreeSpace::kRayTraversal, .clear_band_m = 0.04});
}
BENCHMARK(BM_Integrate640x512_RayTraversal4cm)->Unit(benchmark::kMillisecond)->UseRealTime();

// The baseline: OctoMap's own insertPointCloud of the same frame (whole rays, discretised).
void BM_Octomap_InsertPointCloud640x512(benchmark::State& state) {
  octomap::OcTree tree(kRes);
  for (const Vec3& p : AbdomenVoxels()) {
    tree.updateNode(octomap::point3d(static_cast<float>(p.x()), static_cast<float>(p.y()),
                                     static_cast<float>(p.z())),
                    true, true);
  }
  octomap::Pointcloud pcs[2];
  for (int k = 0; k < 2; ++k) {  // two consecutive frames of the breathing, alternated
    for (const auto& p : Cloud(k)) {
      pcs[k].push_back(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()));
    }
  }
  const octomap::point3d o(static_cast<float>(kTrocar.x()), static_cast<float>(kTrocar.y()),
                           static_cast<float>(kTrocar.z()));
  int phase = 0;
  for (auto _ : state) {
    tree.insertPointCloud(pcs[phase], o, 0.25, false, true);
    phase ^= 1;
    benchmark::DoNotOptimize(tree.size());
  }
}
BENCHMARK(BM_Octomap_InsertPointCloud640x512)->Unit(benchmark::kMillisecond)->UseRealTime();

// A frame generator: frame k's organised cloud into *out.
using CloudFn = void (*)(int frame, std::vector<Vec3>* out);

// The timed writer step after a frame is integrated into `m`: rebuild the chunks the frame changed
// and the top levels, and publish a snapshot to the readers. `integrate_next` integrates the next
// frame into m, appending the flips (untimed). The label gives the flips and chunks per frame.
template <typename IntegrateNext>
void TimeSceneUpdates(benchmark::State& state, const TissueMap& m, const Vec3& view_origin_W,
                      IntegrateNext integrate_next) {
  RaycastScene scene({.max_tool_radius_m = 0.005, .num_threads = 2, .view_origin_W = view_origin_W});
  scene.SetVoxels(m.OccupiedVoxels());
  scene.Commit();
  SceneSnapshots snapshots;
  std::vector<VoxelChange> changes;
  std::size_t chunks = 0, flips = 0, frames = 0;
  for (auto _ : state) {
    state.PauseTiming();
    changes.clear();
    integrate_next(&changes);
    state.ResumeTiming();
    chunks += scene.ApplyVoxelChanges(changes, kRes);
    flips += changes.size();
    ++frames;
    snapshots.Publish(scene.Snapshot(), 0.0);
  }
  state.SetLabel(std::to_string(flips / std::max<std::size_t>(frames, 1)) + " flips; " +
                 std::to_string(chunks / std::max<std::size_t>(frames, 1)) + " of " +
                 std::to_string(scene.num_chunks()) + " chunks rebuilt per frame");
}

// The abdomen seen from its trocar: the map is first settled on frames 0, step, … below `settle`.
void SceneUpdateFrames(benchmark::State& state, CloudFn cloud_at, int settle, int step) {
  TissueMap m({.resolution_m = kRes});
  m.MarkOccupied(AbdomenVoxels());
  std::vector<Vec3> cloud;
  for (int k = 0; k < settle; k += step) cloud_at(k, &cloud), m.Integrate(cloud, {}, kTrocar);
  int frame = 0;
  TimeSceneUpdates(state, m, kTrocar, [&](std::vector<VoxelChange>* changes) {
    cloud_at(frame++, &cloud);
    m.Integrate(cloud, {}, kTrocar, changes);
  });
}

// The whole visible surface breathing (CloudAt).
void BM_SceneUpdateAfterFrame(benchmark::State& state) { SceneUpdateFrames(state, CloudAt, kPhases, 4); }
BENCHMARK(BM_SceneUpdateAfterFrame)->Unit(benchmark::kMillisecond)->UseRealTime();

// Only part of the surface moving: the instrument presses the top of the bladder (the surface
// within 2 cm of it) in by 0.5 mm a frame to 5 mm, then lets it back, a 20-frame cycle; the rest
// of the scene is still.
void PushedCloud(int frame, std::vector<Vec3>* out) {
  const Vec3 bladder_top(0.0, 0.0, -0.02);
  const int k = frame % 20;
  const double depth = 0.0005 * (k < 10 ? k : 20 - k);
  out->resize(BaseRays().size());
  for (std::size_t i = 0; i < out->size(); ++i) {
    const Vec3 p = kTrocar + BaseRays()[i];
    const double r = BaseRays()[i].norm();
    (*out)[i] = (p - bladder_top).norm() < 0.02 ? Vec3(kTrocar + (r + depth) / r * BaseRays()[i]) : p;
  }
}
void BM_SceneUpdateAfterLocalPush(benchmark::State& state) { SceneUpdateFrames(state, PushedCloud, 20, 1); }
BENCHMARK(BM_SceneUpdateAfterLocalPush)->Unit(benchmark::kMillisecond)->UseRealTime();

// The same writer step on frames of trocar's own default scenario (the bladder-pushing case
// study, docs/datasets.md): the left view's ground-truth depth at 640 × 512 as an organised cloud
// (instrument pixels labelled, so skipped), tissue breathing 2 mm at 0.25 Hz and two instruments
// moving, 20 frames a second. The map is built from 2 s of frames first; each timed step is the
// next frame's scene update, culled for the commanded instrument's trocar (the maps' RCM).
void BM_SceneUpdateAfterRenderedFrame(benchmark::State& state) {
  using namespace trocar::datasets;
  SyntheticRenderer renderer(DefaultScenario());
  const auto& calib = renderer.calibration();
  const double f = calib.left.K(0, 0), cx = calib.left.K(0, 2), cy = calib.left.K(1, 2);
  const Vec3 origin = renderer.T_W_C().translation();
  std::vector<Vec3> cloud;
  std::vector<PointLabel> labels;
  const auto frame_cloud = [&](long k) {
    const StereoFrame fr = renderer.Render(k, k / renderer.scenario().fps);
    cloud.clear();
    labels.clear();
    for (int v = 0; v < fr.depth_m.rows; ++v) {
      for (int u = 0; u < fr.depth_m.cols; ++u) {
        const double z = fr.depth_m.at<float>(v, u);
        const std::uint16_t l = fr.labels.at<std::uint16_t>(v, u);
        cloud.push_back(renderer.T_W_C() * Vec3((u - cx) / f * z, (v - cy) / f * z, z));
        labels.push_back(!std::isfinite(z) ? PointLabel::kInvalid
                         : l < trocar::kLabelTissue ? PointLabel::kInstrument : PointLabel::kTissue);
      }
    }
  };
  TissueMap m({.resolution_m = kRes});
  long frame = 0;
  for (; frame < 40; ++frame) frame_cloud(frame), m.Integrate(cloud, labels, origin);
  TimeSceneUpdates(state, m, renderer.scenario().instruments[0].trocar_W,
                   [&](std::vector<VoxelChange>* changes) {
                     frame_cloud(frame++);
                     m.Integrate(cloud, labels, origin, changes);
                   });
}
BENCHMARK(BM_SceneUpdateAfterRenderedFrame)->Unit(benchmark::kMillisecond)->UseRealTime();

// Moving one instrument capsule until the next map sees it: UpdateCapsules (the capsules' scene)
// and one cast that hits the moved capsule.
void BM_MoveCapsuleUntilSeen(benchmark::State& state) {
  static RaycastScene scene = MakeScene(true, 2);
  double z = 0.04;
  for (auto _ : state) {
    z = z > 0.05 ? 0.04 : z + 1e-4;
    const trocar::Capsule cap{{Vec3(-0.03, 0.0, z), Vec3(0.03, 0.0, z)}, 0.004};
    scene.UpdateCapsules({&cap, 1});
    benchmark::DoNotOptimize(scene.Cast(kTrocar, -Vec3::UnitZ(), 0.3, 0.0));
  }
}
BENCHMARK(BM_MoveCapsuleUntilSeen)->Unit(benchmark::kMicrosecond)->UseRealTime();

// Closest tissue to a 10 cm instrument inserted 4 cm from the bladder.
const trocar::Capsule kProbe{{kTrocar, Vec3(0.01, 0.0, -0.0)}, 0.0025};

void BM_DistanceToTissue(benchmark::State& state) {
  for (auto _ : state) benchmark::DoNotOptimize(Scene().DistanceToTissue(kProbe, 0.05));
}
BENCHMARK(BM_DistanceToTissue)->Unit(benchmark::kMicrosecond)->UseRealTime();

#ifdef TROCAR_HAVE_DYNAMICEDT3D
// The alternative: OctoMap's dynamicEDT3D, a dense Euclidean distance transform of the voxel
// centres (clamped at 5 cm) over the cavity's bounding box, queried along the capsule's axis at
// every voxel (distances between voxel centres: quantised, not to the cube surfaces), and its
// incremental update after a breathing frame.
struct Edt {
  octomap::OcTree tree{kRes};
  std::unique_ptr<DynamicEDTOctomap> edt;
  Edt() {
    for (const Vec3& p : AbdomenVoxels()) {
      tree.updateNode(octomap::point3d(static_cast<float>(p.x()), static_cast<float>(p.y()),
                                       static_cast<float>(p.z())),
                      true, true);
    }
    tree.updateInnerOccupancy();
    tree.enableChangeDetection(true);
    edt = std::make_unique<DynamicEDTOctomap>(0.05f, &tree, octomap::point3d(-0.125f, -0.105f, -0.085f),
                                              octomap::point3d(0.125f, 0.105f, 0.085f), false);
    edt->update();
  }
};
Edt& SharedEdt() {
  static Edt e;
  return e;
}

void BM_DynamicEdt3d_CapsuleDistance(benchmark::State& state) {
  Edt& e = SharedEdt();
  const double length = kProbe.axis.Length();
  const int n = static_cast<int>(length / kRes) + 1;
  for (auto _ : state) {
    float best = 1e9f;
    for (int k = 0; k <= n; ++k) {
      const Vec3 p = kProbe.axis.At(static_cast<double>(k) / n);
      float d;
      octomap::point3d closest;
      e.edt->getDistanceAndClosestObstacle(
          octomap::point3d(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z())), d,
          closest);
      best = std::min(best, d);
    }
    benchmark::DoNotOptimize(best);
  }
}
BENCHMARK(BM_DynamicEdt3d_CapsuleDistance)->Unit(benchmark::kMicrosecond)->UseRealTime();

void BM_DynamicEdt3d_UpdateAfterFrame(benchmark::State& state) {
  Edt& e = SharedEdt();
  TissueMap m({.resolution_m = kRes});
  m.MarkOccupied(AbdomenVoxels());
  for (int k = 0; k < kPhases; k += 4) m.Integrate(Cloud(k), {}, kTrocar);
  std::vector<VoxelChange> changes;
  int phase = 0;
  for (auto _ : state) {
    state.PauseTiming();
    changes.clear();
    m.Integrate(Cloud(phase++), {}, kTrocar, &changes);
    for (const VoxelChange& c : changes) {
      e.tree.updateNode(octomap::point3d(static_cast<float>(c.centre_W.x()), static_cast<float>(c.centre_W.y()),
                                         static_cast<float>(c.centre_W.z())),
                        c.occupied ? 10.0f : -10.0f, true);  // saturate: a flip in this tree too
    }
    state.ResumeTiming();
    e.edt->update();
  }
  state.SetLabel(std::to_string(changes.size()) + " flips");
}
BENCHMARK(BM_DynamicEdt3d_UpdateAfterFrame)->Unit(benchmark::kMillisecond)->UseRealTime();
#endif

}  // namespace

BENCHMARK_MAIN();
