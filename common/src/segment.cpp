#include "trocar/common/segment.hpp"

#include <algorithm>
#include <cmath>

namespace trocar {
namespace {

double Clamp01(double x) { return std::clamp(x, 0.0, 1.0); }

// Below this sine of the angle between the segments they are treated as parallel. The interior
// solution is then ill-posed, and the parallel rule is off the true minimum by at most
// length · sin(angle), i.e. 1e-12 of the segment length.
constexpr double kParallelSine = 1e-12;

}  // namespace

Vec3 ClosestPointOnSegment(const Segment& S, const Vec3& x, double* s_out) noexcept {
  const Vec3 d = S.b - S.a;
  const double dd = d.squaredNorm();
  const double s = dd > 0.0 ? Clamp01((x - S.a).dot(d) / dd) : 0.0;
  if (s_out != nullptr) *s_out = s;
  return S.At(s);
}

SegmentClosestPoints ClosestPoints(const Segment& P, const Segment& Q) noexcept {
  const Vec3 d1 = P.b - P.a;
  const Vec3 d2 = Q.b - Q.a;
  const Vec3 r = P.a - Q.a;
  const double a = d1.squaredNorm();
  const double e = d2.squaredNorm();
  const double b = d1.dot(d2);
  const double c = d1.dot(r);
  const double f = d2.dot(r);

  // Points first: the closest point of the other segment is its clamped projection.
  if (!(a > 0.0) || !(e > 0.0)) {
    const double s = a > 0.0 ? Clamp01(-c / a) : 0.0;
    const double t = (a > 0.0 || !(e > 0.0)) ? 0.0 : Clamp01(f / e);
    const Vec3 p = P.a + s * d1;
    const Vec3 q = Q.a + t * d2;
    return {s, t, p, q};
  }

  // Stationary point of ‖P(s) − Q(t)‖² on the infinite lines, s = (b f − c e) / (a e − b²).
  // a e − b² = ‖d1 × d2‖² = a e sin²(angle) loses ~eps / sin² of relative precision to
  // cancellation, harmless while sin² > 1e-6 (angles above a milliradian: the common case, kept
  // cheap). Below that the same quantities are formed from cross products, which do not cancel:
  // with w = Q.a − P.a and n = d1 × d2, s = det[w, d2, n] / ‖n‖².
  double s = 0.0;
  const double denom = a * e - b * b;
  if (denom > 1e-6 * a * e) {
    s = (b * f - c * e) / denom;
  } else {
    const Vec3 n = d1.cross(d2);
    const double nn = n.squaredNorm();
    // Parallel to within kParallelSine: every s is stationary; keep s = 0 (Lumelsky's rule), and
    // the clamping below then finds the minimum, which for parallel lines lies at an endpoint.
    if (nn > kParallelSine * kParallelSine * a * e) s = (-r).cross(d2).dot(n) / nn;
  }
  s = Clamp01(s);
  // The distance is a convex function of (s, t): with s clamped, the best t for it is exact; if
  // that t leaves [0, 1], clamp it and re-optimise s for the clamped t (Lumelsky's case analysis).
  double t = (b * s + f) / e;
  if (t < 0.0) {
    t = 0.0;
    s = Clamp01(-c / a);
  } else if (t > 1.0) {
    t = 1.0;
    s = Clamp01((b - c) / a);
  }
  const Vec3 p = P.a + s * d1;
  const Vec3 q = Q.a + t * d2;
  return {s, t, p, q};
}

Vec3 AnyPerpendicular(const Vec3& v) noexcept {
  if (!(v.squaredNorm() > 0.0)) return Vec3::UnitX();
  Eigen::Index axis = 0;
  v.cwiseAbs().minCoeff(&axis);
  return v.cross(Vec3::Unit(axis)).normalized();
}

CapsuleDistance Distance(const Capsule& A, const Capsule& B) noexcept {
  CapsuleDistance out;
  out.axes = ClosestPoints(A.axis, B.axis);
  const Vec3 gap = out.axes.q - out.axes.p;
  const double gap_norm = out.axes.distance_m();
  if (gap_norm > 0.0) {
    out.direction = gap / gap_norm;
  } else {
    const Vec3 dA = A.axis.b - A.axis.a;
    const Vec3 dB = B.axis.b - B.axis.a;
    const Vec3 n = dA.cross(dB);
    if (n.squaredNorm() > kParallelSine * kParallelSine * dA.squaredNorm() * dB.squaredNorm() &&
        n.squaredNorm() > 0.0) {
      out.direction = n.normalized();
    } else {
      out.direction = AnyPerpendicular(dA.squaredNorm() > 0.0 ? dA : dB);
    }
  }
  out.distance_m = gap_norm - (A.radius_m + B.radius_m);
  out.vector = out.direction * out.distance_m;
  out.surface_a = out.axes.p + A.radius_m * out.direction;
  out.surface_b = out.axes.q - B.radius_m * out.direction;
  return out;
}

Vec3 ClosestPointOnTriangle(const Vec3& x, const Vec3& a, const Vec3& b, const Vec3& c) noexcept {
  const Vec3 ab = b - a, ac = c - a, ax = x - a;
  const double d1 = ab.dot(ax), d2 = ac.dot(ax);
  if (d1 <= 0.0 && d2 <= 0.0) return a;
  const Vec3 bx = x - b;
  const double d3 = ab.dot(bx), d4 = ac.dot(bx);
  if (d3 >= 0.0 && d4 <= d3) return b;
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0) return a + (d1 / (d1 - d3)) * ab;
  const Vec3 cx = x - c;
  const double d5 = ab.dot(cx), d6 = ac.dot(cx);
  if (d6 >= 0.0 && d5 <= d6) return c;
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0) return a + (d2 / (d2 - d6)) * ac;
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0) return b + ((d4 - d3) / ((d4 - d3) + (d5 - d6))) * (c - b);
  const double denom = va + vb + vc;
  if (!(denom > 0.0)) {  // degenerate triangle: its longest edge
    Vec3 best = ClosestPointOnSegment({a, b}, x);
    for (const Segment& e : {Segment{b, c}, Segment{c, a}}) {
      const Vec3 q = ClosestPointOnSegment(e, x);
      if ((q - x).squaredNorm() < (best - x).squaredNorm()) best = q;
    }
    return best;
  }
  return a + ab * (vb / denom) + ac * (vc / denom);
}

double SegmentTriangleDistance(const Segment& S, const Vec3& a, const Vec3& b, const Vec3& c) noexcept {
  // Does S cross the triangle? Signed volumes of S's end points against its plane, then the
  // crossing point's barycentric signs.
  const Vec3 n = (b - a).cross(c - a);
  const double da = n.dot(S.a - a), db = n.dot(S.b - a);
  if ((da <= 0.0 && db >= 0.0) || (da >= 0.0 && db <= 0.0)) {
    if (da != db) {
      const Vec3 p = S.a + (da / (da - db)) * (S.b - S.a);
      const double u = n.dot((b - a).cross(p - a)), v = n.dot((c - b).cross(p - b)), w = n.dot((a - c).cross(p - c));
      if ((u >= 0.0 && v >= 0.0 && w >= 0.0) || (u <= 0.0 && v <= 0.0 && w <= 0.0)) return 0.0;
    }
  }
  double best = (ClosestPointOnTriangle(S.a, a, b, c) - S.a).norm();
  best = std::min(best, (ClosestPointOnTriangle(S.b, a, b, c) - S.b).norm());
  for (const Segment& e : {Segment{a, b}, Segment{b, c}, Segment{c, a}}) {
    const SegmentClosestPoints cp = ClosestPoints(S, e);
    best = std::min(best, (cp.q - cp.p).norm());
  }
  return best;
}

std::optional<Capsule> ClipFromRcm(const Capsule& c, const Vec3& rcm, double clip) noexcept {
  Capsule out = c;
  const Vec3 u = c.axis.b - c.axis.a;
  const double len = u.norm();
  if (len <= 0.0) return (c.axis.a - rcm).norm() > clip ? std::optional<Capsule>(c) : std::nullopt;
  const Vec3 d = u / len;
  const double sa = (c.axis.a - rcm).dot(d), sb = (c.axis.b - rcm).dot(d);
  if (sb <= clip) return std::nullopt;
  if (sa < clip) out.axis.a = c.axis.a + (clip - sa) * d;
  return out;
}

}  // namespace trocar
