#include "trocar/planning/hermite.hpp"

#include "trocar/common/status.hpp"

#include <gtest/gtest.h>

#include <random>

#include "test_config.hpp"

namespace trocar::planning {
namespace {

TEST(HermiteSegment, MatchesEndConditions) {
  const HermiteSegment h(1.0, Vec3(0, 0, 0), Vec3(0.1, 0, 0), 3.0, Vec3(0.02, 0.03, 0.04),
                         Vec3(0, 0, -0.05));
  EXPECT_TRUE(h.Position(1.0).isApprox(Vec3(0, 0, 0)));
  EXPECT_TRUE(h.Position(3.0).isApprox(Vec3(0.02, 0.03, 0.04), 1e-14));
  EXPECT_TRUE(h.Velocity(1.0).isApprox(Vec3(0.1, 0, 0), 1e-14));
  EXPECT_TRUE(h.Velocity(3.0).isApprox(Vec3(0, 0, -0.05), 1e-14));
  // Held at the ends outside [t0, t1].
  EXPECT_TRUE(h.Position(5.0).isApprox(Vec3(0.02, 0.03, 0.04), 1e-14));
  EXPECT_TRUE(h.Acceleration(5.0).isZero());
  EXPECT_THROW(HermiteSegment(1.0, Vec3::Zero(), Vec3::Zero(), 1.0, Vec3::Zero(), Vec3::Zero()),
               Error);
}

// Property: velocity and acceleration are the derivatives of position (central differences,
// O(h²) = 1e-12 relative; tolerance 1e-7 of the scale).
TEST(HermiteSegment, DerivativesMatchFiniteDifferences) {
  std::mt19937_64 rng(test::Seed());
  std::uniform_real_distribution<double> u(-0.1, 0.1);
  for (int i = 0; i < 10000; ++i) {
    const double t0 = u(rng), T = 0.5 + 10 * std::abs(u(rng));
    const HermiteSegment h(t0, Vec3(u(rng), u(rng), u(rng)), Vec3(u(rng), u(rng), u(rng)), t0 + T,
                           Vec3(u(rng), u(rng), u(rng)), Vec3(u(rng), u(rng), u(rng)));
    const double t = t0 + T * (0.01 + 0.98 * (u(rng) + 0.1) / 0.2);
    const double dt = 1e-5;
    const Vec3 fd_v = (h.Position(t + dt) - h.Position(t - dt)) / (2 * dt);
    const Vec3 fd_a = (h.Velocity(t + dt) - h.Velocity(t - dt)) / (2 * dt);
    ASSERT_LE((fd_v - h.Velocity(t)).norm(), 1e-7) << i;
    ASSERT_LE((fd_a - h.Acceleration(t)).norm(), 1e-6) << i;
  }
}

}  // namespace
}  // namespace trocar::planning
