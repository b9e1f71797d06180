#include "trocar/mapping/raycast_scene.hpp"

#include <embree3/rtcore.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <thread>
#include <unordered_map>

#include "trocar/common/assert.hpp"
#include "internal/voxel_grid.hpp"
#include "internal/worker_pool.hpp"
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
  Vec3 e1[kPacket], e2[kPacket];  // with ρ > 0: unit vectors completing dir[i] to a right-handed frame
  double rho = 0.0;
  double best_t[kPacket];
};

// Bounds are given to Embree relative to `offset` (the scene centre), as are its float rays.
// An axis-aligned box, world frame: merged voxels (ChunkBoxes) or a coarse cube.
struct Aabb {
  Vec3 lo = Vec3::Zero(), hi = Vec3::Zero();
};
struct BoxData {
  std::vector<Aabb> boxes;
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
  const Aabb& b = data->boxes[args->primID];
  const Vec3 h = Vec3::Constant(data->inflate);
  SetBounds(b.lo - data->offset - h, b.hi - data->offset + h, args->bounds_o);
}

void CapsuleBounds(const RTCBoundsFunctionArguments* args) {
  const auto* data = static_cast<const CapsuleData*>(args->geometryUserPtr);
  const Capsule& c = data->capsules[args->primID];
  const double r = c.radius_m + data->inflate;
  const Vec3 lo = c.axis.a.cwiseMin(c.axis.b) - Vec3::Constant(r) - data->offset;
  const Vec3 hi = c.axis.a.cwiseMax(c.axis.b) + Vec3::Constant(r) - data->offset;
  SetBounds(lo, hi, args->bounds_o);
}

// The packet lane of the caller's ray in lane i of a callback: Embree may hand a 16-ray packet to
// the callbacks in narrower pieces (8 or 1 rays on CPUs without AVX-512), so lane i of the
// callback is lane id(i) of the packet (Trace sets each ray's id to its lane).
unsigned PacketLane(const RTCIntersectFunctionNArguments* args, unsigned i) {
  return RTCRayN_id(RTCRayHitN_RayN(args->rayhit, args->N), args->N, i);
}

// Records an exact contact at t for callback lane i (packet lane k, if nearer) in the context and
// in Embree's ray.
void ReportHit(const RTCIntersectFunctionNArguments* args, unsigned i, unsigned k, double t) {
  auto* ctx = reinterpret_cast<QueryContext*>(args->context);
  if (!(t < ctx->best_t[k])) return;
  RTCRayN* ray = RTCRayHitN_RayN(args->rayhit, args->N);
  RTCHitN* hit = RTCRayHitN_HitN(args->rayhit, args->N);
  float& tfar = RTCRayN_tfar(ray, args->N, i);
  if (t > tfar) return;
  ctx->best_t[k] = t;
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
  const Aabb& b = data->boxes[args->primID];
  const Vec3 centre = 0.5 * (b.lo + b.hi), half = 0.5 * (b.hi - b.lo);
  const Vec3 w = centre - ctx->origin;
  // Loose by a relative hair so that a touching contact, which the exact test keeps, is never
  // rejected here.
  const double reach = ctx->rho * (1.0 + 1e-9) + 1e-15;
  for (unsigned i = 0; i < args->N; ++i) {
    if (args->valid[i] == 0) continue;
    const unsigned k = PacketLane(args, i);
    const Vec3& u = ctx->dir[k];
    // Cheap rejections from the box's extent along the axis and across it (its projection's
    // bounding square must meet the disk of radius ρ): a contact lies at or beyond the box's
    // least axial coordinate, which must beat the best so far.
    const double ax = w.dot(u), hu = half.cwiseProduct(u).cwiseAbs().sum();
    if (ax - hu >= ctx->best_t[k] || ax + hu < 0.0) continue;
    double t0, t1, t;
    bool hit;
    if (ctx->rho > 0.0) {
      const Vec3 &e1 = ctx->e1[k], &e2 = ctx->e2[k];
      if (std::abs(w.dot(e1)) - half.cwiseProduct(e1).cwiseAbs().sum() > reach ||
          std::abs(w.dot(e2)) - half.cwiseProduct(e2).cwiseAbs().sum() > reach) {
        continue;
      }
      hit = internal::BoxCylinderAxialRange(b.lo, b.hi, ctx->origin, u, e1, e2, ctx->rho, &t0, &t1);
    } else {
      hit = internal::BoxRayRange(b.lo, b.hi, ctx->origin, u, &t0, &t1);
    }
    if (hit && internal::ContactDepth(t0, t1, &t)) ReportHit(args, i, k, t);
  }
}

void CapsuleIntersect(const RTCIntersectFunctionNArguments* args) {
  const auto* data = static_cast<const CapsuleData*>(args->geometryUserPtr);
  const auto* ctx = reinterpret_cast<const QueryContext*>(args->context);
  for (unsigned i = 0; i < args->N; ++i) {
    if (args->valid[i] == 0) continue;
    const unsigned k = PacketLane(args, i);
    double t0, t1, t;
    if (internal::CapsuleCylinderAxialRange(data->capsules[args->primID], ctx->origin, ctx->dir[k],
                                            ctx->rho, &t0, &t1) &&
        internal::ContactDepth(t0, t1, &t)) {
      ReportHit(args, i, k, t);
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

// Exact distance from segment [a, b] to a box. The squared point–box distance along the segment
// is a quadratic on each interval between the parameters where the segment crosses a slab plane
// of the box (at most six): the minimum is at one interval's vertex or end, found in closed form.
double SegmentBoxDistance(const Vec3& a, const Vec3& b, const Vec3& lo, const Vec3& hi,
                          Vec3* on_segment, Vec3* on_box) {
  const Vec3 d = b - a;
  double ts[8];
  int n = 0;
  ts[n++] = 0.0;
  ts[n++] = 1.0;
  for (int i = 0; i < 3; ++i) {
    if (d[i] == 0.0) continue;
    for (double bound : {lo[i], hi[i]}) {
      const double t = (bound - a[i]) / d[i];
      if (t > 0.0 && t < 1.0) ts[n++] = t;
    }
  }
  for (int i = 1; i < n; ++i) {  // insertion sort of at most 8 values
    const double v = ts[i];
    int j = i;
    for (; j > 0 && ts[j - 1] > v; --j) ts[j] = ts[j - 1];
    ts[j] = v;
  }
  double best = INFINITY, best_s = 0.0;
  const auto consider = [&](double s) {
    Vec3 c;
    const double v = PointBoxDistance(a + s * d, lo, hi, &c);
    if (v < best) best = v, best_s = s;
  };
  for (int k = 0; k + 1 < n; ++k) {
    const double t0 = ts[k], t1 = ts[k + 1];
    consider(t0);
    if (!(t1 > t0)) continue;
    // On (t0, t1) each axis is below, inside or above its slab throughout: Σ (a_i + s d_i − e_i)²
    // over the axes outside, e_i the bound they are outside of.
    const Vec3 mid = a + 0.5 * (t0 + t1) * d;
    double qa = 0.0, qb = 0.0;
    for (int i = 0; i < 3; ++i) {
      const double e = mid[i] < lo[i] ? lo[i] : (mid[i] > hi[i] ? hi[i] : NAN);
      if (std::isnan(e)) continue;
      qa += d[i] * d[i];
      qb += 2.0 * d[i] * (a[i] - e);
    }
    if (qa > 0.0) consider(std::clamp(-qb / (2.0 * qa), t0, t1));
  }
  consider(ts[n - 1]);
  *on_segment = a + best_s * d;
  PointBoxDistance(*on_segment, lo, hi, on_box);
  return best;
}

// State of one piece's point query (rtcPointQuery's user pointer). The cubes are found through
// the instance of their chunk: boxes_of_instance[instID].
struct DistanceQuery {
  const std::vector<const BoxData*>* boxes_of_instance = nullptr;
  Vec3 a, b;              // the piece of the capsule axis, world frame
  double half_length = 0.0;
  bool midpoint_only = false;  // first pass: distance from the piece's midpoint only (cheap)
  double best = INFINITY;  // best axis-to-cube distance over all pieces so far
  Vec3 axis_point = Vec3::Constant(NAN), tissue_point = Vec3::Constant(NAN);
};

bool BoxPointQuery(RTCPointQueryFunctionArguments* args) {
  auto* q = static_cast<DistanceQuery*>(args->userPtr);
  const Aabb& box = (*q->boxes_of_instance)[args->context->instID[0]]->boxes[args->primID];
  Vec3 on_axis, on_box;
  if (q->midpoint_only) {
    const Vec3 mid = 0.5 * (q->a + q->b);
    const double d = PointBoxDistance(mid, box.lo, box.hi, &on_box);
    if (!(d < q->best)) return false;
    q->best = d;
    args->query->radius = static_cast<float>(d * (1.0 + 1e-6) + 1e-9);
    return true;
  }
  // Cheap rejection: the piece lies within half its length of its midpoint.
  if (PointBoxDistance(0.5 * (q->a + q->b), box.lo, box.hi, &on_box) - q->half_length >=
      q->best) {
    return false;
  }
  const double d = SegmentBoxDistance(q->a, q->b, box.lo, box.hi, &on_axis, &on_box);
  if (!(d < q->best)) return false;
  q->best = d;
  q->axis_point = on_axis;
  q->tissue_point = on_box;
  // Every cube nearer to the piece than d lies within half its length + d of its midpoint.
  args->query->radius = static_cast<float>((q->half_length + d) * (1.0 + 1e-6) + 1e-9);
  return true;
}

// One chunk of the voxels (32³ finest voxels, internal/voxel_grid.hpp): its own Embree scenes, in
// coordinates relative to its corner and instanced by translation in the top-level scenes.
// Immutable once built, shared by every scene snapshot that contains it; a changed chunk is built
// anew.
struct Chunk {
  std::uint64_t key = 0;
  internal::ChunkBits bits;          // finest voxels
  std::vector<VoxelBox> coarse;      // larger cubes whose centre lies in the chunk
  Vec3 corner_W = Vec3::Zero();      // the chunk's lowest corner: its scenes' origin
  BoxData boxes;                     // solid boxes of the voxels and coarse cubes (tool scene)
  RTCScene ray = nullptr;            // quads: the faces that border free space
  RTCScene tool = nullptr;           // user boxes, bounds inflated by max_tool_radius_m
  std::size_t quads = 0;
  std::size_t voxels = 0;
  ~Chunk() {
    if (ray) rtcReleaseScene(ray);
    if (tool) rtcReleaseScene(tool);
  }
};
using ChunkPtr = std::shared_ptr<const Chunk>;

// Which faces the ray scene keeps (see RaycastSceneParams::view_origin_W).
struct FaceCull {
  bool on = false;
  Vec3 view = Vec3::Zero();
  double margin = 0.0;
  // A face on the plane x[axis] = plane_W with outward normal side·e_axis faces the view point.
  [[nodiscard]] bool Keep(int axis, int side, double plane_W) const {
    return !on || side * (view[axis] - plane_W) > -margin;
  }
};

void AddQuad(int axis, double plane, double a0, double a1, double b0, double b1,
             std::vector<float>* v, std::vector<std::uint32_t>* idx) {
  const int a1x = (axis + 1) % 3, a2x = (axis + 2) % 3;
  const auto base = static_cast<std::uint32_t>(v->size() / 3);
  const double s1[4] = {a0, a1, a1, a0}, s2[4] = {b0, b0, b1, b1};
  for (int q = 0; q < 4; ++q) {
    float p[3];
    p[axis] = static_cast<float>(plane);
    p[a1x] = static_cast<float>(s1[q]);
    p[a2x] = static_cast<float>(s2[q]);
    v->push_back(p[0]), v->push_back(p[1]), v->push_back(p[2]);
  }
  for (std::uint32_t k = 0; k < 4; ++k) idx->push_back(base + k);
}

// A chunk's voxels as rows along z: rows[x][y] bit z is voxel (x, y, z) (ChunkBits::RowAlongZ),
// with one row of zeros past the last x and the last y (the neighbours outside the chunk).
using ChunkRows = std::array<std::array<std::uint32_t, internal::kChunkSide + 1>, internal::kChunkSide + 1>;
ChunkRows RowsOf(const internal::ChunkBits& bits) {
  ChunkRows rows{};
  for (int x = 0; x < internal::kChunkSide; ++x) {
    for (int y = 0; y < internal::kChunkSide; ++y) rows[x][y] = bits.RowAlongZ(x, y);
  }
  return rows;
}

// The ray scene's quads of a chunk, chunk-local, appended to v (3 floats a vertex) and idx (4
// vertices a quad): the faces of its finest voxels that border free space (a face shared with
// another occupied voxel of the chunk can never be hit first from free space; faces on the
// chunk's boundary are kept) and that face the view point (FaceCull: a whole face plane is kept
// or dropped, before any merging), merged greedily into rectangles per face plane (the same
// surface, several times fewer primitives), each grown by a hair (1e-5 res) in its plane so
// that rectangles meeting at a T-junction leave no crack (never deeper: a hair's width of extra
// surface); and the kept faces of each coarse cube.
void ChunkQuads(const Chunk& c, double res, const FaceCull& cull, std::vector<float>* v,
                std::vector<std::uint32_t>* idx) {
  constexpr int S = internal::kChunkSide;
  static_assert(S == 32, "face masks are 32-bit rows");
  // mask[axis][side][plane][row] bit col: the face of voxel (plane, col, row) in the axis frame.
  std::array<std::uint32_t, 3 * 2 * S * S> mask{};
  const auto m = [&](int axis, int side, int plane, int row) -> std::uint32_t& {
    return mask[static_cast<std::size_t>(((axis * 2 + (side > 0)) * S + plane) * S + row)];
  };
  // From the rows along z: a voxel's face towards a neighbour is exposed when the neighbour is
  // clear or outside the chunk, found a row at a time.
  const ChunkRows rows = RowsOf(c.bits);
  // The ±x and ±z faces of row (x, y), one bit per z, into their masks (a scatter per face).
  const auto x_faces = [&](int side, int x, int y, std::uint32_t faces) {  // plane x, row z, bit y
    for (; faces != 0; faces &= faces - 1) m(0, side, x, std::countr_zero(faces)) |= 1u << y;
  };
  const auto z_faces = [&](int side, int x, int y, std::uint32_t faces) {  // plane z, row y, bit x
    for (; faces != 0; faces &= faces - 1) m(2, side, std::countr_zero(faces), y) |= 1u << x;
  };
  for (int x = 0; x < S; ++x) {
    for (int y = 0; y < S; ++y) {
      const std::uint32_t r = rows[x][y];
      if (r == 0) continue;
      m(1, +1, y, x) = r & ~rows[x][y + 1];  // plane y, row x, bit z
      m(1, -1, y, x) = r & ~(y > 0 ? rows[x][y - 1] : 0u);
      x_faces(+1, x, y, r & ~rows[x + 1][y]);
      x_faces(-1, x, y, r & ~(x > 0 ? rows[x - 1][y] : 0u));
      z_faces(+1, x, y, r & ~(r >> 1));
      z_faces(-1, x, y, r & ~(r << 1));
    }
  }
  const double hair = 1e-5 * res;
  for (int axis = 0; axis < 3; ++axis) {
    for (int side = -1; side <= 1; side += 2) {
      for (int plane = 0; plane < S; ++plane) {
        const int face = plane + (side > 0 ? 1 : 0);  // the face's plane, in voxels from the corner
        if (!cull.Keep(axis, side, c.corner_W[axis] + face * res)) continue;
        for (int row = 0; row < S; ++row) {
          std::uint32_t& bits = m(axis, side, plane, row);
          while (bits != 0) {
            const int c0 = std::countr_zero(bits);
            const int len = std::countr_one(bits >> c0);
            const std::uint32_t run = (len == 32 ? ~0u : ((1u << len) - 1u)) << c0;
            bits &= ~run;
            int row_end = row + 1;
            while (row_end < S && (m(axis, side, plane, row_end) & run) == run) {
              m(axis, side, plane, row_end) &= ~run;
              ++row_end;
            }
            AddQuad(axis, face * res, c0 * res - hair, (c0 + len) * res + hair, row * res - hair,
                    row_end * res + hair, v, idx);
          }
        }
      }
    }
  }
  for (const VoxelBox& b : c.coarse) {
    const Vec3 lo = b.centre_W - c.corner_W - Vec3::Constant(0.5 * b.size_m);
    const Vec3 hi = lo + Vec3::Constant(b.size_m);
    for (int axis = 0; axis < 3; ++axis) {
      const int a1 = (axis + 1) % 3, a2 = (axis + 2) % 3;
      for (int side = -1; side <= 1; side += 2) {
        const double plane = side > 0 ? hi[axis] : lo[axis];
        if (!cull.Keep(axis, side, c.corner_W[axis] + plane)) continue;
        AddQuad(axis, plane, lo[a1], hi[a1], lo[a2], hi[a2], v, idx);
      }
    }
  }
}

// The chunk's finest voxels merged greedily into solid boxes (runs along z grown over y, then
// over x, each voxel in exactly one box), world frame, and its coarse cubes: the same solid as the
// voxels, in several times fewer primitives than their face rectangles. The tool scene holds
// them: an instrument's first contact with, and its distance to, a union of boxes is the least
// over the boxes, wherever the instrument comes from.
std::vector<Aabb> ChunkBoxes(const Chunk& c, double res) {
  constexpr int S = internal::kChunkSide;
  static_assert(S == 32, "rows along z are 32-bit words");
  ChunkRows rows = RowsOf(c.bits);  // cleared as the boxes take the voxels
  std::vector<Aabb> out;
  for (int x = 0; x < S; ++x) {
    for (int y = 0; y < S; ++y) {
      while (rows[x][y] != 0) {
        const int z0 = std::countr_zero(rows[x][y]);
        const int len = std::countr_one(rows[x][y] >> z0);
        const std::uint32_t run = (len == 32 ? ~0u : ((1u << len) - 1u)) << z0;
        int y1 = y + 1;
        while (y1 < S && (rows[x][y1] & run) == run) ++y1;
        int x1 = x + 1;
        for (; x1 < S; ++x1) {
          bool full = true;
          for (int yy = y; yy < y1 && full; ++yy) full = (rows[x1][yy] & run) == run;
          if (!full) break;
        }
        for (int xx = x; xx < x1; ++xx) {
          for (int yy = y; yy < y1; ++yy) rows[xx][yy] &= ~run;
        }
        out.push_back({c.corner_W + res * Vec3(x, y, z0), c.corner_W + res * Vec3(x1, y1, z0 + len)});
      }
    }
  }
  for (const VoxelBox& b : c.coarse) {
    const Vec3 h = Vec3::Constant(0.5 * b.size_m);
    out.push_back({b.centre_W - h, b.centre_W + h});
  }
  return out;
}

}  // namespace

struct RaycastScene::Impl {
  RaycastSceneParams params;
  RTCDevice device = nullptr;
  FaceCull cull;
  double res = 0.0;  // finest voxel size (from the first voxels set)
  std::vector<VoxelBox> pending;  // SetVoxels before Commit
  std::unordered_map<std::uint64_t, ChunkPtr> chunks;
  // Top-level scenes: instances of the chunks' ray / tool scenes; instance i is by_instance[i].
  RTCScene ray_top = nullptr;
  RTCScene tool_top = nullptr;
  std::vector<ChunkPtr> by_instance;
  std::vector<const BoxData*> boxes_of_instance;
  // The capsules' scene (user geometry, bounds inflated by max_tool_radius_m), world coordinates.
  RTCScene capsule_scene = nullptr;
  std::shared_ptr<CapsuleData> capsules = std::make_shared<CapsuleData>();
  std::size_t quads = 0, voxels = 0;
  bool committed = false;

  Impl() = default;
  Impl(const Impl& o)
      : params(o.params), device(o.device), cull(o.cull), res(o.res), chunks(o.chunks),
        ray_top(o.ray_top), tool_top(o.tool_top), by_instance(o.by_instance),
        boxes_of_instance(o.boxes_of_instance), capsule_scene(o.capsule_scene),
        capsules(o.capsules), quads(o.quads), voxels(o.voxels), committed(o.committed) {
    for (RTCScene sc : {ray_top, tool_top, capsule_scene}) {
      if (sc) rtcRetainScene(sc);
    }
    if (device) rtcRetainDevice(device);
  }
  Impl& operator=(const Impl&) = delete;
  ~Impl() {
    for (RTCScene sc : {ray_top, tool_top, capsule_scene}) {
      if (sc) rtcReleaseScene(sc);
    }
    by_instance.clear();
    chunks.clear();
    if (device) rtcReleaseDevice(device);
  }

  // Builds a chunk's scenes from its voxels.
  ChunkPtr BuildChunk(std::unique_ptr<Chunk> c) const {
    const internal::VoxelIndex origin = internal::ChunkOrigin(c->key);
    c->corner_W = Vec3(origin.x, origin.y, origin.z) * res;
    c->voxels = static_cast<std::size_t>(c->bits.count) + c->coarse.size();
    // The ray scene's quads: the faces that face the view point (FaceCull).
    std::vector<float> v;
    std::vector<std::uint32_t> idx;
    v.reserve(3 * 4 * 1024);
    idx.reserve(4 * 1024);
    ChunkQuads(*c, res, cull, &v, &idx);
    c->quads = idx.size() / 4;
    c->ray = rtcNewScene(device);
    // Watertight: a ray through the shared edge of two faces must not slip between them.
    rtcSetSceneFlags(c->ray, RTC_SCENE_FLAG_ROBUST);
    rtcSetSceneBuildQuality(c->ray, RTC_BUILD_QUALITY_MEDIUM);
    if (c->quads > 0) {
      RTCGeometry g = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_QUAD);
      auto* vb = static_cast<float*>(rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                                             3 * sizeof(float), v.size() / 3));
      std::copy(v.begin(), v.end(), vb);
      auto* ib = static_cast<std::uint32_t*>(rtcSetNewGeometryBuffer(
          g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT4, 4 * sizeof(std::uint32_t), c->quads));
      std::copy(idx.begin(), idx.end(), ib);
      rtcCommitGeometry(g);
      rtcAttachGeometry(c->ray, g);
      rtcReleaseGeometry(g);
    }
    rtcCommitScene(c->ray);

    // The tool scene: the voxels as solid boxes (ChunkBoxes; an instrument or a distance query may
    // come from anywhere), as exact user geometry in world coordinates.
    c->boxes.inflate = params.max_tool_radius_m;
    c->boxes.offset = c->corner_W;
    c->boxes.boxes = ChunkBoxes(*c, res);
    c->tool = rtcNewScene(device);
    // The Morton builder: half the build time of the binned SAH for these user cubes, and no
    // measurable loss in the swept-cylinder maps (BM_DepthMap_Tool2_5mm).
    rtcSetSceneBuildQuality(c->tool, RTC_BUILD_QUALITY_LOW);
    if (!c->boxes.boxes.empty()) {
      RTCGeometry g = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_USER);
      rtcSetGeometryUserPrimitiveCount(g, static_cast<unsigned>(c->boxes.boxes.size()));
      rtcSetGeometryUserData(g, &c->boxes);
      rtcSetGeometryBoundsFunction(g, BoxBounds, nullptr);
      rtcSetGeometryIntersectFunction(g, BoxIntersect);
      rtcSetGeometryOccludedFunction(g, Occluded);
      rtcSetGeometryPointQueryFunction(g, BoxPointQuery);
      rtcCommitGeometry(g);
      rtcAttachGeometry(c->tool, g);
      rtcReleaseGeometry(g);
    }
    rtcCommitScene(c->tool);
    return ChunkPtr(std::move(c));
  }

  // Rebuilds the two top-level scenes over the current chunks (a new pair: snapshots made
  // earlier keep theirs).
  void BuildTops() {
    for (RTCScene* sc : {&ray_top, &tool_top}) {
      if (*sc) rtcReleaseScene(*sc);
      *sc = rtcNewScene(device);
      rtcSetSceneFlags(*sc, RTC_SCENE_FLAG_ROBUST);
      rtcSetSceneBuildQuality(*sc, RTC_BUILD_QUALITY_MEDIUM);
    }
    by_instance.clear();
    boxes_of_instance.clear();
    quads = voxels = 0;
    for (const auto& [key, c] : chunks) {
      const auto id = static_cast<unsigned>(by_instance.size());
      const float t[12] = {1, 0, 0, 0, 1, 0, 0, 0, 1, static_cast<float>(c->corner_W.x()),
                           static_cast<float>(c->corner_W.y()), static_cast<float>(c->corner_W.z())};
      for (auto [top, sub] : {std::pair{ray_top, c->ray}, std::pair{tool_top, c->tool}}) {
        RTCGeometry inst = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_INSTANCE);
        rtcSetGeometryInstancedScene(inst, sub);
        rtcSetGeometryTransform(inst, 0, RTC_FORMAT_FLOAT3X4_COLUMN_MAJOR, t);
        rtcCommitGeometry(inst);
        rtcAttachGeometryByID(top, inst, id);
        rtcReleaseGeometry(inst);
      }
      by_instance.push_back(c);
      boxes_of_instance.push_back(&c->boxes);
      quads += c->quads;
      voxels += c->voxels;
    }
    rtcCommitScene(ray_top);
    rtcCommitScene(tool_top);
  }

  void BuildCapsules(std::span<const Capsule> caps) {
    if (capsule_scene) rtcReleaseScene(capsule_scene);
    auto fresh = std::make_shared<CapsuleData>();
    fresh->capsules.assign(caps.begin(), caps.end());  // caps may view the old data
    capsules = std::move(fresh);
    capsules->inflate = params.max_tool_radius_m;
    capsule_scene = rtcNewScene(device);
    rtcSetSceneBuildQuality(capsule_scene, RTC_BUILD_QUALITY_LOW);
    if (!caps.empty()) {
      RTCGeometry g = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_USER);
      rtcSetGeometryUserPrimitiveCount(g, static_cast<unsigned>(caps.size()));
      rtcSetGeometryUserData(g, capsules.get());
      rtcSetGeometryBoundsFunction(g, CapsuleBounds, nullptr);
      rtcSetGeometryIntersectFunction(g, CapsuleIntersect);
      rtcSetGeometryOccludedFunction(g, Occluded);
      rtcCommitGeometry(g);
      rtcAttachGeometry(capsule_scene, g);
      rtcReleaseGeometry(g);
    }
    rtcCommitScene(capsule_scene);
  }

  // Threads for the parallel loops: params.num_threads, or one per hardware thread (≥ 1).
  [[nodiscard]] int Threads() const {
    return params.num_threads > 0 ? params.num_threads
                                  : std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  }

  // Whether the culled quads serve rays from `origin`.
  [[nodiscard]] bool QuadsServe(const Vec3& origin) const {
    return !cull.on || (origin - cull.view).cwiseAbs().maxCoeff() <= cull.margin;
  }

  // Casts n ≤ 16 rays from one origin; depth[i] as RaycastScene::Cast defines it. Voxels first,
  // then the capsules within what the voxels left. With ρ > 0 the centre ray goes first: it
  // cannot be deeper than the first contact of the cylinder around it, so it bounds the search.
  void CastPacket(const Vec3& origin, const Vec3* dirs, int n, double max_m, double rho,
                  double* depth) const {
    double limit[kPacket];
    if (rho > 0.0) {
      CastPacket(origin, dirs, n, max_m, 0.0, limit);
      Trace(tool_top, origin, dirs, n, limit, rho, depth, /*exact_only=*/true);
    } else {
      std::fill(limit, limit + n, max_m);
      if (QuadsServe(origin)) {
        Trace(ray_top, origin, dirs, n, limit, 0.0, depth, false);
      } else {  // culled faces may face this origin: the exact cubes instead
        Trace(tool_top, origin, dirs, n, limit, 0.0, depth, true);
      }
    }
    if (!capsules->capsules.empty()) {
      std::copy(depth, depth + n, limit);
      Trace(capsule_scene, origin, dirs, n, limit, rho, depth, true);
    }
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
    for (int i = 0; i < kPacket; ++i) {
      const bool on = i < n;
      valid[i] = on ? -1 : 0;
      ctx.dir[i] = on ? dirs[i] : Vec3::UnitZ();
      if (rho > 0.0) ctx.e1[i] = AnyPerpendicular(ctx.dir[i]), ctx.e2[i] = ctx.dir[i].cross(ctx.e1[i]);
      ctx.best_t[i] = INFINITY;
      rh.ray.org_x[i] = static_cast<float>(origin.x());
      rh.ray.org_y[i] = static_cast<float>(origin.y());
      rh.ray.org_z[i] = static_cast<float>(origin.z());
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
  TROCAR_PARAM_UNLESS(params.max_tool_radius_m >= 0.0 && std::isfinite(params.max_tool_radius_m),
                      "RaycastSceneParams.max_tool_radius_m", params.max_tool_radius_m, "must be >= 0");
  TROCAR_PARAM_UNLESS(params.num_threads >= 0, "RaycastSceneParams.num_threads", params.num_threads, "must be >= 0");
  TROCAR_PARAM_UNLESS(params.cull_margin_m >= 0.0 && std::isfinite(params.cull_margin_m),
                      "RaycastSceneParams.cull_margin_m", params.cull_margin_m, "must be >= 0");
  TROCAR_PARAM_UNLESS(!params.view_origin_W || params.view_origin_W->allFinite(), "RaycastSceneParams.view_origin_W",
                      params.view_origin_W ? *params.view_origin_W : Vec3::Zero(), "must be finite");
  impl_->params = params;
  impl_->cull = {params.view_origin_W.has_value(), params.view_origin_W.value_or(Vec3::Zero()),
                 params.cull_margin_m};
  impl_->device = SharedDevice();
  TROCAR_THROW_UNLESS(impl_->device != nullptr, "Embree device creation failed, error=",
                      static_cast<int>(rtcGetDeviceError(nullptr)));
}

RaycastScene::~RaycastScene() = default;
RaycastScene::RaycastScene(RaycastScene&&) noexcept = default;
RaycastScene& RaycastScene::operator=(RaycastScene&&) noexcept = default;
RaycastScene::RaycastScene(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

void RaycastScene::SetVoxels(std::span<const VoxelBox> voxels) {
  impl_->pending.assign(voxels.begin(), voxels.end());
}

void RaycastScene::SetCapsules(std::span<const Capsule> capsules) {
  impl_->capsules = std::make_shared<CapsuleData>();
  impl_->capsules->capsules.assign(capsules.begin(), capsules.end());
}

std::size_t RaycastScene::num_quads() const { return impl_->quads; }
std::size_t RaycastScene::num_voxels() const { return impl_->voxels; }
std::size_t RaycastScene::num_chunks() const { return impl_->chunks.size(); }

void RaycastScene::Commit() {
  Impl& m = *impl_;
  double finest = INFINITY;
  for (const auto& v : m.pending) finest = std::min(finest, v.size_m);
  if (std::isfinite(finest)) m.res = finest;
  std::unordered_map<std::uint64_t, std::unique_ptr<Chunk>> building;
  for (const auto& v : m.pending) {
    TROCAR_THROW_UNLESS(v.size_m > 0.0 && v.centre_W.allFinite(), "voxel of size ", v.size_m);
    const internal::VoxelIndex k = internal::IndexOf(v.centre_W, m.res);
    auto& c = building[internal::ChunkKeyOf(k)];
    if (!c) c = std::make_unique<Chunk>(), c->key = internal::ChunkKeyOf(k);
    if (v.size_m <= m.res * (1.0 + 1e-9)) {
      c->bits.Assign(internal::ChunkBits::Local(k), true);
    } else {
      c->coarse.push_back(v);
    }
  }
  m.pending.clear();
  m.pending.shrink_to_fit();
  m.chunks.clear();
  for (auto& [key, c] : building) m.chunks.emplace(key, m.BuildChunk(std::move(c)));
  m.BuildTops();
  m.BuildCapsules(m.capsules->capsules);
  m.committed = true;
}

std::size_t RaycastScene::ApplyVoxelChanges(std::span<const VoxelChange> changes, double resolution_m) {
  Impl& m = *impl_;
  TROCAR_DEMAND(m.committed);
  TROCAR_THROW_UNLESS(resolution_m > 0.0, "resolution_m=", resolution_m);
  if (m.res == 0.0) m.res = resolution_m;
  TROCAR_THROW_UNLESS(std::abs(resolution_m - m.res) <= 1e-9 * m.res, "resolution_m=", resolution_m,
                      " differs from the scene's voxel size ", m.res);
  if (changes.empty()) return 0;
  std::unordered_map<std::uint64_t, std::unique_ptr<Chunk>> dirty;
  for (const VoxelChange& ch : changes) {
    const internal::VoxelIndex k = internal::IndexOf(ch.centre_W, m.res);
    const std::uint64_t key = internal::ChunkKeyOf(k);
    auto& c = dirty[key];
    if (!c) {
      c = std::make_unique<Chunk>();
      c->key = key;
      if (const auto it = m.chunks.find(key); it != m.chunks.end()) {
        c->bits = it->second->bits;
        c->coarse = it->second->coarse;
      }
    }
    c->bits.Assign(internal::ChunkBits::Local(k), ch.occupied);
  }
  // Chunks build independently: spread them over the workers.
  std::vector<std::pair<std::uint64_t, std::unique_ptr<Chunk>>> work;
  for (auto& [key, c] : dirty) work.emplace_back(key, std::move(c));
  std::vector<ChunkPtr> built(work.size());
  const int threads = std::max(1, std::min(static_cast<int>(work.size()), m.Threads()));
  internal::WorkerPool::Shared().Run(threads, [&](int t) {
    for (std::size_t i = static_cast<std::size_t>(t); i < work.size(); i += static_cast<std::size_t>(threads)) {
      if (work[i].second->bits.count > 0 || !work[i].second->coarse.empty()) {
        built[i] = m.BuildChunk(std::move(work[i].second));
      }
    }
  });
  for (std::size_t i = 0; i < work.size(); ++i) {
    if (built[i]) {
      m.chunks[work[i].first] = std::move(built[i]);
    } else {
      m.chunks.erase(work[i].first);
    }
  }
  m.BuildTops();
  return work.size();
}

void RaycastScene::UpdateCapsules(std::span<const Capsule> capsules) {
  TROCAR_DEMAND(impl_->committed);
  impl_->BuildCapsules(capsules);
}

std::shared_ptr<RaycastScene> RaycastScene::Snapshot() const {
  TROCAR_DEMAND(impl_->committed);
  return std::shared_ptr<RaycastScene>(new RaycastScene(std::make_unique<Impl>(*impl_)));
}

std::shared_ptr<RaycastScene> RaycastScene::WithCapsules(std::span<const Capsule> capsules) const {
  auto out = Snapshot();
  out->impl_->BuildCapsules(capsules);
  return out;
}

std::optional<TissueDistance> RaycastScene::DistanceToTissue(const Capsule& capsule,
                                                             double max_distance_m) const {
  const Impl& m = *impl_;
  TROCAR_DEMAND(m.committed);
  if (m.chunks.empty()) return std::nullopt;
  // The axis in pieces of at most 5 mm. First pass: the nearest cube to each piece's midpoint (a
  // point–box distance per candidate, cheap), an upper bound U on the axis-to-tissue distance.
  // Second pass: each piece searched within half its length + the best so far (starting just
  // above U) with exact segment–cube distances; the bound keeps the expensive candidates few.
  const double length = capsule.axis.Length();
  const int pieces = std::max(1, static_cast<int>(std::ceil(length / 0.005)));
  DistanceQuery q;
  q.boxes_of_instance = &m.boxes_of_instance;
  q.best = max_distance_m + capsule.radius_m;
  q.half_length = 0.5 * length / pieces;
  const auto query = [&](double radius) {
    for (int k = 0; k < pieces; ++k) {
      q.a = capsule.axis.At(static_cast<double>(k) / pieces);
      q.b = capsule.axis.At(static_cast<double>(k + 1) / pieces);
      const Vec3 mid = 0.5 * (q.a + q.b);
      RTCPointQuery pq;
      pq.x = static_cast<float>(mid.x());
      pq.y = static_cast<float>(mid.y());
      pq.z = static_cast<float>(mid.z());
      pq.time = 0.0f;
      // Padded against the float rounding of the instance transforms.
      pq.radius = static_cast<float>((radius + q.best) * (1.0 + 1e-6) + 1e-9);
      RTCPointQueryContext ctx;
      rtcInitPointQueryContext(&ctx);
      rtcPointQuery(m.tool_top, &pq, &ctx, nullptr, &q);
    }
  };
  // The first pass grows its search radius from 2 mm (doubling) so that the cubes far away are
  // not visited before a near one shrinks it: Embree's point queries do not visit in distance
  // order.
  q.midpoint_only = true;
  const double limit = q.best;
  for (double r = std::min(0.002, limit);; r = std::min(2.0 * r, limit)) {
    q.best = r;
    query(0.0);
    if (q.best < r || r >= limit) break;
  }
  q.midpoint_only = false;
  q.best = std::min(q.best * (1.0 + 1e-9) + 1e-12, max_distance_m + capsule.radius_m);
  query(q.half_length);
  if (!q.axis_point.allFinite() || q.tissue_point.hasNaN()) return std::nullopt;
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

double RaycastScene::Cast(const Vec3& origin_W, const Vec3& dir_W, double max_m,
                          double r_tool_m) const {
  TROCAR_DEMAND(impl_->committed);
  TROCAR_DEMAND(r_tool_m <= impl_->params.max_tool_radius_m);
  double depth;
  impl_->CastPacket(origin_W, &dir_W, 1, max_m, r_tool_m, &depth);
  return depth;
}

DepthMap RaycastScene::ComputeDepthMap(const DepthMapSpec& spec) const {
  TROCAR_THROW_UNLESS(spec.r_tool_m <= impl_->params.max_tool_radius_m, "r_tool_m=", spec.r_tool_m,
                      " exceeds the scene's max_tool_radius_m=", impl_->params.max_tool_radius_m);
  TROCAR_DEMAND(impl_->committed);
  DepthMap map(spec);
  const int rows = map.rows();
  int n = impl_->Threads();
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
  n = std::clamp(n, 1, row_blocks);
  internal::WorkerPool::Shared().Run(n, [&](int t) {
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
  });
  return map;
}

}  // namespace trocar::mapping
