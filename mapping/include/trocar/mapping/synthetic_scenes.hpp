#pragma once

#include <vector>

#include "trocar/common/types.hpp"

/// Procedural voxel scenes with known geometry, for the depth-map regression suite, benchmarks
/// and tests. Each returns the centres of the voxels (of edge `resolution_m`, on OctoMap's grid:
/// voxel k spans [k·res, (k+1)·res)) to mark occupied.
namespace trocar::mapping::synthetic {

/// The slab of voxels with centres z ≥ z0 up to z0 + thickness, |x|, |y| ≤ half_width. With z0 on
/// the voxel grid (a multiple of the resolution) its lower face is exactly the plane z = z0.
std::vector<Vec3> Slab(double resolution_m, double z0, double thickness_m, double half_width_m);

/// The trocar of the synthetic abdomen: on the top of the cavity, inserted along −z.
inline const Vec3 kAbdomenTrocar(0.0, 0.0, 0.08);

/// A procedural abdominal cavity: the inner wall of an ellipsoid (semi-axes 0.12 × 0.10 × 0.08 m,
/// two voxels thick) with a 6 mm port around kAbdomenTrocar, a bladder (sphere, r = 3 cm) on the
/// floor and two neighbouring organs (ellipsoids), organ surfaces two voxels thick.
std::vector<Vec3> Abdomen(double resolution_m);

}  // namespace trocar::mapping::synthetic
