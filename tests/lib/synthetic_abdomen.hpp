#pragma once

#include <octomap/OcTree.h>

#include <cmath>

#include "trocar/common/types.hpp"
#include "trocar/mapping/tissue_map.hpp"

/// A procedural abdominal cavity at a given resolution, for benchmarks and regression scenes: the
/// inner wall of an ellipsoid (semi-axes 0.12 × 0.10 × 0.08 m, two voxels thick) with a 6 mm port
/// at the top where the trocar sits, a bladder (sphere, r = 3 cm) on the floor and two neighbouring
/// organs (ellipsoids). The trocar is at kTrocar, inserted along −z.
namespace trocar::test {

inline const Vec3 kAbdomenTrocar(0.0, 0.0, 0.08);

inline void AddShell(octomap::OcTree& tree, double res, const Vec3& c, const Vec3& semi,
                     double thickness, const Vec3& port, double port_radius) {
  const Vec3 lo = c - semi - Vec3::Constant(thickness), hi = c + semi + Vec3::Constant(thickness);
  for (double x = lo.x(); x <= hi.x(); x += res) {
    for (double y = lo.y(); y <= hi.y(); y += res) {
      for (double z = lo.z(); z <= hi.z(); z += res) {
        const Vec3 p(x, y, z);
        const Vec3 q = (p - c).cwiseQuotient(semi);
        // Distance to the ellipsoid surface, to first order: (‖q‖ − 1) / ‖∇‖q‖‖.
        const double n = q.norm();
        const Vec3 grad = q.cwiseQuotient(semi) / std::max(n, 1e-12);
        const double d = (n - 1.0) / grad.norm();
        if (d < 0.0 || d > thickness) continue;  // the shell grows outwards from the surface
        if ((p - port).norm() < port_radius) continue;
        tree.updateNode(octomap::point3d(static_cast<float>(x), static_cast<float>(y),
                                         static_cast<float>(z)),
                        true, true);
      }
    }
  }
}

/// Fills `map` (its resolution) with the cavity.
inline void MakeAbdomen(mapping::TissueMap& map) {
  auto& tree = const_cast<octomap::OcTree&>(*static_cast<const octomap::OcTree*>(map.octree()));
  const double res = map.resolution_m();
  const double thick = 2 * res;
  AddShell(tree, res, Vec3::Zero(), Vec3(0.12, 0.10, 0.08), thick, kAbdomenTrocar, 0.006);
  // Organs: surfaces only (their inside is never seen), grown inwards by the same thickness.
  const auto organ = [&](const Vec3& c, const Vec3& semi) {
    AddShell(tree, res, c, semi - Vec3::Constant(thick), thick, Vec3::Constant(1e9), 0.0);
  };
  organ(Vec3(0.0, 0.0, -0.05), Vec3(0.03, 0.03, 0.03));        // bladder
  organ(Vec3(0.05, 0.03, -0.04), Vec3(0.035, 0.025, 0.02));     // neighbouring organ
  organ(Vec3(-0.05, -0.02, -0.045), Vec3(0.03, 0.035, 0.02));  // another
  tree.updateInnerOccupancy();
}

}  // namespace trocar::test
