#include "trocar/datasets/synthetic_scene.hpp"

#include <embree3/rtcore.h>
#include <opencv2/core.hpp>
#include <opencv2/core/utility.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <sstream>
#include <cstdint>
#include <cstring>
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
  std::vector<std::uint32_t> texture;  // kTexW × kTexH linear RGB albedo, 8 bits each, R lowest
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
        const auto byte = [](double val) { return static_cast<std::uint32_t>(cv::saturate_cast<unsigned char>(255 * val)); };
        m->texture[static_cast<std::size_t>(y) * kTexW + x] = byte(c.x()) | byte(c.y()) << 8 | byte(c.z()) << 16;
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
  if (y.norm() < 1e-9) throw ConfigError("scenario: endoscope.up is parallel to the viewing direction");
  y.normalize();
  const Vec3 x = y.cross(z);
  Pose3 T = Pose3::Identity();
  T.linear().col(0) = x;
  T.linear().col(1) = y;
  T.linear().col(2) = z;
  T.translation() = e.position_W;
  return T;
}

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

/// Sensor noise and quantisation of one 4 × 4 packet, written as plain loops over the 16 lanes
/// so that the compiler vectorises them (they run for every pixel of both views). level[c][k]:
/// lane k's tone-mapped level (0–255, before noise) of channel c in RGB order; pixel[k]: its
/// index in the image; out[k]: its BGR bytes.
///
/// The noise: three unit-variance samples per pixel, each the sum of two 10-bit uniforms
/// (triangular, variance 1/6, scaled: a cheap stand-in for Gaussian sensor noise), from two
/// 32-bit hashes keyed by the frame and view (key_a, key_b) of a hash of the pixel index, so the
/// samples of different pixels, views and frames are unrelated (no fixed shift maps one view's
/// noise onto another's, which a stereo matcher could lock onto).
void NoisyQuantise(const float level[3][16], const std::uint32_t pixel[16], std::uint32_t key_a,
                   std::uint32_t key_b, float sigma, std::uint8_t out[16][3]) {
  std::uint32_t ha[16], hb[16];
  for (int k = 0; k < 16; ++k) {
    const std::uint32_t hp = Hash(pixel[k]);
    ha[k] = Hash(hp ^ key_a);
    hb[k] = Hash(hp ^ key_b);
  }
  const float scale = sigma * static_cast<float>(2.449489742783178 / 1023.0);
  float noisy[3][16];
  for (int k = 0; k < 16; ++k) {
    const std::uint32_t s0 = (ha[k] & 1023u) + ((ha[k] >> 10) & 1023u);
    const std::uint32_t s1 = ((ha[k] >> 20) & 1023u) + (hb[k] & 1023u);
    const std::uint32_t s2 = ((hb[k] >> 10) & 1023u) + ((hb[k] >> 20) & 1023u);
    noisy[0][k] = level[0][k] + scale * (static_cast<float>(static_cast<int>(s0)) - 1023.0f);
    noisy[1][k] = level[1][k] + scale * (static_cast<float>(static_cast<int>(s1)) - 1023.0f);
    noisy[2][k] = level[2][k] + scale * (static_cast<float>(static_cast<int>(s2)) - 1023.0f);
  }
  for (int c = 0; c < 3; ++c)
    for (int k = 0; k < 16; ++k) {  // round to the nearest level, within 0–255
      const float x = std::min(255.0f, std::max(0.0f, noisy[c][k])) + 0.5f;
      out[k][2 - c] = static_cast<std::uint8_t>(static_cast<int>(x));
    }
}

}  // namespace

void Scenario::Validate() const {
  auto fail = [](const std::string& what) { throw ConfigError("scenario: " + what); };
  // Physical ranges (a laparoscopic scene: centimetres across, an endoscope's camera): beyond them
  // the renderer's numbers overflow (a light power of 1e308 crashed it) or a frame takes gigabytes.
  const auto range = [&](double v, double lo, double hi, const std::string& key, const char* unit) {
    if (!(v >= lo && v <= hi)) {
      std::ostringstream os;
      os << key << " = " << v << ": must be in [" << lo << ", " << hi << "]" << unit;
      fail(os.str());
    }
  };
  range(fps, 0.1, 1000.0, "fps", " Hz");
  range(breathing_period_s, 0.1, 600.0, "breathing_period_s", " s");
  range(endoscope.width, 16, 8192, "endoscope.width", " px");
  range(endoscope.height, 16, 8192, "endoscope.height", " px");
  range(endoscope.baseline_m, 1e-4, 0.1, "endoscope.baseline_m", " m");
  range(endoscope.focal_px_at_1280, 10.0, 1e5, "endoscope.focal_px_at_1280", " px");
  range(endoscope.light_power, 1e-3, 100.0, "endoscope.light_power", "");
  range(endoscope.noise_levels, 0.0, 255.0, "endoscope.noise_levels", " levels");
  const ImageDegradations& dg = endoscope.degradations;
  range(dg.specular_gain, 0.0, 20.0, "endoscope.degradations.specular_gain", "");
  range(dg.vignetting, 0.0, 0.95, "endoscope.degradations.vignetting", "");
  range(dg.defocus_blur_px, 0.0, 20.0, "endoscope.degradations.defocus_blur_px", " px");
  for (int c = 0; c < 3; ++c) range(dg.right_gain_rgb[c], 0.05, 20.0, "endoscope.degradations.right_gain_rgb", "");
  range(dg.haze_per_m, 0.0, 1000.0, "endoscope.degradations.haze_per_m", " /m");
  range(dg.haze_level, 0.0, 1.0, "endoscope.degradations.haze_level", "");
  if (!endoscope.position_W.allFinite() || endoscope.position_W.norm() > 1.0) fail("endoscope.position_m must be within 1 m of W's origin");
  if (!endoscope.look_at_W.allFinite() || endoscope.look_at_W.norm() > 1.0) fail("endoscope.look_at_m must be within 1 m of W's origin");
  for (const OrganSpec* o : [&] {
         std::vector<const OrganSpec*> v{&wall};
         for (const auto& x : organs) v.push_back(&x);
         return v;
       }()) {
    const std::string who = "organ '" + o->name + "': ";
    if (!(o->radii_m.minCoeff() > 0) || !(o->radii_m.maxCoeff() <= 1.0)) fail(who + "radii must be in (0, 1] m");
    if (!o->centre_W.allFinite() || o->centre_W.norm() > 1.0) fail(who + "centre_m must be within 1 m of W's origin");
    if (!(o->albedo.minCoeff() >= 0.0 && o->albedo.maxCoeff() <= 1.0)) fail(who + "albedo must be in [0, 1]");
    range(o->bumps_m, 0.0, 0.05, who + "bumps_m", " m");
    range(o->breathing_m, 0.0, 0.05, who + "breathing_m", " m");
  }
  if (organs.size() > 60) fail("at most 60 organs");
  if (instruments.size() > 8) fail("at most 8 instruments");
  for (const auto& t : instruments) {
    if (t.psm) {
      const PsmDrive& d = *t.psm;
      const std::string who = "instrument '" + t.name + "': psm: ";
      if (!t.keys.empty()) fail(who + "scripted keys and joint keys are exclusive");
      if (d.chain.size() < 6) fail(who + "the arm and tool need at least 6 joints (yaw, pitch, insertion, roll, wrist pitch, wrist yaw), got " + std::to_string(d.chain.size()));
      if (!((d.aim_W - t.trocar_W).norm() > 0)) fail(who + "aim must differ from the trocar");
      if (d.keys.empty()) fail(who + "needs at least one joint key");
      for (std::size_t k = 0; k < d.keys.size(); ++k) {
        const JointKey& jk = d.keys[k];
        const std::string at = who + "joint_keys[" + std::to_string(k) + "]: ";
        if (k > 0 && !(jk.t_s > d.keys[k - 1].t_s)) fail(at + "times must increase");
        if (jk.q.size() != d.chain.size()) fail(at + std::to_string(jk.q.size()) + " joint values for " + std::to_string(d.chain.size()) + " joints");
        const std::size_t bad = d.chain.FirstOutOfLimits(jk.q);
        if (bad < jk.q.size()) {
          const DhJoint& j = d.chain.joints()[bad];
          fail(at + j.name + " = " + std::to_string(jk.q[bad]) + " outside [" + std::to_string(j.q_min) + ", " + std::to_string(j.q_max) + "]");
        }
      }
    } else if (t.keys.empty()) {
      fail("instrument '" + t.name + "': needs at least one key");
    }
    for (std::size_t k = 1; k < t.keys.size(); ++k)
      if (!(t.keys[k].t_s > t.keys[k - 1].t_s)) fail("instrument '" + t.name + "': key times must increase");
    if (!t.trocar_W.allFinite() || t.trocar_W.norm() > 1.0) fail("instrument '" + t.name + "': trocar_m must be within 1 m of W's origin");
    for (const InstrumentKey& k : t.keys) {
      if (!k.tip_W.allFinite() || k.tip_W.norm() > 1.0 || !std::isfinite(k.t_s) || std::abs(k.t_s) > 1e6)
        fail("instrument '" + t.name + "': key tips must lie within 1 m of W's origin, times within 1e6 s");
    }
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
  float tissue_ks = 0.22f;  // × degradations.specular_gain
  /// The primary rays of one 4 × 4 tile of pixels (lane k: column k % 4, row k / 4), structure of
  /// arrays as Embree's packets take them: directions R_W_C · ((u − cx)/f, (v − cy)/f, 1) (z in
  /// C = 1: a ray's tfar is its depth), the same for both views; lanes past the image's edge are
  /// invalid.
  struct TileRays {
    alignas(64) float x[16];
    alignas(64) float y[16];
    alignas(64) float z[16];
    alignas(64) int valid[16];
  };
  std::vector<TileRays> tile_rays;  // row-major over the tiles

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
    const double h = 0.5 * s.jaw_opening_rad;
    if (s.wrist) {  // from the arm's kinematics: the wrist may bend
      const Vec3 uj = (s.tip_W - s.wrist->jaw_base_W).normalized();
      const Vec3 w = s.wrist->jaw_axis_W.cross(uj).normalized();  // the jaws open in the plane ⊥ the axis
      const Vec3& base = s.wrist->jaw_base_W;
      const Vec3 ja = base + spec.jaw_length_m * (std::cos(h) * uj + std::sin(h) * w);
      const Vec3 jb = base + spec.jaw_length_m * (std::cos(h) * uj - std::sin(h) * w);
      return {Capsule{Segment{spec.trocar_W, s.wrist->wrist_W}, spec.shaft_radius_m},
              Capsule{Segment{s.wrist->wrist_W, base}, 0.8 * spec.shaft_radius_m},
              Capsule{Segment{base, ja}, spec.jaw_radius_m},
              Capsule{Segment{base, jb}, spec.jaw_radius_m}};
    }
    const Vec3 u = (s.tip_W - spec.trocar_W).normalized();
    const Vec3 w = AnyPerpendicular(u);
    const Vec3 jaw_base = s.tip_W - spec.jaw_length_m * u;
    const Vec3 wrist = jaw_base - spec.wrist_length_m * u;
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

  /// Radiance (linear RGB, rgb[c][k]) of the 16 lanes of a traced packet seen from `origin`
  /// along dir[k], lit from `light`: Blinn–Phong with a texture albedo on tissue and brushed
  /// steel on the instruments; lanes that hit nothing are black. Single precision (colour needs
  /// no more), and in three passes so that the arithmetic runs on all lanes at once: the
  /// per-lane lookups (triangle attributes, texels, instrument grain), the bilinear texture
  /// blend, then the lighting; the last two are plain loops over the lanes that the compiler
  /// vectorises.
  void ShadePacket(const RTCRayHit16& rh, const TileRays& rays, const Eigen::Vector3f& origin,
                   const Eigen::Vector3f& light, float rgb[3][16]) const {
    const int* valid = rays.valid;
    const float *dx = rays.x, *dy = rays.y, *dz = rays.z;
    alignas(64) float nx[16], ny[16], nz[16], t[16], ks[16], r[16], g[16], b[16], ax[16], ay[16];
    alignas(64) std::uint32_t w00[16], w10[16], w01[16], w11[16];
    alignas(64) int textured[16], sharp[16];
    for (int k = 0; k < 16; ++k) {
      const bool hit = valid[k] && rh.hit.geomID[k] != RTC_INVALID_GEOMETRY_ID;
      nx[k] = ny[k] = 0.0f, nz[k] = 1.0f, t[k] = hit ? rh.ray.tfar[k] : 1.0f;
      ks[k] = r[k] = g[k] = b[k] = ax[k] = ay[k] = 0.0f;
      w00[k] = w10[k] = w01[k] = w11[k] = 0u;
      textured[k] = sharp[k] = 0;
      if (!hit) continue;
      const OrganMesh* m = mesh_of_geom[rh.hit.geomID[k]];
      if (m) {
        const std::uint32_t* tri = &m->tris[3 * rh.hit.primID[k]];
        const float b1 = rh.hit.u[k], b2 = rh.hit.v[k], b0 = 1.0f - b1 - b2;
        const OrganMesh::Attr &a0 = m->attr[tri[0]], &a1 = m->attr[tri[1]], &a2 = m->attr[tri[2]];
        nx[k] = b0 * a0.nx + b1 * a1.nx + b2 * a2.nx;
        ny[k] = b0 * a0.ny + b1 * a1.ny + b2 * a2.ny;
        nz[k] = b0 * a0.nz + b1 * a1.nz + b2 * a2.nz;
        const float ts = b0 * a0.s + b1 * a1.s + b2 * a2.s, tt = b0 * a0.t + b1 * a1.t + b2 * a2.t;
        // Bilinear texture lookup (nearest texels would make blocky, pixel-locking texture).
        const float fx = std::clamp(ts * kTexW - 0.5f, 0.0f, kTexW - 1.001f);
        const float fy = std::clamp(tt * kTexH - 0.5f, 0.0f, kTexH - 1.001f);
        const int x0 = static_cast<int>(fx), y0 = static_cast<int>(fy);
        ax[k] = fx - x0, ay[k] = fy - y0;
        const std::uint32_t* row0 = &m->texture[static_cast<std::size_t>(y0) * kTexW + x0];
        w00[k] = row0[0], w10[k] = row0[1], w01[k] = row0[kTexW], w11[k] = row0[kTexW + 1];
        textured[k] = 1;
        ks[k] = tissue_ks;
        sharp[k] = 1;  // exponent 32: wet tissue
      } else {
        const Eigen::Vector3f ng(rh.hit.Ng_x[k], rh.hit.Ng_y[k], rh.hit.Ng_z[k]);
        nx[k] = ng.x(), ny[k] = ng.y(), nz[k] = ng.z();
        // Brushed steel with fine marks fixed to the tool (axial/circumferential coordinates), so
        // stereo matching finds texture on the shaft as it does on real, scratched instruments.
        const ToolGeom* tool = tool_of_geom[rh.hit.geomID[k]];
        const Capsule& cap = tool->caps[rh.hit.primID[k]];
        const Vec3 w = (cap.axis.b - cap.axis.a).normalized(), e1 = AnyPerpendicular(w), e2 = w.cross(e1);
        const Vec3 q = (origin + t[k] * Eigen::Vector3f(dx[k], dy[k], dz[k])).cast<double>() - tool->caps[0].axis.a;
        const double along = std::abs(q.dot(w)), ang = std::atan2(q.dot(e2), q.dot(e1)) + kPi;
        const int i = std::min(ToolGeom::kGrainAlong - 1, static_cast<int>(along / 0.3 * ToolGeom::kGrainAlong));
        const int j = static_cast<int>(ang / (2 * kPi) * ToolGeom::kGrainAround) % ToolGeom::kGrainAround;
        const float grain = tool->grain[static_cast<std::size_t>(i) * ToolGeom::kGrainAround + j];
        r[k] = 0.30f * grain, g[k] = 0.30f * grain, b[k] = 0.31f * grain;
        ks[k] = 0.55f;  // exponent 16: brushed steel
      }
    }
    // Texels are RGBA bytes: channel c of word w is (w >> 8c) & 255.
    for (int c = 0; c < 3; ++c) {
      float* out = c == 0 ? r : (c == 1 ? g : b);
      for (int k = 0; k < 16; ++k) {
        const auto ch = [c](std::uint32_t w) { return static_cast<float>(static_cast<int>((w >> (8 * c)) & 255u)); };
        const float v = ((1 - ay[k]) * ((1 - ax[k]) * ch(w00[k]) + ax[k] * ch(w10[k])) +
                         ay[k] * ((1 - ax[k]) * ch(w01[k]) + ax[k] * ch(w11[k]))) * (1.0f / 255.0f);
        out[k] = textured[k] ? v : out[k];
      }
    }
    const float power = light_power * (0.08f * 0.08f);  // inverse-square fall-off, 1 at 8 cm
    const float ox = origin.x(), oy = origin.y(), oz = origin.z();
    const float Lx = light.x(), Ly = light.y(), Lz = light.z();
    alignas(64) float out_r[16], out_g[16], out_b[16];
    for (int k = 0; k < 16; ++k) {
      const float px = ox + t[k] * dx[k], py = oy + t[k] * dy[k], pz = oz + t[k] * dz[k];
      const float id = 1.0f / std::sqrt(dx[k] * dx[k] + dy[k] * dy[k] + dz[k] * dz[k]);
      const float vx = -dx[k] * id, vy = -dy[k] * id, vz = -dz[k] * id;  // towards the eye
      const float in = 1.0f / std::sqrt(nx[k] * nx[k] + ny[k] * ny[k] + nz[k] * nz[k]);
      float mx = nx[k] * in, my = ny[k] * in, mz = nz[k] * in;
      const float flip = mx * vx + my * vy + mz * vz < 0.0f ? -1.0f : 1.0f;  // the side seen
      mx *= flip, my *= flip, mz *= flip;
      const float lx = Lx - px, ly = Ly - py, lz = Lz - pz;
      const float inv_r2 = 1.0f / (lx * lx + ly * ly + lz * lz), inv_r = std::sqrt(inv_r2);
      const float ux = lx * inv_r, uy = ly * inv_r, uz = lz * inv_r;
      const float e = power * inv_r2;
      const float diff = std::max(0.0f, mx * ux + my * uy + mz * uz);
      const float hx = ux + vx, hy = uy + vy, hz = uz + vz;
      const float ih = 1.0f / std::sqrt(hx * hx + hy * hy + hz * hz);
      float spec = diff > 0.0f ? std::max(0.0f, (mx * hx + my * hy + mz * hz) * ih) : 0.0f;
      spec *= spec, spec *= spec, spec *= spec, spec *= spec;  // ^16
      spec = sharp[k] ? spec * spec : spec;                    // ^32
      const float lit = 0.04f + diff * e, gloss = ks[k] * spec * e;
      out_r[k] = r[k] * lit + gloss;
      out_g[k] = g[k] * lit + gloss;
      out_b[k] = b[k] * lit + gloss;
    }
    std::copy(out_r, out_r + 16, rgb[0]);
    std::copy(out_g, out_g + 16, rgb[1]);
    std::copy(out_b, out_b + 16, rgb[2]);
  }

  /// The lens and sensor effects of `ImageDegradations` on a shaded packet (linear light):
  /// vignetting, the right camera's gain, smoke haze along the ray.
  void Degrade(const RTCRayHit16& rh, bool left, int tx, int ty, float rgb[3][16]) const {
    const ImageDegradations& dg = sc.endoscope.degradations;
    if (dg.vignetting == 0.0 && dg.haze_per_m == 0.0 && (left || dg.right_gain_rgb == Vec3::Ones())) return;
    const float r2_corner = static_cast<float>(cx * cx + cy * cy);
    for (int k = 0; k < 16; ++k) {
      const float du = static_cast<float>(4 * tx + k % 4 - cx), dv = static_cast<float>(4 * ty + k / 4 - cy);
      float gain = 1.0f - static_cast<float>(dg.vignetting) * (du * du + dv * dv) / r2_corner;
      const bool hit = rh.hit.geomID[k] != RTC_INVALID_GEOMETRY_ID;
      // tfar is depth (rays have z = 1 in C): the ray length is tfar·|dir|.
      const float length = hit ? rh.ray.tfar[k] * std::sqrt(rh.ray.dir_x[k] * rh.ray.dir_x[k] +
                                                             rh.ray.dir_y[k] * rh.ray.dir_y[k] +
                                                             rh.ray.dir_z[k] * rh.ray.dir_z[k])
                               : std::numeric_limits<float>::infinity();
      const float transmit = dg.haze_per_m > 0.0 ? std::exp(-static_cast<float>(dg.haze_per_m) * length) : 1.0f;
      const float air = static_cast<float>(dg.haze_level) * (1.0f - transmit);
      for (int c = 0; c < 3; ++c) {
        const float g = left ? 1.0f : static_cast<float>(dg.right_gain_rgb[c]);
        rgb[c][k] = g * gain * (rgb[c][k] * transmit + air);
      }
    }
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
    const std::uint32_t key_a = Hash(frame_key ^ 0x68e31da4U), key_b = Hash(frame_key ^ 0xb5297a4dU);
    // Coherent primary rays in 4×4 packets (Embree's rtcIntersect16: ~5× single rays here).
    const int tiles_y = (H + 3) / 4, tiles_x = (W + 3) / 4;
    cv::parallel_for_(cv::Range(0, tiles_y), [&](const cv::Range& band) {
      RTCIntersectContext ctx;
      // Embree reads packets and their valid masks with aligned 64-byte loads.
      alignas(64) RTCRayHit16 rh;
      for (int ty = band.start; ty < band.end; ++ty)
        for (int tx = 0; tx < tiles_x; ++tx) {
          const TileRays& tr = tile_rays[static_cast<std::size_t>(ty) * tiles_x + tx];
          const int* valid = tr.valid;
          for (int k = 0; k < 16; ++k) {
            rh.ray.org_x[k] = origin_f.x();
            rh.ray.org_y[k] = origin_f.y();
            rh.ray.org_z[k] = origin_f.z();
            rh.ray.dir_x[k] = tr.x[k];
            rh.ray.dir_y[k] = tr.y[k];
            rh.ray.dir_z[k] = tr.z[k];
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
          alignas(64) float rgb[3][16], level[3][16];
          alignas(64) std::uint32_t pixel[16];
          ShadePacket(rh, tr, origin_f, light_f, rgb);
          Degrade(rh, left, tx, ty, rgb);
          for (int k = 0; k < 16; ++k) {
            const int u = 4 * tx + k % 4, v = 4 * ty + k / 4;
            pixel[k] = static_cast<std::uint32_t>(v * W + u);
            if (left && valid[k]) {
              const bool hit = rh.hit.geomID[k] != RTC_INVALID_GEOMETRY_ID;
              depth->at<float>(v, u) = hit ? rh.ray.tfar[k] : std::numeric_limits<float>::quiet_NaN();
              labels->at<std::uint16_t>(v, u) = hit ? label_of_geom[rh.hit.geomID[k]] : kLabelUnknown;
            }
            for (int c = 0; c < 3; ++c)  // tone curve and gamma (ToneTable)
              level[c][k] = tone[static_cast<int>(std::clamp(rgb[c][k], 0.0f, float(kToneMax)) * float(kToneSteps / kToneMax))];
          }
          std::uint8_t bgr[16][3];
          NoisyQuantise(level, pixel, key_a, key_b, sigma, bgr);
          for (int r = 0; r < 4 && 4 * ty + r < H; ++r) {  // the tile's rows, clipped at the image edge
            const int n = std::min(4, W - 4 * tx);
            std::memcpy(colour->ptr<std::uint8_t>(4 * ty + r) + 3 * (4 * tx), bgr[4 * r], static_cast<std::size_t>(3 * n));
          }
        }
    });
    const double blur = sc.endoscope.degradations.defocus_blur_px * W / 640.0;
    if (blur > 0.0) cv::GaussianBlur(*colour, *colour, cv::Size(0, 0), blur, blur, cv::BORDER_REFLECT);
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
  const int tiles_x = (e.width + 3) / 4, tiles_y = (e.height + 3) / 4;
  m.tile_rays.resize(static_cast<std::size_t>(tiles_x) * tiles_y);
  for (int ty = 0; ty < tiles_y; ++ty)
    for (int tx = 0; tx < tiles_x; ++tx)
      for (int k = 0; k < 16; ++k) {
        const int u = 4 * tx + k % 4, v = 4 * ty + k / 4;
        Impl::TileRays& tr = m.tile_rays[static_cast<std::size_t>(ty) * tiles_x + tx];
        tr.valid[k] = (u < e.width && v < e.height) ? -1 : 0;
        const Eigen::Vector3f d = tr.valid[k] ? Eigen::Vector3f((m.T_W_C.linear() * Vec3((u - m.cx) / m.f, (v - m.cy) / m.f, 1.0)).cast<float>())
                                              : Eigen::Vector3f::UnitZ();
        tr.x[k] = d.x(), tr.y[k] = d.y(), tr.z[k] = d.z();
      }
  m.light_power = static_cast<float>(e.light_power);
  m.tissue_ks = static_cast<float>(0.22 * e.degradations.specular_gain);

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
Pose3 EndoscopePose(const EndoscopeSpec& endoscope) { return LookAt(endoscope); }

const Pose3& SyntheticRenderer::T_W_C() const { return impl_->T_W_C; }
const Scenario& SyntheticRenderer::scenario() const { return impl_->sc; }

namespace {

/// The state of a PSM-driven instrument at time t: joint keys interpolated linearly, then the
/// chain's forward kinematics from the arm's base at the trocar (PsmDrive).
InstrumentState PsmState(const InstrumentSpec& spec, double t) {
  const PsmDrive& d = *spec.psm;
  const auto& k = d.keys;
  std::size_t j = 0;
  while (j + 1 < k.size() && k[j + 1].t_s <= t) ++j;
  std::vector<double> q = k[j].q;
  double jaw = k[j].jaw_opening_rad;
  if (j + 1 < k.size() && t > k[j].t_s) {
    const double a = (t - k[j].t_s) / (k[j + 1].t_s - k[j].t_s);
    for (std::size_t i = 0; i < q.size(); ++i) q[i] = (1 - a) * k[j].q[i] + a * k[j + 1].q[i];
    jaw = (1 - a) * k[j].jaw_opening_rad + a * k[j + 1].jaw_opening_rad;
  }
  // The base's orientation: the least rotation taking the straight shaft (joints but the
  // insertion at zero) onto the aim direction.
  std::vector<double> straight(q.size(), 0.0);
  straight[2] = q[2];
  const Vec3 shaft_base = d.chain.T_base_frame(straight, 4).linear().col(2);
  Pose3 T_W_base = Pose3::Identity();
  T_W_base.linear() = Eigen::Quaterniond::FromTwoVectors(shaft_base, (d.aim_W - spec.trocar_W).normalized()).toRotationMatrix();
  T_W_base.translation() = spec.trocar_W;
  const Pose3 wrist = T_W_base * d.chain.T_base_frame(q, 4), yaw = T_W_base * d.chain.T_base_frame(q, 6);
  const Pose3 tip = T_W_base * d.chain.T_base_tip(q);
  InstrumentState s;
  s.jaw_opening_rad = jaw;
  s.wrist = InstrumentState::Wrist{wrist.translation(), yaw.translation(), yaw.linear().col(2)};
  s.tip_W = yaw.translation() + spec.jaw_length_m * tip.linear().col(2);
  return s;
}

}  // namespace

std::vector<InstrumentState> SyntheticRenderer::ScriptedStates(double t) const {
  std::vector<InstrumentState> out;
  for (const auto& spec : impl_->sc.instruments) {
    if (spec.psm) {
      out.push_back(PsmState(spec, t));
      continue;
    }
    const auto& k = spec.keys;
    std::size_t j = 0;
    while (j + 1 < k.size() && k[j + 1].t_s <= t) ++j;
    InstrumentState s{k[j].tip_W, k[j].jaw_opening_rad, std::nullopt};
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
    throw ConfigError("synthetic renderer: " + std::to_string(use.size()) + " instrument states for " +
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
