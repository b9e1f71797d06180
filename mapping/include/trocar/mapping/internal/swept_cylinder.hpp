#pragma once

#include "trocar/common/segment.hpp"
#include "trocar/common/types.hpp"

/// Exact contact of a cylinder of radius ρ swept along a ray with a cube or a capsule (see
/// RaycastScene). Exposed for the tests; not part of the stable API.
namespace trocar::mapping::internal {

/// The range [*t_min, *t_max] of the axial coordinate (x − c)·u over the points x of the box
/// [lo, hi] that lie within ρ of the line c + t u (u unit, ρ > 0). False when there is none.
bool BoxCylinderAxialRange(const Vec3& lo, const Vec3& hi, const Vec3& c, const Vec3& u, double rho,
                           double* t_min, double* t_max);
/// The same with (u, e1, e2) a right-handed orthonormal frame given by the caller (computed once
/// per ray rather than once per box).
bool BoxCylinderAxialRange(const Vec3& lo, const Vec3& hi, const Vec3& c, const Vec3& u,
                           const Vec3& e1, const Vec3& e2, double rho, double* t_min,
                           double* t_max);

/// The same for a ray (ρ = 0): the slab test.
bool BoxRayRange(const Vec3& lo, const Vec3& hi, const Vec3& c, const Vec3& u, double* t_min,
                 double* t_max);

/// The same for a capsule and ρ ≥ 0 (convex in the axis parameter: golden-section search).
bool CapsuleCylinderAxialRange(const Capsule& capsule, const Vec3& c, const Vec3& u, double rho,
                               double* t_min, double* t_max);

/// The first contact depth t ≥ 0 from an axial range: t_min clamped at 0, or false when the range
/// lies behind the origin (t_max < 0).
inline bool ContactDepth(double t_min, double t_max, double* t) {
  if (t_max < 0.0) return false;
  *t = t_min > 0.0 ? t_min : 0.0;
  return true;
}

}  // namespace trocar::mapping::internal
