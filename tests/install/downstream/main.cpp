#include <cmath>
#include <iostream>

#include "trocar/common/rcm.hpp"
#include "trocar/common/segment.hpp"
#include "trocar/common/version.hpp"

int main() {
  const trocar::Capsule a{{{0, 0, 0}, {0, 0, 0.1}}, 0.002};
  const trocar::Capsule b{{{0.01, -0.05, 0.05}, {0.01, 0.05, 0.05}}, 0.003};
  const double d = trocar::Distance(a, b).distance_m;
  const trocar::RcmFrame frame(trocar::Vec3::Zero(), trocar::Vec3::UnitZ());
  std::cout << "downstream: trocar " << trocar::kVersion << ", capsule distance " << d << " m\n";
  return std::abs(d - 0.005) < 1e-12 && frame.origin_W().isZero() ? 0 : 1;
}
