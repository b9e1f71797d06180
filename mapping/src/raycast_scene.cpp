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
// Rays are cast one at a time (N = 1) or in packets of up to 16 sharing one origin; lane i of a
// packet is lane i here.
constexpr int kPacket = 16;
struct QueryContext {
  RTCIntersectContext embree;  // must be first: Embree passes &embree to the callbacks
  Vec3 origin;
  Vec3 dir[kPacket];
  double rho = 0.0;
  double best_t[kPacket];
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

// Records an exact contact at t for lane i (if nearer) in the context and in Embree's ray.
void ReportHit(const RTCIntersectFunctionNArguments* args, unsigned i, double t) {
  auto* ctx = reinterpret_cast<QueryContext*>(args->context);
  if (!(t < ctx->best_t[i])) return;
  RTCRayN* ray = RTCRayHitN_RayN(args->rayhit, args->N);
  RTCHitN* hit = RTCRayHitN_HitN(args->rayhit, args->N);
  float& tfar = RTCRayN_tfar(ray, args->N, i);
  if (t > tfar) return;
  ctx->best_t[i] = t;
  // Keep Embree's culling distance just above t, so nearer candidates are still visited.
  tfar = std::nextafter(static_cast<float>(t), INFINITY);
  RTCHitN_geomID(hit, args->N, i) = args->geomID;
  RTCHitN_primID(hit, args->N, i) = args->primID;
  RTCHitN_instID(hit, args->N, i, 0) = RTC_INVALID_GEOMETRY_ID;
  RTCHitN_Ng_x(hit, args->N, i) = RTCHitN_Ng_y(hit, args->N, i) = RTCHitN_Ng_z(hit, args->N, i) = 0.0f;
  RTCHitN_u(hit, args->N, i) = RTCHitN_v(hit, args->N, i) = 0.0f;
}

void BoxIntersect(const RTCIntersectFunctionNArguments* args) {
  const auto* data = static_cast<const BoxData*>(args->geometryUserPtr);
  const auto* ctx = reinterpret_cast<const QueryContext*>(args->context);
  const VoxelBox& b = data->boxes[args->primID];
  const Vec3 h = Vec3::Constant(0.5 * b.size_m);
  const double reach = ctx->rho + 0.8660254037844387 * b.size_m;  // ρ + half the diagonal
  for (unsigned i = 0; i < args->N; ++i) {
    if (args->valid[i] == 0) continue;
    const Vec3& u = ctx->dir[i];
    // Cheap rejections: the cube's bounding sphere misses the cylinder, or lies beyond the best.
    const Vec3 w = b.centre_W - ctx->origin;
    const double ax = w.dot(u);
    if (ax - reach > ctx->best_t[i] || ax < -reach || (w - ax * u).squaredNorm() > reach * reach) {
      continue;
    }
    double t0, t1, t;
    const bool hit = ctx->rho > 0.0
                         ? internal::BoxCylinderAxialRange(b.centre_W - h, b.centre_W + h,
                                                           ctx->origin, u, ctx->rho, &t0, &t1)
                         : internal::BoxRayRange(b.centre_W - h, b.centre_W + h, ctx->origin, u,
                                                 &t0, &t1);
    if (hit && internal::ContactDepth(t0, t1, &t)) ReportHit(args, i, t);
  }
}

void CapsuleIntersect(const RTCIntersectFunctionNArguments* args) {
  const auto* data = static_cast<const CapsuleData*>(args->geometryUserPtr);
  const auto* ctx = reinterpret_cast<const QueryContext*>(args->context);
  for (unsigned i = 0; i < args->N; ++i) {
    if (args->valid[i] == 0) continue;
    double t0, t1, t;
    if (internal::CapsuleCylinderAxialRange(data->capsules[args->primID], ctx->origin, ctx->dir[i],
                                            ctx->rho, &t0, &t1) &&
        internal::ContactDepth(t0, t1, &t)) {
      ReportHit(args, i, t);
    }
  }
}

void Occluded(const RTCOccludedFunctionNArguments*) {}  // occlusion queries are not used

// One Embree device for the process (Embree's advice: each device has its own task scheduler
// threads); every scene holds a reference.
RTCDevice SharedDevice() {
  static const RTCDevice device = rtcNewDevice(nullptr);
  if (device != nullptr) rtcRetainDevice(device);
  return device;
}

// Distance from a point to a box (0 inside).
double PointBoxDistance(const Vec3& p, const Vec3& lo, const Vec3& hi, Vec3* closest) {
  *closest = p.cwiseMax(lo).cwiseMin(hi);
  return (p - *closest).norm();
}

// Exact distance from segment [a, b] to a box: the point-to-box distance is convex along the
// segment, so golden-section search converges to the global minimum.
double SegmentBoxDistance(const Vec3& a, const Vec3& b, const Vec3& lo, const Vec3& hi,
                          Vec3* on_segment, Vec3* on_box) {
  const auto f = [&](double s) {
    Vec3 c;
    return PointBoxDistance(a + s * (b - a), lo, hi, &c);
  };
  double l = 0.0, h = 1.0;
  const double g = 0.6180339887498949;
  double x1 = h - g * (h - l), x2 = l + g * (h - l), f1 = f(x1), f2 = f(x2);
  for (int it = 0; it < 60; ++it) {
    if (f1 <= f2) {
      h = x2, x2 = x1, f2 = f1, x1 = h - g * (h - l), f1 = f(x1);
    } else {
      l = x1, x1 = x2, f1 = f2, x2 = l + g * (h - l), f2 = f(x2);
    }
  }
  double best_s = 0.5 * (l + h), best = f(best_s);
  for (double s : {0.0, 1.0}) {
    const double v = f(s);
    if (v < best) best = v, best_s = s;
  }
  *on_segment = a + best_s * (b - a);
  PointBoxDistance(*on_segment, lo, hi, on_box);
  return best;
}

// State of one piece's point query (rtcPointQuery's user pointer).
struct DistanceQuery {
  const BoxData* boxes = nullptr;
  Vec3 a, b;              // the piece of the capsule axis, world frame
  double half_length = 0.0;
  double best = INFINITY;  // best axis-to-cube distance over all pieces so far
  Vec3 axis_point, tissue_point;
};

bool BoxPointQuery(RTCPointQueryFunctionArguments* args) {
  auto* q = static_cast<DistanceQuery*>(args->userPtr);
  const VoxelBox& box = q->boxes->boxes[args->primID];
  const Vec3 h = Vec3::Constant(0.5 * box.size_m);
  Vec3 on_axis, on_box;
  const double d = SegmentBoxDistance(q->a, q->b, box.centre_W - h, box.centre_W + h, &on_axis, &on_box);
  if (!(d < q->best)) return false;
  q->best = d;
  q->axis_point = on_axis;
  q->tissue_point = on_box;
  // Every cube nearer to the piece than d lies within half its length + d of its midpoint.
  args->query->radius = std::nextafter(static_cast<float>(q->half_length + d), INFINITY);
  return true;
}

}  // namespace

struct RaycastScene::Impl {
  RaycastSceneParams params;
  RTCDevice device = nullptr;
  // Voxel scenes, rebuilt when the voxels change; top-level scenes instance them beside the
  // capsules, so that moving a capsule rebuilds only a two-object top level.
  RTCScene voxel_ray_scene = nullptr;   // quads (float, relative to `offset`)
  RTCScene voxel_tool_scene = nullptr;  // user cubes, bounds inflated by max_tool_radius_m
  RTCScene ray_scene = nullptr;         // instance(voxel_ray_scene) + capsules
  RTCScene tool_scene = nullptr;        // instance(voxel_tool_scene) + capsules
  Vec3 offset = Vec3::Zero();
  std::vector<VoxelBox> voxels;
  // Shared with every scene made by WithCapsules() from this one (their voxel scenes point at it).
  std::shared_ptr<BoxData> tool_boxes = std::make_shared<BoxData>();
  CapsuleData ray_capsules, tool_capsules;
  std::size_t quads = 0;
  std::size_t num_voxels = 0;

  ~Impl() {
    for (RTCScene sc : {ray_scene, tool_scene, voxel_ray_scene, voxel_tool_scene}) {
      if (sc) rtcReleaseScene(sc);
    }
    if (device) rtcReleaseDevice(device);
  }

  // A top-level scene: the voxel scene as an identity instance, and the capsules.
  RTCScene BuildTop(RTCScene voxel_scene, CapsuleData* capsules) {
    RTCScene top = rtcNewScene(device);
    rtcSetSceneBuildQuality(top, RTC_BUILD_QUALITY_LOW);
    RTCGeometry inst = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_INSTANCE);
    rtcSetGeometryInstancedScene(inst, voxel_scene);
    const float identity[12] = {1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0};
    rtcSetGeometryTransform(inst, 0, RTC_FORMAT_FLOAT3X4_COLUMN_MAJOR, identity);
    rtcCommitGeometry(inst);
    rtcAttachGeometry(top, inst);
    rtcReleaseGeometry(inst);
    AttachCapsules(top, capsules);
    rtcCommitScene(top);
    return top;
  }

  void CommitTop() {
    if (ray_scene) rtcReleaseScene(ray_scene);
    if (tool_scene) rtcReleaseScene(tool_scene);
    ray_capsules.offset = tool_capsules.offset = offset;
    ray_capsules.inflate = 0.0;
    tool_capsules.inflate = params.max_tool_radius_m;
    ray_scene = BuildTop(voxel_ray_scene, &ray_capsules);
    tool_scene = BuildTop(voxel_tool_scene, &tool_capsules);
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

  // Casts n ≤ 16 rays from one origin; depth[i] as RaycastScene::Cast defines it. With ρ > 0 the
  // centre ray through the quads goes first: it cannot be deeper than the first contact of the
  // cylinder around it, so it bounds the tool scene's search.
  void CastPacket(const Vec3& origin, const Vec3* dirs, int n, double max_m, double rho,
                  double* depth) const {
    if (rho > 0.0) {
      double bound[kPacket];
      CastPacket(origin, dirs, n, max_m, 0.0, bound);
      Trace(tool_scene, origin, dirs, n, bound, rho, depth, /*exact_only=*/true);
      return;
    }
    double limit[kPacket];
    std::fill(limit, limit + n, max_m);
    Trace(ray_scene, origin, dirs, n, limit, 0.0, depth, false);
  }

  void Trace(RTCScene scene, const Vec3& origin, const Vec3* dirs, int n, const double* limit,
             double rho, double* depth, bool exact_only) const {
    QueryContext ctx;
    rtcInitIntersectContext(&ctx.embree);
    ctx.embree.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
    ctx.origin = origin;
    ctx.rho = rho;
    alignas(64) RTCRayHit16 rh;
    alignas(64) int valid[kPacket];
    const Vec3 o = origin - offset;
    for (int i = 0; i < kPacket; ++i) {
      const bool on = i < n;
      valid[i] = on ? -1 : 0;
      ctx.dir[i] = on ? dirs[i] : Vec3::UnitZ();
      ctx.best_t[i] = INFINITY;
      rh.ray.org_x[i] = static_cast<float>(o.x());
      rh.ray.org_y[i] = static_cast<float>(o.y());
      rh.ray.org_z[i] = static_cast<float>(o.z());
      rh.ray.dir_x[i] = static_cast<float>(ctx.dir[i].x());
      rh.ray.dir_y[i] = static_cast<float>(ctx.dir[i].y());
      rh.ray.dir_z[i] = static_cast<float>(ctx.dir[i].z());
      rh.ray.tnear[i] = 0.0f;
      rh.ray.tfar[i] = on ? std::nextafter(static_cast<float>(limit[i]), INFINITY) : 0.0f;
      rh.ray.mask[i] = 0xFFFFFFFFu;
      rh.ray.flags[i] = 0;
      rh.ray.time[i] = 0.0f;
      rh.ray.id[i] = static_cast<unsigned>(i);
      rh.hit.geomID[i] = RTC_INVALID_GEOMETRY_ID;
      rh.hit.instID[0][i] = RTC_INVALID_GEOMETRY_ID;
    }
    rtcIntersect16(valid, scene, &ctx.embree, &rh);
    for (int i = 0; i < n; ++i) {
      if (std::isfinite(ctx.best_t[i])) {
        depth[i] = std::min(ctx.best_t[i], limit[i]);  // an exact (double) contact
      } else if (!exact_only && rh.hit.geomID[i] != RTC_INVALID_GEOMETRY_ID) {
        depth[i] = std::min(static_cast<double>(rh.ray.tfar[i]), limit[i]);  // a quad
      } else {
        depth[i] = limit[i];
      }
    }
  }
};

RaycastScene::RaycastScene(const RaycastSceneParams& params) : impl_(std::make_unique<Impl>()) {
  TROCAR_THROW_UNLESS(params.max_tool_radius_m >= 0.0, "max_tool_radius_m=",
                      params.max_tool_radius_m);
  TROCAR_THROW_UNLESS(params.num_threads >= 0, "num_threads=", params.num_threads);
  impl_->params = params;
  impl_->device = SharedDevice();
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

std::optional<TissueDistance> RaycastScene::DistanceToTissue(const Capsule& capsule,
                                                             double max_distance_m) const {
  const Impl& m = *impl_;
  TROCAR_DEMAND(m.voxel_tool_scene != nullptr);
  if (m.tool_boxes->boxes.empty()) return std::nullopt;
  // The axis in pieces of at most 5 mm, each searched within half its length + the best distance
  // of its midpoint (one Embree point query each); the best shrinks from piece to piece.
  const double length = capsule.axis.Length();
  const int pieces = std::max(1, static_cast<int>(std::ceil(length / 0.005)));
  DistanceQuery q;
  q.boxes = m.tool_boxes.get();
  q.best = max_distance_m + capsule.radius_m;
  q.half_length = 0.5 * length / pieces;
  for (int k = 0; k < pieces; ++k) {
    q.a = capsule.axis.At(static_cast<double>(k) / pieces);
    q.b = capsule.axis.At(static_cast<double>(k + 1) / pieces);
    const Vec3 mid = 0.5 * (q.a + q.b) - m.offset;
    RTCPointQuery pq;
    pq.x = static_cast<float>(mid.x());
    pq.y = static_cast<float>(mid.y());
    pq.z = static_cast<float>(mid.z());
    pq.time = 0.0f;
    pq.radius = std::nextafter(static_cast<float>(q.half_length + q.best), INFINITY);
    RTCPointQueryContext ctx;
    rtcInitPointQueryContext(&ctx);
    rtcPointQuery(m.voxel_tool_scene, &pq, &ctx, nullptr, &q);
  }
  if (!std::isfinite(q.best) || q.best > max_distance_m + capsule.radius_m) return std::nullopt;
  TissueDistance out;
  out.distance_m = q.best - capsule.radius_m;
  out.axis_point_W = q.axis_point;
  out.tissue_point_W = q.tissue_point;
  const Vec3 gap = q.tissue_point - q.axis_point;
  out.direction_W = gap.norm() > 0.0 ? Vec3(gap.normalized()) : Vec3::Zero();
  out.vector_W = out.distance_m * out.direction_W;
  return out;
}
std::size_t RaycastScene::num_voxels() const { return impl_->num_voxels; }

std::shared_ptr<RaycastScene> RaycastScene::WithCapsules(std::span<const Capsule> capsules) const {
  const Impl& m = *impl_;
  TROCAR_DEMAND(m.voxel_ray_scene != nullptr);
  auto out = std::shared_ptr<RaycastScene>(new RaycastScene(std::make_unique<Impl>()));
  Impl& n = *out->impl_;
  n.params = m.params;
  n.device = m.device;
  rtcRetainDevice(n.device);
  n.voxel_ray_scene = m.voxel_ray_scene;
  n.voxel_tool_scene = m.voxel_tool_scene;
  rtcRetainScene(n.voxel_ray_scene);
  rtcRetainScene(n.voxel_tool_scene);
  n.offset = m.offset;
  n.tool_boxes = m.tool_boxes;
  n.quads = m.quads;
  n.num_voxels = m.num_voxels;
  n.ray_capsules.capsules.assign(capsules.begin(), capsules.end());
  n.tool_capsules.capsules.assign(capsules.begin(), capsules.end());
  n.CommitTop();
  return out;
}

RaycastScene::RaycastScene(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

void RaycastScene::UpdateCapsules(std::span<const Capsule> capsules) {
  TROCAR_DEMAND(impl_->voxel_ray_scene != nullptr);
  SetCapsules(capsules);
  impl_->CommitTop();
}

void RaycastScene::Commit() {
  Impl& m = *impl_;
  for (RTCScene* sc : {&m.voxel_ray_scene, &m.voxel_tool_scene}) {
    if (*sc) rtcReleaseScene(*sc), *sc = nullptr;
  }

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
  m.tool_boxes = std::make_shared<BoxData>();  // scenes made earlier by WithCapsules keep theirs
  m.tool_boxes->inflate = m.params.max_tool_radius_m;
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
    if (exposed_any) m.tool_boxes->boxes.push_back(v);
  }
  m.quads = indices.size() / 4;
  m.num_voxels = m.voxels.size();

  m.voxel_ray_scene = rtcNewScene(m.device);
  // Watertight: a ray through the shared edge of two faces must not slip between them.
  rtcSetSceneFlags(m.voxel_ray_scene, RTC_SCENE_FLAG_ROBUST);
  rtcSetSceneBuildQuality(m.voxel_ray_scene, RTC_BUILD_QUALITY_MEDIUM);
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
    rtcAttachGeometry(m.voxel_ray_scene, g);
    rtcReleaseGeometry(g);
  }
  rtcCommitScene(m.voxel_ray_scene);

  m.tool_boxes->offset = m.offset;
  m.voxel_tool_scene = rtcNewScene(m.device);
  if (!m.tool_boxes->boxes.empty()) {
    RTCGeometry g = rtcNewGeometry(m.device, RTC_GEOMETRY_TYPE_USER);
    rtcSetGeometryUserPrimitiveCount(g, static_cast<unsigned>(m.tool_boxes->boxes.size()));
    rtcSetGeometryUserData(g, m.tool_boxes.get());
    rtcSetGeometryBoundsFunction(g, BoxBounds, nullptr);
    rtcSetGeometryIntersectFunction(g, BoxIntersect);
    rtcSetGeometryOccludedFunction(g, Occluded);
    rtcSetGeometryPointQueryFunction(g, BoxPointQuery);
    rtcCommitGeometry(g);
    rtcAttachGeometry(m.voxel_tool_scene, g);
    rtcReleaseGeometry(g);
  }
  rtcCommitScene(m.voxel_tool_scene);
  m.CommitTop();
}

double RaycastScene::Cast(const Vec3& origin_W, const Vec3& dir_W, double max_m,
                          double r_tool_m) const {
  TROCAR_DEMAND(impl_->ray_scene != nullptr);
  TROCAR_DEMAND(r_tool_m <= impl_->params.max_tool_radius_m);
  double depth;
  impl_->CastPacket(origin_W, &dir_W, 1, max_m, r_tool_m, &depth);
  return depth;
}

DepthMap RaycastScene::ComputeDepthMap(const DepthMapSpec& spec) const {
  TROCAR_THROW_UNLESS(spec.r_tool_m <= impl_->params.max_tool_radius_m, "r_tool_m=", spec.r_tool_m,
                      " exceeds the scene's max_tool_radius_m=", impl_->params.max_tool_radius_m);
  TROCAR_DEMAND(impl_->ray_scene != nullptr);
  DepthMap map(spec);
  const int rows = map.rows();
  int n = impl_->params.num_threads > 0 ? impl_->params.num_threads
                                         : static_cast<int>(std::thread::hardware_concurrency());
  // Directions from per-row and per-column sines and cosines (a trigonometric call per cell costs
  // as much as its ray).
  std::vector<double> st(static_cast<std::size_t>(rows)), ct(st.size());
  std::vector<double> sp(static_cast<std::size_t>(map.cols())), cp(sp.size());
  for (int i = 0; i < rows; ++i) st[i] = std::sin(map.ThetaCentre(i)), ct[i] = std::cos(map.ThetaCentre(i));
  for (int j = 0; j < map.cols(); ++j) sp[j] = std::sin(map.PhiCentre(j)), cp[j] = std::cos(map.PhiCentre(j));
  const Mat3 R = map.frame().R_W_R();
  // Packets of 4 × 4 neighbouring cells: the most coherent rays a packet of 16 can hold. Row
  // blocks are dealt to the threads in turn.
  const int cols = map.cols();
  const int row_blocks = (rows + 3) / 4;
  const auto work = [&](int t) {
    Vec3 dirs[kPacket];
    double depth[kPacket];
    int cell_i[kPacket], cell_j[kPacket];
    for (int rb = t; rb < row_blocks; rb += n) {
      for (int j0 = 0; j0 < cols; j0 += 4) {
        int count = 0;
        for (int i = 4 * rb; i < std::min(4 * rb + 4, rows); ++i) {
          for (int j = j0; j < std::min(j0 + 4, cols); ++j) {
            const auto ui = static_cast<std::size_t>(i), uj = static_cast<std::size_t>(j);
            dirs[count] = R * Vec3(st[ui] * cp[uj], st[ui] * sp[uj], ct[ui]);
            cell_i[count] = i;
            cell_j[count] = j;
            ++count;
          }
        }
        impl_->CastPacket(spec.rcm_W, dirs, count, spec.r_max_m, spec.r_tool_m, depth);
        for (int k = 0; k < count; ++k) map.at(cell_i[k], cell_j[k]) = static_cast<float>(depth[k]);
      }
    }
  };
  n = std::clamp(n, 1, row_blocks);
  std::vector<std::thread> threads;
  for (int t = 1; t < n; ++t) threads.emplace_back(work, t);
  work(0);
  for (auto& th : threads) th.join();
  return map;
}

}  // namespace trocar::mapping
