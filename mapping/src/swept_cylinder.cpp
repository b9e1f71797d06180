#include "trocar/mapping/internal/swept_cylinder.hpp"

#include <algorithm>
#include <cmath>

namespace trocar::mapping::internal {
namespace {

struct Range {
  double lo = INFINITY, hi = -INFINITY;
  void Add(double t) {
    lo = std::min(lo, t);
    hi = std::max(hi, t);
  }
  bool Empty() const { return lo > hi; }
};

// A relative slack for "inside" tests, so that contacts exactly on a face or edge are kept.
constexpr double kSlack = 1e-12;

}  // namespace

bool BoxRayRange(const Vec3& lo, const Vec3& hi, const Vec3& c, const Vec3& u, double* t_min,
                 double* t_max) {
  double t0 = -INFINITY, t1 = INFINITY;
  for (int k = 0; k < 3; ++k) {
    if (u[k] == 0.0) {
      if (c[k] < lo[k] || c[k] > hi[k]) return false;
      continue;
    }
    double a = (lo[k] - c[k]) / u[k], b = (hi[k] - c[k]) / u[k];
    if (a > b) std::swap(a, b);
    t0 = std::max(t0, a);
    t1 = std::min(t1, b);
    if (t0 > t1) return false;
  }
  *t_min = t0;
  *t_max = t1;
  return true;
}

bool BoxCylinderAxialRange(const Vec3& lo, const Vec3& hi, const Vec3& c, const Vec3& u, double rho,
                           double* t_min, double* t_max) {
  const Vec3 e1 = AnyPerpendicular(u);
  return BoxCylinderAxialRange(lo, hi, c, u, e1, u.cross(e1), rho, t_min, t_max);
}

bool BoxCylinderAxialRange(const Vec3& lo, const Vec3& hi, const Vec3& c, const Vec3& u,
                           const Vec3& e1, const Vec3& e2, double rho, double* t_min,
                           double* t_max) {
  Range r;
  const double rho2 = rho * rho;
  const double scale = (hi - lo).norm() + rho;
  // Vertices inside the cylinder.
  for (int m = 0; m < 8; ++m) {
    const Vec3 v((m & 1) ? hi.x() : lo.x(), (m & 2) ? hi.y() : lo.y(), (m & 4) ? hi.z() : lo.z());
    const Vec3 w = v - c;
    const double a = w.dot(u);
    if ((w - a * u).squaredNorm() <= rho2 * (1.0 + kSlack)) r.Add(a);
  }
  // Edges crossing the cylinder surface.
  for (int k = 0; k < 3; ++k) {
    const int k1 = (k + 1) % 3, k2 = (k + 2) % 3;
    Vec3 d = Vec3::Zero();
    d[k] = hi[k] - lo[k];
    const Vec3 dp = d - d.dot(u) * u;
    const double A = dp.squaredNorm();
    if (A <= 1e-30 * d.squaredNorm()) continue;  // parallel to the axis: its vertices decide
    for (int m = 0; m < 4; ++m) {
      Vec3 v0;
      v0[k] = lo[k];
      v0[k1] = (m & 1) ? hi[k1] : lo[k1];
      v0[k2] = (m & 2) ? hi[k2] : lo[k2];
      const Vec3 w0 = v0 - c;
      const double a0 = w0.dot(u);
      const Vec3 wp0 = w0 - a0 * u;
      const double B = wp0.dot(dp), C = wp0.squaredNorm() - rho2;
      const double disc = B * B - A * C;
      if (disc < 0.0) continue;
      const double sq = std::sqrt(disc);
      for (double s : {(-B - sq) / A, (-B + sq) / A}) {
        if (s >= -kSlack && s <= 1.0 + kSlack) r.Add(a0 + std::clamp(s, 0.0, 1.0) * d.dot(u));
      }
    }
  }
  // Face ellipses: the extreme points of (face plane ∩ cylinder surface) along u.
  for (int k = 0; k < 3; ++k) {
    if (std::abs(u[k]) < 1e-15) continue;  // face parallel to the axis: edges decide
    const int k1 = (k + 1) % 3, k2 = (k + 2) % 3;
    const double amp = std::sqrt(e1[k] * e1[k] + e2[k] * e2[k]);
    for (double F : {lo[k], hi[k]}) {
      const auto inside = [&](const Vec3& x) {
        const double tol = kSlack * scale;
        return x[k1] >= lo[k1] - tol && x[k1] <= hi[k1] + tol && x[k2] >= lo[k2] - tol &&
               x[k2] <= hi[k2] + tol;
      };
      if (amp < 1e-15) {  // u ⊥ face: the section is a circle of constant axial coordinate
        const double t = (F - c[k]) / u[k];
        const Vec3 p0 = c + t * u;
        double d2 = 0.0;
        for (int q : {k1, k2}) {
          const double ex = std::max({lo[q] - p0[q], 0.0, p0[q] - hi[q]});
          d2 += ex * ex;
        }
        if (d2 <= rho2 * (1.0 + kSlack)) r.Add(t);
        continue;
      }
      for (double sign : {1.0, -1.0}) {
        const Vec3 w = sign * (e1[k] * e1 + e2[k] * e2) / amp;  // unit, ⊥ u
        const double t = (F - c[k] - rho * w[k]) / u[k];
        const Vec3 x = c + t * u + rho * w;
        if (inside(x)) r.Add(t);
      }
    }
  }
  if (r.Empty()) return false;
  *t_min = r.lo;
  *t_max = r.hi;
  return true;
}

bool CapsuleCylinderAxialRange(const Capsule& cap, const Vec3& c, const Vec3& u, double rho,
                               double* t_min, double* t_max) {
  const Vec3 d = cap.axis.b - cap.axis.a;
  const Vec3 w0 = cap.axis.a - c;
  const double a0 = w0.dot(u), da = d.dot(u);
  const Vec3 wp0 = w0 - a0 * u, dp = d - da * u;
  const double R = rho + cap.radius_m;
  // Axis points whose ball reaches the cylinder: ‖wp0 + s dp‖ ≤ ρ + r_c, an interval of s.
  double s_lo = 0.0, s_hi = 1.0;
  const double A = dp.squaredNorm(), B = wp0.dot(dp), C = wp0.squaredNorm() - R * R;
  if (A > 0.0) {
    const double disc = B * B - A * C;
    if (disc < 0.0) return false;
    const double sq = std::sqrt(disc);
    s_lo = std::max(0.0, (-B - sq) / A);
    s_hi = std::min(1.0, (-B + sq) / A);
    if (s_lo > s_hi) return false;
  } else if (C > 0.0) {
    return false;
  }
  // Lateral reach of the ball at the axis point: how far before/after its centre it meets the
  // cylinder (r_c inside the cylinder, sqrt(r_c² − (p − ρ)²) outside it).
  const auto reach = [&](double s) {
    const double p = (wp0 + s * dp).norm();
    const double e = std::max(0.0, p - rho);
    return std::sqrt(std::max(0.0, cap.radius_m * cap.radius_m - e * e));
  };
  const auto lower = [&](double s) { return a0 + s * da - reach(s); };   // convex in s
  const auto upper = [&](double s) { return -(a0 + s * da + reach(s)); };  // convex in s
  const auto minimise = [&](auto f) {
    double lo = s_lo, hi = s_hi;
    const double g = 0.6180339887498949;
    double x1 = hi - g * (hi - lo), x2 = lo + g * (hi - lo);
    double f1 = f(x1), f2 = f(x2);
    for (int it = 0; it < 90 && hi - lo > 1e-15; ++it) {
      if (f1 <= f2) {
        hi = x2, x2 = x1, f2 = f1, x1 = hi - g * (hi - lo), f1 = f(x1);
      } else {
        lo = x1, x1 = x2, f1 = f2, x2 = lo + g * (hi - lo), f2 = f(x2);
      }
    }
    return std::min({f1, f2, f(s_lo), f(s_hi)});
  };
  *t_min = minimise(lower);
  *t_max = -minimise(upper);
  return true;
}

}  // namespace trocar::mapping::internal
