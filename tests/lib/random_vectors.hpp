#pragma once

#include <random>

#include "trocar/common/types.hpp"

namespace trocar::test {

/// A direction uniform on the unit sphere (normalised Gaussian vector; redrawn if nearly zero).
inline Vec3 RandomUnitVector(std::mt19937_64& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  Vec3 v;
  do v = {n(rng), n(rng), n(rng)};
  while (v.norm() < 1e-6);
  return v.normalized();
}

}  // namespace trocar::test
