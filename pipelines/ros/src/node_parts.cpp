#include "node_parts.hpp"

#include <chrono>
#include <cmath>
#include <condition_variable>
#include <mutex>
#include <sstream>
#include <unordered_set>

#include "trocar/datasets/simulated_endoscope.hpp"
#include "trocar/runtime/task.hpp"
#include "trocar/control/world.hpp"
#include "trocar/control/world_model.hpp"
#include "trocar/datasets/synthetic_scene.hpp"
#include "trocar/mapping/raycast_scene.hpp"
#include "trocar/mapping/tissue_map.hpp"

namespace trocar::roslink {
namespace {

using Clock = std::chrono::steady_clock;

// The closed loop's front end (runtime::FrontEndOptions): the nodes run the same set-up.
const runtime::FrontEndOptions kFrontEnd{};

}  // namespace

// ---- the simulated endoscope ----

struct SimEndoscopeModel::Impl {
  explicit Impl(const datasets::Scenario& sc) : fps(sc.fps), camera(sc) {}
  double fps;
  datasets::SimulatedEndoscope camera;
};

SimEndoscopeModel::SimEndoscopeModel(int width)
    : impl_(std::make_unique<Impl>(datasets::RenderedScenario(datasets::DefaultScenario(), width))) {}
SimEndoscopeModel::~SimEndoscopeModel() = default;

SimEndoscopeModel::Shot SimEndoscopeModel::Capture(long index, double t_s, const Vec3& tip_W) {
  datasets::SimulatedEndoscope::Shot s = impl_->camera.Capture(index, t_s, tip_W);
  return {s.frame.left, s.frame.right, s.truth.clearance_instruments_m, s.truth.clearance_tissue_m};
}
StereoCalibration SimEndoscopeModel::calibration() const { return impl_->camera.renderer().calibration(); }
Pose3 SimEndoscopeModel::T_W_C() const { return impl_->camera.renderer().T_W_C(); }
Vec3 SimEndoscopeModel::first_tip_W() const { return impl_->camera.first_tip_W(); }
double SimEndoscopeModel::fps() const { return impl_->fps; }

// ---- the perception–mapping front end ----

struct PerceptionModel::Impl {
  Impl(const StereoCalibration& calib, const Pose3& T_W_C, int width, const runtime::CommandedTask& task)
      : world(calib, T_W_C, runtime::FrontEndParams(FrontEnd(width), task)), trocar_W(task.trocar_W),
        shaft_radius_m(task.shaft_radius_m),
        spec(runtime::CommandedDepthMapSpec(runtime::TaskParamsFor(task, kFrontEnd.map_resolution_m), task)) {
    spec.Validate();
  }
  static runtime::FrontEndOptions FrontEnd(int width) {
    runtime::FrontEndOptions o = kFrontEnd;
    o.working_width = width;
    return o;
  }
  static runtime::CommandedTask TaskOf(const Vec3& trocar, const Vec3& goal) {
    runtime::CommandedTask t = runtime::TaskFromScenario(datasets::DefaultScenario(), "scenario");
    t.trocar_W = trocar;
    t.task.goal_W = goal;
    return t;
  }
  control::WorldModel world;
  control::WorldMailbox mailbox;
  Vec3 trocar_W;
  double shaft_radius_m = 0.0;
  mapping::DepthMapSpec spec;
};

PerceptionModel::PerceptionModel(const StereoCalibration& calib, const Pose3& T_W_C, int working_width,
                                 const Vec3& trocar_W, const Vec3& goal_W)
    : impl_(std::make_unique<Impl>(calib, T_W_C, working_width, Impl::TaskOf(trocar_W, goal_W))) {}
PerceptionModel::~PerceptionModel() = default;

PerceptionOutput PerceptionModel::Process(const cv::Mat& left, const cv::Mat& right, double stamp_s,
                                          const Vec3& commanded_tip_W, bool with_rcm_depth_map) {
  Impl& m = *impl_;
  const control::WorldModelReport rep =
      m.world.Process(left, right, stamp_s, Capsule{{m.trocar_W, commanded_tip_W}, m.shaft_radius_m}, &m.mailbox);
  PerceptionOutput out;
  out.total_ms = rep.timings.total_ms;
  out.instruments_detected = rep.instruments_detected;
  out.depth_m = m.world.last_depth().depth_m;
  const std::shared_ptr<const control::WorldSnapshot> w = m.mailbox.Latest();
  out.tracks = w->instruments;
  if (rep.voxels_flipped > 0 || w->version == 1) {
    std::ostringstream data;
    m.world.tissue_map().WriteBinaryData(data);
    out.map_data = data.str();
    out.map_resolution_m = m.world.tissue_map().resolution_m();
    for (const mapping::VoxelBox& v : m.world.tissue_map().OccupiedVoxels()) out.occupied_centres_W.push_back(v.centre_W);
  }
  if (with_rcm_depth_map) {
    const mapping::DepthMap dm = w->scene->ComputeDepthMap(m.spec);
    out.rcm_depth_m = cv::Mat(dm.rows(), dm.cols(), CV_32F, const_cast<float*>(dm.data().data())).clone();
  }
  return out;
}

void PerceptionModel::RunSelfCheck() { impl_->world.RunSelfCheck(); }

// ---- the planner's world from topics ----

struct TopicWorld::Impl {
  Impl(double r, const Vec3& origin) {
    params.max_tool_radius_m = r;
    params.view_origin_W = origin;
  }
  mapping::RaycastSceneParams params;
  std::unique_ptr<mapping::RaycastScene> scene;
  std::unordered_set<std::uint64_t> voxels;  // the occupied finest voxels of the last map
  std::vector<Capsule> capsules;
  std::vector<double> update_ms;
  std::size_t voxel_count = 0;
  std::string map_data;  // the last map as given (its .bt is made once, at the end)
  double map_resolution_m = 0.0;
  control::WorldMailbox mailbox;
  std::uint64_t version = 0;
  Clock::time_point t0 = Clock::now();
  mutable std::mutex mu;  // version, t0 and the last map against the planner thread's reads
  mutable std::condition_variable cv;
};

namespace {

// 21 bits per signed voxel index: ±1 048 575 voxels, ±2 km at 2 mm.
std::uint64_t Key(const Vec3& c, double res) {
  const auto k = [res](double x) { return static_cast<std::uint64_t>(std::llround(std::floor(x / res)) + (1 << 20)) & 0x1FFFFF; };
  return k(c.x()) | k(c.y()) << 21 | k(c.z()) << 42;
}

Vec3 Centre(std::uint64_t key, double res) {
  const auto c = [res](std::uint64_t v) { return (static_cast<double>(static_cast<long long>(v & 0x1FFFFF) - (1 << 20)) + 0.5) * res; };
  return {c(key), c(key >> 21), c(key >> 42)};
}

}  // namespace

TopicWorld::TopicWorld(double max_tool_radius_m, const Vec3& view_origin_W)
    : impl_(std::make_unique<Impl>(max_tool_radius_m, view_origin_W)) {}
TopicWorld::~TopicWorld() = default;

void TopicWorld::SetTissueMap(const std::string& data, double resolution_m) {
  Impl& m = *impl_;
  const auto t0 = Clock::now();
  std::istringstream in(data);
  const mapping::TissueMap map = mapping::TissueMap::ReadBinaryData(in, resolution_m);
  const double res = map.resolution_m();
  std::unordered_set<std::uint64_t> now;
  const std::vector<mapping::VoxelBox> boxes = map.OccupiedVoxels();
  now.reserve(boxes.size());
  for (const mapping::VoxelBox& b : boxes) now.insert(Key(b.centre_W, res));
  if (!m.scene || res != m.map_resolution_m) {  // (map_resolution_m: written by this thread only)
    m.scene = std::make_unique<mapping::RaycastScene>(m.params);
    m.scene->SetVoxels(boxes);
    m.scene->SetCapsules(m.capsules);
    m.scene->Commit();
  } else {
    std::vector<mapping::VoxelChange> changes;
    for (std::uint64_t k : now) {
      if (!m.voxels.count(k)) changes.push_back({Centre(k, res), true});
    }
    for (std::uint64_t k : m.voxels) {
      if (!now.count(k)) changes.push_back({Centre(k, res), false});
    }
    if (!changes.empty()) m.scene->ApplyVoxelChanges(changes, res);
  }
  m.voxels = std::move(now);
  std::lock_guard<std::mutex> lock(m.mu);
  m.map_data = data;
  m.map_resolution_m = resolution_m;
  m.voxel_count = m.voxels.size();
  m.update_ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
}

std::vector<double> TopicWorld::map_update_ms() const {
  std::lock_guard<std::mutex> lock(impl_->mu);
  return impl_->update_ms;
}

std::size_t TopicWorld::voxels() const {
  std::lock_guard<std::mutex> lock(impl_->mu);
  return impl_->voxel_count;
}

void TopicWorld::SetInstruments(std::vector<mapping::InstrumentTrack> tracks, double age_s) {
  Impl& m = *impl_;
  if (!m.scene) return;
  m.capsules.clear();
  for (const mapping::InstrumentTrack& t : tracks) m.capsules.push_back(t.capsule());
  m.scene->UpdateCapsules(m.capsules);
  auto w = std::make_shared<control::WorldSnapshot>();
  w->scene = m.scene->Snapshot();
  {
    std::lock_guard<std::mutex> lock(m.mu);
    w->stamp_s = std::chrono::duration<double>(Clock::now() - m.t0).count() - std::max(0.0, age_s);
    w->version = ++m.version;
  }
  for (mapping::InstrumentTrack& t : tracks) t.stamp_s = w->stamp_s;
  w->instruments = std::move(tracks);
  m.mailbox.Publish(std::move(w));
  m.cv.notify_all();
}

void TopicWorld::StartClock() {
  std::lock_guard<std::mutex> lock(impl_->mu);
  impl_->t0 = Clock::now();
}

bool TopicWorld::WaitForWorld(double timeout_s) const {
  std::unique_lock<std::mutex> lock(impl_->mu);
  return impl_->cv.wait_for(lock, std::chrono::duration<double>(timeout_s), [this] { return impl_->version > 0; });
}

control::WorldMailbox* TopicWorld::mailbox() { return &impl_->mailbox; }

std::string TopicWorld::last_map_bt() const {
  std::string data;
  double res = 0.0;
  {
    std::lock_guard<std::mutex> lock(impl_->mu);
    data = impl_->map_data;
    res = impl_->map_resolution_m;
  }
  if (data.empty()) return {};
  std::istringstream in(data);
  std::ostringstream bt;
  mapping::TissueMap::ReadBinaryData(in, res).WriteBinary(bt);
  return bt.str();
}

long TopicWorld::snapshots() const {
  std::lock_guard<std::mutex> lock(impl_->mu);
  return static_cast<long>(impl_->version);
}

}  // namespace trocar::roslink
