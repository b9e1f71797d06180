#pragma once

#include <octomap/OcTree.h>

#include <cmath>
#include <limits>

#include "trocar/common/types.hpp"

/// Exact voxel traversal (Amanatides & Woo 1987) of an OctoMap at its finest resolution, in double
/// precision, written independently of trocar's Embree scene: the entry distance of the ray into
/// the first occupied voxel, or max_range when there is none before it. Voxel k spans
/// [k·res, (k+1)·res) on each axis, OctoMap's key convention (keys are offset by 2^15).
namespace trocar::test {

inline double TraverseFirstOccupied(const octomap::OcTree& tree, const Vec3& o, const Vec3& d,
                                    double max_range) {
  const double res = tree.getResolution();
  Eigen::Vector3i cell, step;
  Vec3 t_max, t_delta;
  for (int k = 0; k < 3; ++k) {
    cell[k] = static_cast<int>(std::floor(o[k] / res));
    if (d[k] > 0) {
      step[k] = 1;
      t_max[k] = ((cell[k] + 1) * res - o[k]) / d[k];
      t_delta[k] = res / d[k];
    } else if (d[k] < 0) {
      step[k] = -1;
      t_max[k] = (cell[k] * res - o[k]) / d[k];
      t_delta[k] = -res / d[k];
    } else {
      step[k] = 0;
      t_max[k] = std::numeric_limits<double>::infinity();
      t_delta[k] = std::numeric_limits<double>::infinity();
    }
  }
  double t = 0.0;
  while (t <= max_range) {
    const octomap::point3d centre(static_cast<float>((cell[0] + 0.5) * res),
                                  static_cast<float>((cell[1] + 0.5) * res),
                                  static_cast<float>((cell[2] + 0.5) * res));
    const octomap::OcTreeNode* n = tree.search(centre);
    if (n != nullptr && tree.isNodeOccupied(n)) return t;
    int k = 0;
    if (t_max[1] < t_max[k]) k = 1;
    if (t_max[2] < t_max[k]) k = 2;
    t = t_max[k];
    t_max[k] += t_delta[k];
    cell[k] += step[k];
  }
  return max_range;
}

}  // namespace trocar::test
