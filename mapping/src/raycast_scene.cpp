#include "trocar/mapping/raycast_scene.hpp"

#include <embree3/rtcore.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <thread>
#include <unordered_set>

#include "trocar/common/assert.hpp"
#include "trocar/mapping/internal/swept_cylinder.hpp"

namespace trocar::mapping {
namespace {

// Per-query state handed to the user-geometry callbacks: the ray in double precision and the best
// exact contact so far (Embree's own tfar is single precision).
struct QueryContext {
  RTCIntersectContext embree;  // must be first: Embree passes &embree to the callbacks
  Vec3 origin;
  Vec3 dir;
  double rho = 0.0;
  double best_t = INFINITY;
};

// Bounds are given to Embree relative to `offset` (the scene centre), as are its float rays.
struct BoxData {
  std::vector<VoxelBox> boxes;
  double inflate = 0.0;
  Vec3 offset = Vec3::Zero();
};
struct CapsuleData {
  std::vector<Capsule> capsules;
  double inflate = 0.0;
  Vec3 offset = Vec3::Zero();
};

void SetBounds(const Vec3& lo, const Vec3& hi, RTCBounds* o) {
  // Loose by one float step, never tight.
  o->lower_x = std::nextafter(static_cast<float>(lo.x()), -INFINITY);
  o->lower_y = std::nextafter(static_cast<float>(lo.y()), -INFINITY);
  o->lower_z = std::nextafter(static_cast<float>(lo.z()), -INFINITY);
  o->upper_x = std::nextafter(static_cast<float>(hi.x()), INFINITY);
  o->upper_y = std::nextafter(static_cast<float>(hi.y()), INFINITY);
  o->upper_z = std::nextafter(static_cast<float>(hi.z()), INFINITY);
}

void BoxBounds(const RTCBoundsFunctionArguments* args) {
  const auto* data = static_cast<const BoxData*>(args->geometryUserPtr);
  const VoxelBox& b = data->boxes[args->primID];
  const Vec3 h = Vec3::Constant(0.5 * b.size_m + data->inflate);
  SetBounds(b.centre_W - data->offset - h, b.centre_W - data->offset + h, args->bounds_o);
}

void CapsuleBounds(const RTCBoundsFunctionArguments* args) {
  const auto* data = static_cast<const CapsuleData*>(args->geometryUserPtr);
  const Capsule& c = data->capsules[args->primID];
  const double r = c.radius_m + data->inflate;
  const Vec3 lo = c.axis.a.cwiseMin(c.axis.b) - Vec3::Constant(r) - data->offset;
  const Vec3 hi = c.axis.a.cwiseMax(c.axis.b) + Vec3::Constant(r) - data->offset;
  SetBounds(lo, hi, args->bounds_o);
}

// Records an exact contact at t (if nearer) in the context and in Embree's ray.
void ReportHit(const RTCIntersectFunctionNArguments* args, double t) {
  auto* ctx = reinterpret_cast<QueryContext*>(args->context);
  if (!(t < ctx->best_t)) return;
  auto* rh = reinterpret_cast<RTCRayHit*>(args->rayhit);
  if (t > rh->ray.tfar) return;
  ctx->best_t = t;
  // Keep Embree's culling distance just above t, so nearer candidates are still visited.
  rh->ray.tfar = std::nextafter(static_cast<float>(t), INFINITY);
  rh->hit.geomID = args->geomID;
  rh->hit.primID = args->primID;
  rh->hit.Ng_x = rh->hit.Ng_y = rh->hit.Ng_z = 0.0f;
  rh->hit.u = rh->hit.v = 0.0f;
}

void BoxIntersect(const RTCIntersectFunctionNArguments* args) {
  if (args->N != 1 || args->valid[0] == 0) return;
  const auto* data = static_cast<const BoxData*>(args->geometryUserPtr);
  const auto* ctx = reinterpret_cast<const QueryContext*>(args->context);
  const VoxelBox& b = data->boxes[args->primID];
  const Vec3 h = Vec3::Constant(0.5 * b.size_m);
  double t0, t1, t;
  const bool hit = ctx->rho > 0.0
                       ? internal::BoxCylinderAxialRange(b.centre_W - h, b.centre_W + h, ctx->origin,
                                                         ctx->dir, ctx->rho, &t0, &t1)
                       : internal::BoxRayRange(b.centre_W - h, b.centre_W + h, ctx->origin,
                                               ctx->dir, &t0, &t1);
  if (hit && internal::ContactDepth(t0, t1, &t)) ReportHit(args, t);
}

void CapsuleIntersect(const RTCIntersectFunctionNArguments* args) {
  if (args->N != 1 || args->valid[0] == 0) return;
  const auto* data = static_cast<const CapsuleData*>(args->geometryUserPtr);
  const auto* ctx = reinterpret_cast<const QueryContext*>(args->context);
  double t0, t1, t;
  if (internal::CapsuleCylinderAxialRange(data->capsules[args->primID], ctx->origin, ctx->dir,
                                          ctx->rho, &t0, &t1) &&
      internal::ContactDepth(t0, t1, &t)) {
    ReportHit(args, t);
  }
}

void Occluded(const RTCOccludedFunctionNArguments*) {}  // occlusion queries are not used

}  // namespace

struct RaycastScene::Impl {
  RaycastSceneParams params;
  RTCDevice device = nullptr;
  RTCScene ray_scene = nullptr;   // quads (float, relative to `offset`) + capsules
  RTCScene tool_scene = nullptr;  // user cubes + capsules, inflated bounds
  Vec3 offset = Vec3::Zero();
  std::vector<VoxelBox> voxels;
  BoxData tool_boxes;
  CapsuleData ray_capsules, tool_capsules;
  std::size_t quads = 0;

  ~Impl() {
    if (ray_scene) rtcReleaseScene(ray_scene);
    if (tool_scene) rtcReleaseScene(tool_scene);
    if (device) rtcReleaseDevice(device);
  }

  void AttachCapsules(RTCScene scene, CapsuleData* data) {
    if (data->capsules.empty()) return;
    RTCGeometry g = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_USER);
    rtcSetGeometryUserPrimitiveCount(g, static_cast<unsigned>(data->capsules.size()));
    rtcSetGeometryUserData(g, data);
    rtcSetGeometryBoundsFunction(g, CapsuleBounds, nullptr);
    rtcSetGeometryIntersectFunction(g, CapsuleIntersect);
    rtcSetGeometryOccludedFunction(g, Occluded);
    rtcCommitGeometry(g);
    rtcAttachGeometry(scene, g);
    rtcReleaseGeometry(g);
  }

  double Cast(const Vec3& origin, const Vec3& dir, double max_m, double rho) const {
    QueryContext ctx;
    rtcInitIntersectContext(&ctx.embree);
    ctx.origin = origin;
    ctx.dir = dir;
    ctx.rho = rho;
    ctx.best_t = INFINITY;
    RTCRayHit rh;
    const Vec3 o = origin - offset;
    rh.ray.org_x = static_cast<float>(o.x());
    rh.ray.org_y = static_cast<float>(o.y());
    rh.ray.org_z = static_cast<float>(o.z());
    rh.ray.dir_x = static_cast<float>(dir.x());
    rh.ray.dir_y = static_cast<float>(dir.y());
    rh.ray.dir_z = static_cast<float>(dir.z());
    rh.ray.tnear = 0.0f;
    rh.ray.tfar = std::nextafter(static_cast<float>(max_m), INFINITY);
    rh.ray.mask = 0xFFFFFFFFu;
    rh.ray.flags = 0;
    rh.ray.time = 0.0f;
    rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
    rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
    if (rho > 0.0) {  // the tool scene's bounds carry the radius; its hits are all exact
      rtcIntersect1(tool_scene, &ctx.embree, &rh);
      return std::min(ctx.best_t, max_m);
    }
    rtcIntersect1(ray_scene, &ctx.embree, &rh);
    if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) return max_m;
    if (std::isfinite(ctx.best_t)) return std::min(ctx.best_t, max_m);  // a capsule (exact)
    return std::min(static_cast<double>(rh.ray.tfar), max_m);            // a quad
  }
};

RaycastScene::RaycastScene(const RaycastSceneParams& params) : impl_(std::make_unique<Impl>()) {
  TROCAR_THROW_UNLESS(params.max_tool_radius_m >= 0.0, "max_tool_radius_m=",
                      params.max_tool_radius_m);
  TROCAR_THROW_UNLESS(params.num_threads >= 0, "num_threads=", params.num_threads);
  impl_->params = params;
  impl_->device = rtcNewDevice(nullptr);
  TROCAR_THROW_UNLESS(impl_->device != nullptr, "Embree device creation failed, error=",
                      static_cast<int>(rtcGetDeviceError(nullptr)));
}

RaycastScene::~RaycastScene() = default;
RaycastScene::RaycastScene(RaycastScene&&) noexcept = default;
RaycastScene& RaycastScene::operator=(RaycastScene&&) noexcept = default;

void RaycastScene::SetVoxels(std::span<const VoxelBox> voxels) {
  impl_->voxels.assign(voxels.begin(), voxels.end());
}

void RaycastScene::SetCapsules(std::span<const Capsule> capsules) {
  impl_->ray_capsules.capsules.assign(capsules.begin(), capsules.end());
  impl_->tool_capsules.capsules.assign(capsules.begin(), capsules.end());
}

std::size_t RaycastScene::num_quads() const { return impl_->quads; }
std::size_t RaycastScene::num_voxels() const { return impl_->voxels.size(); }

void RaycastScene::Commit() {
  Impl& m = *impl_;
  if (m.ray_scene) rtcReleaseScene(m.ray_scene), m.ray_scene = nullptr;
  if (m.tool_scene) rtcReleaseScene(m.tool_scene), m.tool_scene = nullptr;

  // Offset: the centre of the voxels' bounding box, so float vertices keep their precision.
  if (!m.voxels.empty()) {
    Vec3 lo = Vec3::Constant(INFINITY), hi = Vec3::Constant(-INFINITY);
    for (const auto& v : m.voxels) lo = lo.cwiseMin(v.centre_W), hi = hi.cwiseMax(v.centre_W);
    m.offset = 0.5 * (lo + hi);
  }
  double finest = INFINITY;
  for (const auto& v : m.voxels) finest = std::min(finest, v.size_m);

  // Integer keys of the finest cubes, to drop faces shared by two of them.
  const auto key = [&](const Vec3& p) {
    const Vec3 g = (p / finest).array().floor();  // centres sit mid-cell: no rounding ties
    return (static_cast<std::uint64_t>(static_cast<std::int64_t>(g.x()) + (1 << 20)) << 42) |
           (static_cast<std::uint64_t>(static_cast<std::int64_t>(g.y()) + (1 << 20)) << 21) |
           static_cast<std::uint64_t>(static_cast<std::int64_t>(g.z()) + (1 << 20));
  };
  std::unordered_set<std::uint64_t> finest_keys;
  for (const auto& v : m.voxels) {
    if (v.size_m <= finest * (1.0 + 1e-9)) finest_keys.insert(key(v.centre_W));
  }

  std::vector<float> vertices;
  std::vector<std::uint32_t> indices;
  m.tool_boxes.boxes.clear();
  m.tool_boxes.inflate = m.params.max_tool_radius_m;
  m.tool_capsules.inflate = m.params.max_tool_radius_m;
  for (const auto& v : m.voxels) {
    const bool fine = v.size_m <= finest * (1.0 + 1e-9);
    const double h = 0.5 * v.size_m;
    bool exposed_any = false;
    for (int axis = 0; axis < 3; ++axis) {
      for (int side = -1; side <= 1; side += 2) {
        if (fine) {
          Vec3 n = v.centre_W;
          n[axis] += side * v.size_m;
          if (finest_keys.count(key(n))) continue;
        }
        exposed_any = true;
        // The face's four corners, counter-clockwise seen from outside.
        const int a1 = (axis + 1) % 3, a2 = (axis + 2) % 3;
        const double s1[4] = {-1, 1, 1, -1}, s2[4] = {-1, -1, 1, 1};
        const auto base = static_cast<std::uint32_t>(vertices.size() / 3);
        for (int q = 0; q < 4; ++q) {
          Vec3 p = v.centre_W - m.offset;
          p[axis] += side * h;
          p[a1] += (side > 0 ? s1[q] : s2[q]) * h;
          p[a2] += (side > 0 ? s2[q] : s1[q]) * h;
          vertices.insert(vertices.end(), {static_cast<float>(p.x()), static_cast<float>(p.y()),
                                           static_cast<float>(p.z())});
        }
        indices.insert(indices.end(), {base, base + 1, base + 2, base + 3});
      }
    }
    if (exposed_any) m.tool_boxes.boxes.push_back(v);
  }
  m.quads = indices.size() / 4;

  m.ray_scene = rtcNewScene(m.device);
  rtcSetSceneFlags(m.ray_scene, RTC_SCENE_FLAG_ROBUST);
  rtcSetSceneBuildQuality(m.ray_scene, RTC_BUILD_QUALITY_MEDIUM);
  if (m.quads > 0) {
    RTCGeometry g = rtcNewGeometry(m.device, RTC_GEOMETRY_TYPE_QUAD);
    auto* vb = static_cast<float*>(rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0,
                                                           RTC_FORMAT_FLOAT3, 3 * sizeof(float),
                                                           vertices.size() / 3));
    std::copy(vertices.begin(), vertices.end(), vb);
    auto* ib = static_cast<std::uint32_t*>(rtcSetNewGeometryBuffer(
        g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT4, 4 * sizeof(std::uint32_t), m.quads));
    std::copy(indices.begin(), indices.end(), ib);
    rtcCommitGeometry(g);
    rtcAttachGeometry(m.ray_scene, g);
    rtcReleaseGeometry(g);
  }
  m.ray_capsules.inflate = 0.0;
  m.ray_capsules.offset = m.tool_capsules.offset = m.tool_boxes.offset = m.offset;
  m.AttachCapsules(m.ray_scene, &m.ray_capsules);
  rtcCommitScene(m.ray_scene);

  m.tool_scene = rtcNewScene(m.device);
  rtcSetSceneFlags(m.tool_scene, RTC_SCENE_FLAG_ROBUST);
  if (!m.tool_boxes.boxes.empty()) {
    RTCGeometry g = rtcNewGeometry(m.device, RTC_GEOMETRY_TYPE_USER);
    rtcSetGeometryUserPrimitiveCount(g, static_cast<unsigned>(m.tool_boxes.boxes.size()));
    rtcSetGeometryUserData(g, &m.tool_boxes);
    rtcSetGeometryBoundsFunction(g, BoxBounds, nullptr);
    rtcSetGeometryIntersectFunction(g, BoxIntersect);
    rtcSetGeometryOccludedFunction(g, Occluded);
    rtcCommitGeometry(g);
    rtcAttachGeometry(m.tool_scene, g);
    rtcReleaseGeometry(g);
  }
  m.AttachCapsules(m.tool_scene, &m.tool_capsules);
  rtcCommitScene(m.tool_scene);
}

double RaycastScene::Cast(const Vec3& origin_W, const Vec3& dir_W, double max_m,
                          double r_tool_m) const {
  TROCAR_DEMAND(impl_->ray_scene != nullptr);
  TROCAR_DEMAND(r_tool_m <= impl_->params.max_tool_radius_m);
  return impl_->Cast(origin_W, dir_W, max_m, r_tool_m);
}

DepthMap RaycastScene::ComputeDepthMap(const DepthMapSpec& spec) const {
  TROCAR_THROW_UNLESS(spec.r_tool_m <= impl_->params.max_tool_radius_m, "r_tool_m=", spec.r_tool_m,
                      " exceeds the scene's max_tool_radius_m=", impl_->params.max_tool_radius_m);
  TROCAR_DEMAND(impl_->ray_scene != nullptr);
  DepthMap map(spec);
  const int rows = map.rows();
  int n = impl_->params.num_threads > 0 ? impl_->params.num_threads
                                         : static_cast<int>(std::thread::hardware_concurrency());
  n = std::clamp(n, 1, rows);
  const auto work = [&](int t) {
    for (int i = t; i < rows; i += n) {
      for (int j = 0; j < map.cols(); ++j) {
        map.at(i, j) = static_cast<float>(
            impl_->Cast(spec.rcm_W, map.Direction_W(i, j), spec.r_max_m, spec.r_tool_m));
      }
    }
  };
  std::vector<std::thread> threads;
  for (int t = 1; t < n; ++t) threads.emplace_back(work, t);
  work(0);
  for (auto& th : threads) th.join();
  return map;
}

}  // namespace trocar::mapping
