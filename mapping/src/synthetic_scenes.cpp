#include "trocar/mapping/synthetic_scenes.hpp"

#include <algorithm>
#include <cmath>

#include "trocar/common/assert.hpp"

namespace trocar::mapping::synthetic {
namespace {

// Voxel centres of the grid within [lo, hi].
template <typename Inside>
void AddVoxels(double res, const Vec3& lo, const Vec3& hi, Inside inside, std::vector<Vec3>* out) {
  const auto first = [&](double v) { return (std::floor(v / res) + 0.5) * res; };
  for (double x = first(lo.x()); x <= hi.x(); x += res) {
    for (double y = first(lo.y()); y <= hi.y(); y += res) {
      for (double z = first(lo.z()); z <= hi.z(); z += res) {
        if (inside(Vec3(x, y, z))) out->emplace_back(x, y, z);
      }
    }
  }
}

// Points outside an ellipsoid (centre c, semi-axes e) by at most `thickness` along its normal
// (first-order distance (‖q‖ − 1) / ‖∇‖q‖‖ with q = (p − c) ./ e). inward flips the side.
void AddShell(double res, const Vec3& c, const Vec3& e, double thickness, bool inward,
              const Vec3& port, double port_radius, std::vector<Vec3>* out) {
  const Vec3 pad = Vec3::Constant(thickness + res);
  AddVoxels(res, c - e - pad, c + e + pad, [&](const Vec3& p) {
    const Vec3 q = (p - c).cwiseQuotient(e);
    const double n = q.norm();
    const double d = (n - 1.0) / (q.cwiseQuotient(e) / std::max(n, 1e-12)).norm();
    const double side = inward ? -d : d;
    return side >= 0.0 && side < thickness && (p - port).norm() >= port_radius;
  }, out);
}

}  // namespace

std::vector<Vec3> Slab(double res, double z0, double thickness, double half_width) {
  TROCAR_THROW_UNLESS(res > 0.0 && thickness > 0.0 && half_width > 0.0, "res=", res,
                      " thickness=", thickness, " half_width=", half_width);
  std::vector<Vec3> out;
  AddVoxels(res, Vec3(-half_width, -half_width, z0), Vec3(half_width, half_width, z0 + thickness),
            [&](const Vec3& p) { return p.z() >= z0; }, &out);
  return out;
}

std::vector<Vec3> Abdomen(double res) {
  TROCAR_THROW_UNLESS(res > 0.0, "resolution_m=", res);
  std::vector<Vec3> out;
  const double thick = 2 * res;
  AddShell(res, Vec3::Zero(), Vec3(0.12, 0.10, 0.08), thick, false, kAbdomenTrocar, 0.006, &out);
  const Vec3 nowhere = Vec3::Constant(1e9);
  AddShell(res, Vec3(0.0, 0.0, -0.05), Vec3(0.03, 0.03, 0.03), thick, true, nowhere, 0.0, &out);
  AddShell(res, Vec3(0.05, 0.03, -0.04), Vec3(0.035, 0.025, 0.02), thick, true, nowhere, 0.0, &out);
  AddShell(res, Vec3(-0.05, -0.02, -0.045), Vec3(0.03, 0.035, 0.02), thick, true, nowhere, 0.0, &out);
  return out;
}

}  // namespace trocar::mapping::synthetic
