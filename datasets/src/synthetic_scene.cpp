#include "trocar/datasets/synthetic_scene.hpp"

#include <embree3/rtcore.h>
#include <opencv2/core.hpp>
#include <opencv2/core/utility.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <random>

#include "trocar/common/labels.hpp"
#include "trocar/common/segment.hpp"
#include "trocar/common/status.hpp"

namespace trocar::datasets {
namespace {

constexpr double kPi = std::numbers::pi;
constexpr int kRings = 48;      // latitude rings of an organ mesh
constexpr int kSegments = 96;  // longitude segments (+1 seam column)
constexpr int kTexW = 1024, kTexH = 512;

// ---- deterministic procedural noise ----
std::uint32_t Hash(std::uint32_t x) {
  x ^= x >> 16;
  x *= 0x7feb352dU;
  x ^= x >> 15;
  x *= 0x846ca68bU;
  x ^= x >> 16;
  return x;
}
double Lattice(int i, int j, int k, std::uint32_t seed) {
  const std::uint32_t h = Hash(static_cast<std::uint32_t>(i) * 73856093U ^ static_cast<std::uint32_t>(j) * 19349663U ^
                               static_cast<std::uint32_t>(k) * 83492791U ^ seed * 2654435761U);
  return h / 4294967295.0;
}
double Smooth(double t) { return t * t * (3 - 2 * t); }
/// Trilinear value noise in [0, 1].
double ValueNoise(const Vec3& p, std::uint32_t seed) {
  const int i = static_cast<int>(std::floor(p.x())), j = static_cast<int>(std::floor(p.y())),
            k = static_cast<int>(std::floor(p.z()));
  const double fx = Smooth(p.x() - i), fy = Smooth(p.y() - j), fz = Smooth(p.z() - k);
  double c[2][2][2];
  for (int a = 0; a < 2; ++a)
    for (int b = 0; b < 2; ++b)
      for (int d = 0; d < 2; ++d) c[a][b][d] = Lattice(i + a, j + b, k + d, seed);
  auto lerp = [](double x, double y, double t) { return x + (y - x) * t; };
  return lerp(lerp(lerp(c[0][0][0], c[1][0][0], fx), lerp(c[0][1][0], c[1][1][0], fx), fy),
              lerp(lerp(c[0][0][1], c[1][0][1], fx), lerp(c[0][1][1], c[1][1][1], fx), fy), fz);
}
double Fbm(const Vec3& p, std::uint32_t seed, int octaves) {
  double sum = 0, amp = 0.5, norm = 0;
  Vec3 q = p;
  for (int o = 0; o < octaves; ++o) {
    sum += amp * ValueNoise(q, seed + 31U * o);
    norm += amp;
    amp *= 0.5;
    q *= 2.03;
  }
  return sum / norm;
}

/// A point of the unit sphere at texture/grid coordinates (s ∈ [0, 1] around, t ∈ [0, 1] pole to pole).
Vec3 UnitSphere(double s, double t) {
  const double phi = 2 * kPi * s, theta = kPi * t;
  return {std::sin(theta) * std::cos(phi), std::sin(theta) * std::sin(phi), std::cos(theta)};
}

struct OrganMesh {
  OrganSpec spec;
  std::uint16_t label = 0;
  bool inside = false;                 // the cavity wall is seen from inside
  std::vector<Vec3> rest;              // vertex positions at rest
  std::vector<Vec3> normal;            // unit outward normals at rest
  std::vector<std::array<float, 2>> uv;
  std::vector<std::uint32_t> tris;     // 3 per triangle
  std::vector<cv::Vec3b> texture;      // kTexW × kTexH linear RGB albedo, 8 bits
  struct Attr {
    float nx, ny, nz, s, t;
  };
  std::vector<Attr> attr;              // normal and texture coordinates, interleaved (one cache line)
  RTCGeometry geom = nullptr;
  unsigned geom_id = 0;
};

/// An instrument as an Embree user geometry of four exact capsules (shaft, wrist, two jaws):
/// exact surfaces for the ground truth, and cheaper than round curves for packets.
struct ToolGeom {
  RTCGeometry geom = nullptr;
  unsigned geom_id = 0;
  std::uint16_t label = 0;
  /// The shaft is split into kShaftPieces capsules (tight bounding boxes for a long, oblique
  /// shaft), then the wrist and the two jaws.
  static constexpr int kShaftPieces = 12;
  std::array<Capsule, kShaftPieces + 3> caps;
  /// Brushed-steel grain fixed to the tool: kGrainAlong samples per 0.3 m of length (1 per
  /// 0.15 mm) × kGrainAround around the axis, values 0.7–1.3 (precomputed value noise).
  static constexpr int kGrainAlong = 2048, kGrainAround = 64;
  std::vector<float> grain;
};

void MakeGrain(ToolGeom* t) {
  t->grain.resize(static_cast<std::size_t>(ToolGeom::kGrainAlong) * ToolGeom::kGrainAround);
  for (int i = 0; i < ToolGeom::kGrainAlong; ++i)
    for (int j = 0; j < ToolGeom::kGrainAround; ++j) {
      const double along = 0.3 * i / ToolGeom::kGrainAlong, ang = 2 * kPi * j / ToolGeom::kGrainAround;
      const double g = ValueNoise(Vec3(along * 1500.0, std::cos(ang) * 8.0, std::sin(ang) * 8.0), t->label * 977U) * 0.6 +
                       ValueNoise(Vec3(along * 300.0, std::cos(ang) * 2.0, std::sin(ang) * 2.0), t->label * 131U) * 0.4;
      t->grain[static_cast<std::size_t>(i) * ToolGeom::kGrainAround + j] = float(0.7 + 0.6 * g);
    }
}

void ToolBounds(const RTCBoundsFunctionArguments* args) {
  const auto* tool = static_cast<const ToolGeom*>(args->geometryUserPtr);
  const Capsule& c = tool->caps[args->primID];
  const Vec3 lo = c.axis.a.cwiseMin(c.axis.b) - Vec3::Constant(c.radius_m);
  const Vec3 hi = c.axis.a.cwiseMax(c.axis.b) + Vec3::Constant(c.radius_m);
  args->bounds_o->lower_x = float(lo.x()), args->bounds_o->lower_y = float(lo.y()), args->bounds_o->lower_z = float(lo.z());
  args->bounds_o->upper_x = float(hi.x()), args->bounds_o->upper_y = float(hi.y()), args->bounds_o->upper_z = float(hi.z());
}

/// Nearest entry of the ray o + t d (t > 0) into a capsule: the cylinder part, or a cap sphere.
bool RayCapsule(const Vec3& o, const Vec3& d, const Capsule& c, double* t_out, Vec3* n_out) {
  const Vec3 a = c.axis.a, ab = c.axis.b - c.axis.a;
  const double len2 = ab.squaredNorm(), r = c.radius_m;
  double best = std::numeric_limits<double>::infinity();
  Vec3 bn = Vec3::Zero();
  if (len2 > 0) {
    const Vec3 w = ab / std::sqrt(len2);
    const Vec3 ao = o - a;
    const Vec3 dp = d - d.dot(w) * w, op = ao - ao.dot(w) * w;
    const double A = dp.squaredNorm(), B = 2 * dp.dot(op), C = op.squaredNorm() - r * r;
    const double disc = B * B - 4 * A * C;
    if (A > 1e-18 && disc >= 0) {
      const double t = (-B - std::sqrt(disc)) / (2 * A);
      const double sax = (ao + t * d).dot(w);
      if (t > 0 && sax >= 0 && sax * sax <= len2) {
        best = t;
        bn = (ao + t * d) - sax * w;
      }
    }
  }
  for (const Vec3& centre : {c.axis.a, c.axis.b}) {
    const Vec3 oc = o - centre;
    const double b = oc.dot(d), cc = oc.squaredNorm() - r * r, dd = d.squaredNorm();
    const double disc = b * b - dd * cc;
    if (disc < 0) continue;
    const double t = (-b - std::sqrt(disc)) / dd;
    if (t > 0 && t < best) {
      best = t;
      bn = oc + t * d;
    }
  }
  if (!std::isfinite(best)) return false;
  *t_out = best;
  *n_out = bn;
  return true;
}

void ToolIntersect(const RTCIntersectFunctionNArguments* args) {
  const auto* tool = static_cast<const ToolGeom*>(args->geometryUserPtr);
  const Capsule& c = tool->caps[args->primID];
  RTCRayN* ray = RTCRayHitN_RayN(args->rayhit, args->N);
  RTCHitN* hit = RTCRayHitN_HitN(args->rayhit, args->N);
  // Lanes whose line misses the capsule's bounding sphere are rejected in single precision
  // first: most lanes of a packet that reaches a capsule's box miss the capsule (a tenth of
  // the exact test's cost; the sphere is inflated by a micrometre against float rounding).
  const Eigen::Vector3f mid = (0.5 * (c.axis.a + c.axis.b)).cast<float>();
  const float reach = float(0.5 * c.axis.Length() + c.radius_m + 1e-6), reach2 = reach * reach;
  for (unsigned i = 0; i < args->N; ++i) {
    if (!args->valid[i]) continue;
    const Eigen::Vector3f of(RTCRayN_org_x(ray, args->N, i), RTCRayN_org_y(ray, args->N, i),
                             RTCRayN_org_z(ray, args->N, i));
    const Eigen::Vector3f df(RTCRayN_dir_x(ray, args->N, i), RTCRayN_dir_y(ray, args->N, i),
                             RTCRayN_dir_z(ray, args->N, i));
    const Eigen::Vector3f m = mid - of;
    const float md = m.dot(df), dd = df.squaredNorm();
    if (m.squaredNorm() * dd - md * md > reach2 * dd) continue;
    const Vec3 o = of.cast<double>(), d = df.cast<double>();
    double t;
    Vec3 n;
    if (!RayCapsule(o, d, c, &t, &n)) continue;
    float& tfar = RTCRayN_tfar(ray, args->N, i);
    if (!(t < tfar) || t < RTCRayN_tnear(ray, args->N, i)) continue;
    tfar = float(t);
    RTCHitN_geomID(hit, args->N, i) = args->geomID;
    RTCHitN_primID(hit, args->N, i) = args->primID;
    RTCHitN_instID(hit, args->N, i, 0) = RTC_INVALID_GEOMETRY_ID;
    RTCHitN_Ng_x(hit, args->N, i) = float(n.x());
    RTCHitN_Ng_y(hit, args->N, i) = float(n.y());
    RTCHitN_Ng_z(hit, args->N, i) = float(n.z());
    RTCHitN_u(hit, args->N, i) = RTCHitN_v(hit, args->N, i) = 0.0f;
  }
}

/// Tissue texture: mottled albedo with darker vessels (|noise − ½| small → a vessel).
void MakeTexture(OrganMesh* m, std::uint32_t seed) {
  m->texture.resize(static_cast<std::size_t>(kTexW) * kTexH);
  const double scale = 60.0 * std::cbrt(m->spec.radii_m.prod()) / 0.02;  // features of ~2 mm
  cv::parallel_for_(cv::Range(0, kTexH), [&](const cv::Range& rows) {
    for (int y = rows.start; y < rows.end; ++y)
      for (int x = 0; x < kTexW; ++x) {
        const Vec3 p = UnitSphere((x + 0.5) / kTexW, (y + 0.5) / kTexH) * scale;
        const double mottle = Fbm(p, seed, 4);
        const double fine = ValueNoise(p * 4.0, seed + 7);
        const double vessel = std::abs(Fbm(p * 0.35, seed + 101, 3) - 0.5);
        const double v = std::clamp(1.0 - std::max(0.0, 0.035 - vessel) / 0.035, 0.0, 1.0);
        const Vec3 base = m->spec.albedo * (0.55 + 0.6 * mottle + 0.4 * (fine - 0.5));
        const Vec3 vessel_rgb(0.45, 0.05, 0.08);
        const Vec3 c = base * v + vessel_rgb * (1.0 - v);
        m->texture[static_cast<std::size_t>(y) * kTexW + x] =
            cv::Vec3b(cv::saturate_cast<unsigned char>(255 * c.x()), cv::saturate_cast<unsigned char>(255 * c.y()),
                      cv::saturate_cast<unsigned char>(255 * c.z()));
      }
  });
}

void MakeMesh(OrganMesh* m, std::uint32_t seed) {
  const OrganSpec& s = m->spec;
  const int cols = kSegments + 1;
  m->rest.resize(static_cast<std::size_t>(cols) * (kRings + 1));
  m->uv.resize(m->rest.size());
  for (int r = 0; r <= kRings; ++r)
    for (int c = 0; c < cols; ++c) {
      const double ss = double(c) / kSegments, tt = double(r) / kRings;
      const Vec3 dir = UnitSphere(ss, tt);
      const double relief = s.bumps_m * (2.0 * Fbm(dir * 5.0, seed + 500, 3) - 1.0);
      const Vec3 on = s.radii_m.cwiseProduct(dir);
      const Vec3 n = (dir.cwiseQuotient(s.radii_m)).normalized();
      const std::size_t i = static_cast<std::size_t>(r) * cols + c;
      m->rest[i] = s.centre_W + on + relief * n;
      m->uv[i] = {float(ss), float(tt)};
    }
  for (int r = 0; r < kRings; ++r)
    for (int c = 0; c < kSegments; ++c) {
      const std::uint32_t a = r * cols + c, b = a + 1, d = a + cols, e = d + 1;
      m->tris.insert(m->tris.end(), {a, d, b, b, d, e});
    }
  // Vertex normals from the relief-displaced mesh (area-weighted face normals).
  m->normal.assign(m->rest.size(), Vec3::Zero());
  for (std::size_t t = 0; t < m->tris.size(); t += 3) {
    const Vec3 &p0 = m->rest[m->tris[t]], &p1 = m->rest[m->tris[t + 1]], &p2 = m->rest[m->tris[t + 2]];
    const Vec3 fn = (p1 - p0).cross(p2 - p0);
    for (int k = 0; k < 3; ++k) m->normal[m->tris[t + k]] += fn;
  }
  for (std::size_t i = 0; i < m->normal.size(); ++i) {
    Vec3 n = m->normal[i];
    // Seam and pole duplicates: fall back to the ellipsoid's normal.
    if (n.norm() < 1e-15) n = (m->rest[i] - s.centre_W).cwiseQuotient(s.radii_m.cwiseProduct(s.radii_m));
    n.normalize();
    if (n.dot(m->rest[i] - s.centre_W) < 0) n = -n;  // outward
    m->normal[i] = n;
  }
  m->attr.resize(m->rest.size());
  for (std::size_t i = 0; i < m->rest.size(); ++i)
    m->attr[i] = {float(m->normal[i].x()), float(m->normal[i].y()), float(m->normal[i].z()), m->uv[i][0], m->uv[i][1]};
}

Pose3 LookAt(const EndoscopeSpec& e) {
  const Vec3 z = (e.look_at_W - e.position_W).normalized();
  Vec3 y = -(e.up_W - e.up_W.dot(z) * z);
  if (y.norm() < 1e-9) throw InputError("scenario: endoscope.up is parallel to the viewing direction");
  y.normalize();
  const Vec3 x = y.cross(z);
  Pose3 T = Pose3::Identity();
  T.linear().col(0) = x;
  T.linear().col(1) = y;
  T.linear().col(2) = z;
  T.translation() = e.position_W;
  return T;
}

/// v / |v| with one division (Eigen's normalized() divides each component).
inline Eigen::Vector3f Unit(const Eigen::Vector3f& v) { return v * (1.0f / std::sqrt(v.squaredNorm())); }

/// Radiance to 8-bit level: a highlight shoulder (x·(4/3)/(1 + x/3), reaching 1 at x = 3, so
/// bright metal near the lens is not clipped) and display gamma 1/2.2, tabulated over [0, 3].
constexpr int kToneSteps = 8192;
constexpr double kToneMax = 3.0;
const std::array<float, kToneSteps + 1>& ToneTable() {
  static const std::array<float, kToneSteps + 1> table = [] {
    std::array<float, kToneSteps + 1> t{};
    for (int i = 0; i <= kToneSteps; ++i) {
      const double x = kToneMax * i / kToneSteps;
      t[i] = float(255.0 * std::pow(std::min(1.0, x * (4.0 / 3.0) / (1.0 + x / 3.0)), 1.0 / 2.2));
    }
    return t;
  }();
  return table;
}

/// Three unit-variance noise samples from one 64-bit hash (splitmix64): each is the sum of two
/// 10-bit uniforms (triangular, variance 1/6), scaled.
void NoiseTriple(std::uint64_t key, float out[3]) {
  std::uint64_t z = key + 0x9e3779b97f4a7c15ULL;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  z ^= z >> 31;
  // The sum of two uniforms on {0, …, 1023}/1023, centred and scaled to unit variance (a
  // triangular distribution: a cheap stand-in for Gaussian sensor noise). One multiplication
  // instead of two divisions per channel: this runs for every pixel of both views.
  constexpr float kScale = static_cast<float>(2.449489742783178 / 1023.0);
  for (int c = 0; c < 3; ++c) {
    const auto s = static_cast<float>(((z >> (20 * c)) & 1023) + ((z >> (20 * c + 10)) & 1023));
    out[c] = (s - 1023.0f) * kScale;
  }
}


}  // namespace

void Scenario::Validate() const {
  auto fail = [](const std::string& what) { throw InputError("scenario: " + what); };
  if (!(fps > 0)) fail("fps must be positive");
  if (!(breathing_period_s > 0)) fail("breathing_period_s must be positive");
  if (endoscope.width < 16 || endoscope.height < 16) fail("endoscope.width/height must be at least 16");
  if (!(endoscope.baseline_m > 0) || !(endoscope.focal_px_at_1280 > 0)) fail("endoscope.baseline_m and focal_px_at_1280 must be positive");
  for (const OrganSpec* o : [&] {
         std::vector<const OrganSpec*> v{&wall};
         for (const auto& x : organs) v.push_back(&x);
         return v;
       }())
    if (!(o->radii_m.minCoeff() > 0)) fail("organ '" + o->name + "': radii must be positive");
  if (organs.size() > 60) fail("at most 60 organs");
  if (instruments.size() > 8) fail("at most 8 instruments");
  for (const auto& t : instruments) {
    if (t.keys.empty()) fail("instrument '" + t.name + "': needs at least one key");
    for (std::size_t k = 1; k < t.keys.size(); ++k)
      if (!(t.keys[k].t_s > t.keys[k - 1].t_s)) fail("instrument '" + t.name + "': key times must increase");
    if (!(t.shaft_radius_m > 0) || !(t.jaw_radius_m > 0) || !(t.jaw_length_m > 0) || !(t.wrist_length_m >= 0))
      fail("instrument '" + t.name + "': radii and lengths must be positive");
  }
  if (!task.commanded_instrument.empty() &&
      std::none_of(instruments.begin(), instruments.end(), [&](const auto& t) { return t.name == task.commanded_instrument; }))
    fail("task.commanded_instrument '" + task.commanded_instrument + "' is not an instrument");
  if (!task.target_organ.empty() &&
      std::none_of(organs.begin(), organs.end(), [&](const auto& o) { return o.name == task.target_organ; }))
    fail("task.target_organ '" + task.target_organ + "' is not an organ");
}

struct SyntheticRenderer::Impl {
  Scenario sc;
  StereoCalibration calib;
  Pose3 T_W_C = Pose3::Identity();
  RTCDevice device = nullptr;
  RTCScene scene = nullptr;
  std::vector<OrganMesh> meshes;  // wall first
  std::vector<ToolGeom> tools;
  std::vector<std::uint16_t> label_of_geom;
  std::vector<const OrganMesh*> mesh_of_geom;
  std::vector<const ToolGeom*> tool_of_geom;
  double f = 0, cx = 0, cy = 0;
  float light_power = 1.0f;
  std::vector<Eigen::Vector3f> dirs_W;  // per pixel: R_W_C · ((u − cx)/f, (v − cy)/f, 1), both views

  ~Impl() {
    if (scene) rtcReleaseScene(scene);
    for (auto& m : meshes)
      if (m.geom) rtcReleaseGeometry(m.geom);
    for (auto& t : tools)
      if (t.geom) rtcReleaseGeometry(t.geom);
    if (device) rtcReleaseDevice(device);
  }

  void PlaceTissue(double t) {
    const double phase = std::sin(2 * kPi * t / sc.breathing_period_s);
    for (auto& m : meshes) {
      auto* v = static_cast<float*>(rtcGetGeometryBufferData(m.geom, RTC_BUFFER_TYPE_VERTEX, 0));
      const double a = m.spec.breathing_m * phase;
      for (std::size_t i = 0; i < m.rest.size(); ++i) {
        // Organs rise and fall; the wall breathes radially.
        const Vec3 p = m.inside ? Vec3(m.spec.centre_W + (m.rest[i] - m.spec.centre_W) *
                                                             (1.0 + a / m.spec.radii_m.maxCoeff()))
                                : Vec3(m.rest[i] + a * Vec3::UnitZ());
        v[3 * i] = float(p.x());
        v[3 * i + 1] = float(p.y());
        v[3 * i + 2] = float(p.z());
      }
      rtcUpdateGeometryBuffer(m.geom, RTC_BUFFER_TYPE_VERTEX, 0);
      rtcCommitGeometry(m.geom);
    }
  }

  /// Shaft, wrist and jaws of instrument i as capsules (trocar/common/segment.hpp).
  std::vector<Capsule> ToolCapsules(std::size_t i, const InstrumentState& s) const {
    const InstrumentSpec& spec = sc.instruments[i];
    const Vec3 u = (s.tip_W - spec.trocar_W).normalized();
    const Vec3 w = AnyPerpendicular(u);
    const Vec3 jaw_base = s.tip_W - spec.jaw_length_m * u;
    const Vec3 wrist = jaw_base - spec.wrist_length_m * u;
    const double h = 0.5 * s.jaw_opening_rad;
    const Vec3 ja = jaw_base + spec.jaw_length_m * (std::cos(h) * u + std::sin(h) * w);
    const Vec3 jb = jaw_base + spec.jaw_length_m * (std::cos(h) * u - std::sin(h) * w);
    return {Capsule{Segment{spec.trocar_W, wrist}, spec.shaft_radius_m},
            Capsule{Segment{wrist, jaw_base}, 0.8 * spec.shaft_radius_m},
            Capsule{Segment{jaw_base, ja}, spec.jaw_radius_m},
            Capsule{Segment{jaw_base, jb}, spec.jaw_radius_m}};
  }

  void PlaceTools(const std::vector<InstrumentState>& states) {
    for (std::size_t i = 0; i < tools.size(); ++i) {
      const auto caps = ToolCapsules(i, states[i]);
      const Segment& shaft = caps[0].axis;
      for (int k = 0; k < ToolGeom::kShaftPieces; ++k)
        tools[i].caps[k] = Capsule{Segment{shaft.At(double(k) / ToolGeom::kShaftPieces),
                                           shaft.At(double(k + 1) / ToolGeom::kShaftPieces)},
                                   caps[0].radius_m};
      for (int k = 1; k < 4; ++k) tools[i].caps[ToolGeom::kShaftPieces + k - 1] = caps[k];
      rtcCommitGeometry(tools[i].geom);
    }
  }

  struct Hit {
    unsigned geom_id, prim_id;
    float u, v, t;
    Vec3 ng;
  };

  /// Radiance (linear RGB) of a hit seen along `dir` from `origin`, lit from `light` (single
  /// precision: colour needs no more, and it halves the shading time).
  Eigen::Vector3f Shade(const Hit& rh, const Eigen::Vector3f& origin, const Eigen::Vector3f& dir,
                        const Eigen::Vector3f& light) const {
    using V3 = Eigen::Vector3f;
    const V3 p = origin + rh.t * dir;
    const V3 v = -Unit(dir);
    V3 n, albedo;
    float ks;
    int shininess_log2;  // Blinn–Phong exponent 2^k, by repeated squaring
    const OrganMesh* m = mesh_of_geom[rh.geom_id];
    if (m) {
      const std::uint32_t* t = &m->tris[3 * rh.prim_id];
      const float b1 = rh.u, b2 = rh.v, b0 = 1.0f - b1 - b2;
      const OrganMesh::Attr &a0 = m->attr[t[0]], &a1 = m->attr[t[1]], &a2 = m->attr[t[2]];
      n = Unit(V3(b0 * a0.nx + b1 * a1.nx + b2 * a2.nx, b0 * a0.ny + b1 * a1.ny + b2 * a2.ny,
                  b0 * a0.nz + b1 * a1.nz + b2 * a2.nz));
      const float s = b0 * a0.s + b1 * a1.s + b2 * a2.s, tt = b0 * a0.t + b1 * a1.t + b2 * a2.t;
      // Bilinear texture lookup (nearest texels would make blocky, pixel-locking texture).
      const float fx = std::clamp(s * kTexW - 0.5f, 0.0f, kTexW - 1.001f), fy = std::clamp(tt * kTexH - 0.5f, 0.0f, kTexH - 1.001f);
      const int x0 = static_cast<int>(fx), y0 = static_cast<int>(fy);
      const float ax = fx - x0, ay = fy - y0;
      const cv::Vec3b* row0 = &m->texture[static_cast<std::size_t>(y0) * kTexW];
      const cv::Vec3b* row1 = row0 + kTexW;
      for (int ch = 0; ch < 3; ++ch)
        albedo[ch] = ((1 - ay) * ((1 - ax) * row0[x0][ch] + ax * row0[x0 + 1][ch]) +
                      ay * ((1 - ax) * row1[x0][ch] + ax * row1[x0 + 1][ch])) * (1.0f / 255.0f);
      ks = 0.22f;
      shininess_log2 = 5;  // 32: wet tissue
    } else {
      n = Unit(rh.ng.cast<float>());
      // Brushed steel with fine marks fixed to the tool (axial/circumferential coordinates), so
      // stereo matching finds texture on the shaft as it does on real, scratched instruments.
      const ToolGeom* tool = tool_of_geom[rh.geom_id];
      const Capsule& cap = tool->caps[rh.prim_id];
      const Vec3 w = (cap.axis.b - cap.axis.a).normalized(), e1 = AnyPerpendicular(w), e2 = w.cross(e1);
      const Vec3 q = p.cast<double>() - tool->caps[0].axis.a;
      const double along = std::abs(q.dot(w)), ang = std::atan2(q.dot(e2), q.dot(e1)) + kPi;
      const int i = std::min(ToolGeom::kGrainAlong - 1, static_cast<int>(along / 0.3 * ToolGeom::kGrainAlong));
      const int j = static_cast<int>(ang / (2 * kPi) * ToolGeom::kGrainAround) % ToolGeom::kGrainAround;
      albedo = V3(0.30f, 0.30f, 0.31f) * tool->grain[static_cast<std::size_t>(i) * ToolGeom::kGrainAround + j];
      ks = 0.55f;
      shininess_log2 = 4;  // 16: brushed steel
    }
    if (n.dot(v) < 0) n = -n;
    const V3 l_vec = light - p;
    const float inv_r2 = 1.0f / l_vec.squaredNorm(), inv_r = std::sqrt(inv_r2);
    const V3 l = l_vec * inv_r;
    const float e = light_power * (0.08f * 0.08f) * inv_r2;  // inverse-square fall-off, 1 at 8 cm
    const float diff = std::max(0.0f, n.dot(l));
    const V3 hvec = Unit(l + v);
    float spec = diff > 0 ? std::max(0.0f, n.dot(hvec)) : 0.0f;
    for (int k = 0; k < shininess_log2; ++k) spec *= spec;
    return albedo * (0.04f + diff * e) + V3::Constant(ks * spec * e);
  }

  void RenderView(const Vec3& centre_W, bool left, long index, cv::Mat* colour, cv::Mat* depth,
                  cv::Mat* labels) const {
    const int W = sc.endoscope.width, H = sc.endoscope.height;
    const Vec3 light = T_W_C * Vec3(0.5 * sc.endoscope.baseline_m, 0, 0);  // at the endoscope tip
    colour->create(H, W, CV_8UC3);
    if (left) {
      depth->create(H, W, CV_32F);
      labels->create(H, W, CV_16UC1);
    }
    const float sigma = static_cast<float>(sc.endoscope.noise_levels);
    const auto& tone = ToneTable();
    const Eigen::Vector3f origin_f = centre_W.cast<float>(), light_f = light.cast<float>();
    const std::uint32_t frame_key = Hash(static_cast<std::uint32_t>(index) * 2U + (left ? 0U : 1U) + sc.seed * 7919U);
    // Coherent primary rays in 4×4 packets (Embree's rtcIntersect16: ~5× single rays here).
    const int tiles_y = (H + 3) / 4, tiles_x = (W + 3) / 4;
    cv::parallel_for_(cv::Range(0, tiles_y), [&](const cv::Range& band) {
      RTCIntersectContext ctx;
      // Embree reads packets and their valid masks with aligned 64-byte loads.
      alignas(64) RTCRayHit16 rh;
      alignas(64) int valid[16];
      Eigen::Vector3f dirs[16];
      for (int ty = band.start; ty < band.end; ++ty)
        for (int tx = 0; tx < tiles_x; ++tx) {
          for (int k = 0; k < 16; ++k) {
            const int u = 4 * tx + k % 4, v = 4 * ty + k / 4;
            valid[k] = (u < W && v < H) ? -1 : 0;
            dirs[k] = valid[k] ? dirs_W[static_cast<std::size_t>(v) * W + u] : Eigen::Vector3f::UnitZ();
            rh.ray.org_x[k] = float(centre_W.x());
            rh.ray.org_y[k] = float(centre_W.y());
            rh.ray.org_z[k] = float(centre_W.z());
            rh.ray.dir_x[k] = float(dirs[k].x());
            rh.ray.dir_y[k] = float(dirs[k].y());
            rh.ray.dir_z[k] = float(dirs[k].z());
            rh.ray.tnear[k] = 0.0f;
            rh.ray.tfar[k] = std::numeric_limits<float>::infinity();
            rh.ray.mask[k] = 0xFFFFFFFFu;
            rh.ray.flags[k] = 0;
            rh.ray.time[k] = 0.0f;
            rh.hit.geomID[k] = RTC_INVALID_GEOMETRY_ID;
            rh.hit.instID[0][k] = RTC_INVALID_GEOMETRY_ID;
          }
          rtcInitIntersectContext(&ctx);
          ctx.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
          rtcIntersect16(valid, scene, &ctx, &rh);
          for (int k = 0; k < 16; ++k) {
            if (!valid[k]) continue;
            const int u = 4 * tx + k % 4, v = 4 * ty + k / 4;
            const bool hit = rh.hit.geomID[k] != RTC_INVALID_GEOMETRY_ID;
            Eigen::Vector3f rgb = Eigen::Vector3f::Zero();
            if (hit)
              rgb = Shade({rh.hit.geomID[k], rh.hit.primID[k], rh.hit.u[k], rh.hit.v[k], rh.ray.tfar[k],
                           Vec3(rh.hit.Ng_x[k], rh.hit.Ng_y[k], rh.hit.Ng_z[k])},
                          origin_f, dirs[k], light_f);
            if (left) {
              depth->at<float>(v, u) = hit ? rh.ray.tfar[k] : std::numeric_limits<float>::quiet_NaN();
              labels->at<std::uint16_t>(v, u) = hit ? label_of_geom[rh.hit.geomID[k]] : kLabelUnknown;
            }
            float noise[3];
            NoiseTriple((std::uint64_t(frame_key) << 32) | std::uint32_t(v * W + u), noise);
            auto& c = colour->at<cv::Vec3b>(v, u);
            for (int ch = 0; ch < 3; ++ch) {  // tone curve, gamma, 8 bits, sensor noise; BGR order
              const float x = std::clamp(rgb[2 - ch], 0.0f, float(kToneMax));
              c[ch] = cv::saturate_cast<unsigned char>(tone[static_cast<int>(x * (kToneSteps / kToneMax))] + sigma * noise[ch]);
            }
          }
        }
    });
  }
};

SyntheticRenderer::SyntheticRenderer(const Scenario& scenario) : impl_(std::make_unique<Impl>()) {
  scenario.Validate();
  Impl& m = *impl_;
  m.sc = scenario;
  const EndoscopeSpec& e = scenario.endoscope;
  m.f = e.focal_px_at_1280 * e.width / 1280.0;
  m.cx = 0.5 * (e.width - 1);
  m.cy = 0.5 * (e.height - 1);
  m.calib.width = e.width;
  m.calib.height = e.height;
  m.calib.left.K << m.f, 0, m.cx, 0, m.f, m.cy, 0, 0, 1;
  m.calib.right.K = m.calib.left.K;
  m.calib.left.distortion.assign(5, 0.0);
  m.calib.right.distortion.assign(5, 0.0);
  m.calib.t_right_left_m = Vec3(-e.baseline_m, 0, 0);
  m.T_W_C = LookAt(e);
  m.dirs_W.resize(static_cast<std::size_t>(e.width) * e.height);
  for (int v = 0; v < e.height; ++v)
    for (int u = 0; u < e.width; ++u)  // z in C = 1: a ray's tfar is its depth
      m.dirs_W[static_cast<std::size_t>(v) * e.width + u] =
          (m.T_W_C.linear() * Vec3((u - m.cx) / m.f, (v - m.cy) / m.f, 1.0)).cast<float>();
  m.light_power = static_cast<float>(e.light_power);

  m.device = rtcNewDevice(nullptr);
  if (!m.device) throw Error("synthetic renderer: cannot create an Embree device");
  m.scene = rtcNewScene(m.device);
  rtcSetSceneFlags(m.scene, RTC_SCENE_FLAG_DYNAMIC);
  rtcSetSceneBuildQuality(m.scene, RTC_BUILD_QUALITY_LOW);

  std::vector<const OrganSpec*> specs{&scenario.wall};
  for (const auto& o : scenario.organs) specs.push_back(&o);
  m.meshes.resize(specs.size());
  for (std::size_t k = 0; k < specs.size(); ++k) {
    OrganMesh& om = m.meshes[k];
    om.spec = *specs[k];
    om.inside = k == 0;
    om.label = static_cast<std::uint16_t>(kLabelFirstOrgan + k);
    MakeMesh(&om, scenario.seed * 1000U + static_cast<std::uint32_t>(k));
    MakeTexture(&om, scenario.seed * 1000U + static_cast<std::uint32_t>(k) + 17U);
    om.geom = rtcNewGeometry(m.device, RTC_GEOMETRY_TYPE_TRIANGLE);
    rtcSetNewGeometryBuffer(om.geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float), om.rest.size());
    auto* idx = static_cast<std::uint32_t*>(rtcSetNewGeometryBuffer(
        om.geom, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 3 * sizeof(std::uint32_t), om.tris.size() / 3));
    std::copy(om.tris.begin(), om.tris.end(), idx);
    rtcSetGeometryBuildQuality(om.geom, RTC_BUILD_QUALITY_REFIT);  // same topology every frame
    om.geom_id = rtcAttachGeometry(m.scene, om.geom);
  }
  m.tools.resize(scenario.instruments.size());
  for (std::size_t i = 0; i < m.tools.size(); ++i) {
    ToolGeom& t = m.tools[i];
    t.label = static_cast<std::uint16_t>(kLabelFirstInstrument + i);
    MakeGrain(&t);
    t.geom = rtcNewGeometry(m.device, RTC_GEOMETRY_TYPE_USER);
    rtcSetGeometryUserPrimitiveCount(t.geom, static_cast<unsigned>(t.caps.size()));
    rtcSetGeometryUserData(t.geom, &t);
    rtcSetGeometryBoundsFunction(t.geom, ToolBounds, nullptr);
    rtcSetGeometryIntersectFunction(t.geom, ToolIntersect);
    t.geom_id = rtcAttachGeometry(m.scene, t.geom);
  }
  const unsigned n_geom = static_cast<unsigned>(m.meshes.size() + m.tools.size());
  m.label_of_geom.assign(n_geom, kLabelUnknown);
  m.mesh_of_geom.assign(n_geom, nullptr);
  m.tool_of_geom.assign(n_geom, nullptr);
  for (const auto& om : m.meshes) {
    m.label_of_geom[om.geom_id] = om.label;
    m.mesh_of_geom[om.geom_id] = &om;
  }
  for (const auto& t : m.tools) {
    m.label_of_geom[t.geom_id] = t.label;
    m.tool_of_geom[t.geom_id] = &t;
  }
  m.PlaceTissue(0.0);
  m.PlaceTools(ScriptedStates(0.0));
  rtcCommitScene(m.scene);
}

SyntheticRenderer::~SyntheticRenderer() = default;

const StereoCalibration& SyntheticRenderer::calibration() const { return impl_->calib; }
const Pose3& SyntheticRenderer::T_W_C() const { return impl_->T_W_C; }
const Scenario& SyntheticRenderer::scenario() const { return impl_->sc; }

std::vector<InstrumentState> SyntheticRenderer::ScriptedStates(double t) const {
  std::vector<InstrumentState> out;
  for (const auto& spec : impl_->sc.instruments) {
    const auto& k = spec.keys;
    std::size_t j = 0;
    while (j + 1 < k.size() && k[j + 1].t_s <= t) ++j;
    InstrumentState s{k[j].tip_W, k[j].jaw_opening_rad};
    if (j + 1 < k.size() && t > k[j].t_s) {
      const double a = (t - k[j].t_s) / (k[j + 1].t_s - k[j].t_s);
      s.tip_W = (1 - a) * k[j].tip_W + a * k[j + 1].tip_W;
      s.jaw_opening_rad = (1 - a) * k[j].jaw_opening_rad + a * k[j + 1].jaw_opening_rad;
    }
    out.push_back(s);
  }
  return out;
}

StereoFrame SyntheticRenderer::Render(long index, double t, const std::vector<InstrumentState>* states) {
  Impl& m = *impl_;
  const std::vector<InstrumentState> scripted = states ? std::vector<InstrumentState>{} : ScriptedStates(t);
  const std::vector<InstrumentState>& use = states ? *states : scripted;
  if (use.size() != m.tools.size())
    throw InputError("synthetic renderer: " + std::to_string(use.size()) + " instrument states for " +
                     std::to_string(m.tools.size()) + " instruments");
  m.PlaceTissue(t);
  m.PlaceTools(use);
  rtcCommitScene(m.scene);

  StereoFrame f;
  f.index = index;
  f.stamp_s = t;
  f.source = "synthetic:" + m.sc.name + "#" + std::to_string(index);
  const Vec3 left_W = m.T_W_C.translation();
  const Vec3 right_W = m.T_W_C * Vec3(m.sc.endoscope.baseline_m, 0, 0);
  cv::Mat unused_d, unused_l;
  m.RenderView(left_W, true, index, &f.left, &f.depth_m, &f.labels);
  m.RenderView(right_W, false, index, &f.right, &unused_d, &unused_l);
  const Pose3 T_C_W = m.T_W_C.inverse();
  for (std::size_t i = 0; i < m.tools.size(); ++i) {
    const auto caps = m.ToolCapsules(i, use[i]);
    InstrumentPose p;
    p.label = m.tools[i].label;
    p.rcm_C = T_C_W * m.sc.instruments[i].trocar_W;
    p.tip_C = T_C_W * use[i].tip_W;
    p.wrist_C = T_C_W * caps[0].axis.b;
    p.radius_m = m.sc.instruments[i].shaft_radius_m;
    p.jaw_opening_rad = use[i].jaw_opening_rad;
    f.instruments.push_back(p);
  }
  return f;
}

std::vector<SyntheticRenderer::LabelledTriangle> SyntheticRenderer::Triangles() const {
  std::vector<LabelledTriangle> out;
  for (const auto& m : impl_->meshes) {
    const auto* v = static_cast<const float*>(rtcGetGeometryBufferData(m.geom, RTC_BUFFER_TYPE_VERTEX, 0));
    auto P = [&](std::uint32_t i) { return Vec3(v[3 * i], v[3 * i + 1], v[3 * i + 2]); };
    for (std::size_t t = 0; t < m.tris.size(); t += 3)
      out.push_back({P(m.tris[t]), P(m.tris[t + 1]), P(m.tris[t + 2]), m.label});
  }
  return out;
}

std::vector<SyntheticRenderer::LabelledCapsule> SyntheticRenderer::Capsules() const {
  std::vector<LabelledCapsule> out;
  for (const auto& t : impl_->tools)
    for (const auto& c : t.caps) out.push_back({c, t.label});
  return out;
}

}  // namespace trocar::datasets
