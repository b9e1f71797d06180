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

}  // namespace trocar
