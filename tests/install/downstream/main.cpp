#include <cmath>
#include <iostream>

#include "trocar/common/rcm.hpp"
#include "trocar/common/segment.hpp"
#include "trocar/common/version.hpp"
#include "trocar/runtime/closed_loop.hpp"

int main() {
  const trocar::Capsule a{{{0, 0, 0}, {0, 0, 0.1}}, 0.002};
  const trocar::Capsule b{{{0.01, -0.05, 0.05}, {0.01, 0.05, 0.05}}, 0.003};
  const double d = trocar::Distance(a, b).distance_m;
  const trocar::RcmFrame frame(trocar::Vec3::Zero(), trocar::Vec3::UnitZ());
  // The runtime's run length of the default task: start delay 0.5 s, phases 6 + 2 + 2 + 2 + 6 s, slack 60 s.
  const double run_s = trocar::runtime::RunDuration({}, trocar::datasets::TaskSpec{});
  std::cout << "downstream: trocar " << trocar::kVersion << ", capsule distance " << d << " m, run " << run_s << " s\n";
  return std::abs(d - 0.005) < 1e-12 && frame.origin_W().isZero() && std::abs(run_s - 78.5) < 1e-12 ? 0 : 1;
}
