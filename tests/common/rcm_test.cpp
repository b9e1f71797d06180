#include "trocar/common/rcm.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>

#include "random_vectors.hpp"
#include "test_config.hpp"

namespace trocar {
namespace {

constexpr double kEps = 1e-12;
constexpr double kPi = std::numbers::pi;

using test::RandomUnitVector;

// Case: DESIGN.md's axis convention on a generic axis.
TEST(RcmFrame, AxisConvention) {
  const Vec3 axis(0.3, -0.2, -1.0);
  const RcmFrame f(Vec3(0.1, 0.2, 0.3), axis);
  const Mat3 R = f.R_W_R();
  EXPECT_TRUE(R.col(2).isApprox(axis.normalized(), kEps));
  EXPECT_NEAR(R.col(0).dot(R.col(2)), 0.0, kEps);
  // x is world x projected onto the plane normal to z (same direction as the projection).
  const Vec3 proj = Vec3::UnitX() - Vec3::UnitX().dot(R.col(2)) * R.col(2);
  EXPECT_TRUE(R.col(0).isApprox(proj.normalized(), kEps));
  EXPECT_TRUE(R.col(1).isApprox(R.col(2).cross(R.col(0)), kEps));
  EXPECT_NEAR((R.transpose() * R - Mat3::Identity()).norm(), 0.0, kEps);
  EXPECT_NEAR(R.determinant(), 1.0, kEps);
  EXPECT_TRUE(f.origin_W().isApprox(Vec3(0.1, 0.2, 0.3)));
}

// Case: z parallel to world x: x is the world y axis.
TEST(RcmFrame, AxisAlongWorldX) {
  for (double sign : {1.0, -1.0}) {
    const RcmFrame f(Vec3::Zero(), sign * Vec3::UnitX());
    EXPECT_TRUE(f.R_W_R().col(0).isApprox(Vec3::UnitY(), kEps));
    EXPECT_TRUE(f.R_W_R().col(2).isApprox(sign * Vec3::UnitX(), kEps));
    EXPECT_NEAR(f.R_W_R().determinant(), 1.0, kEps);
  }
}

TEST(RcmFrame, RejectsBadAxis) {
  EXPECT_THROW(RcmFrame(Vec3::Zero(), Vec3::Zero()), Error);
  EXPECT_THROW(RcmFrame(Vec3::Zero(), Vec3(NAN, 0, 1)), Error);
  EXPECT_THROW(RcmFrame(Vec3(INFINITY, 0, 0), Vec3::UnitZ()), Error);
  try {
    RcmFrame(Vec3::Zero(), Vec3::Zero());
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("axis"), std::string::npos) << e.what();
  }
}

// Case: the R z axis is θ = 0; R x is (θ, φ) = (π/2, 0); R y is (π/2, π/2).
TEST(RcmFrame, DirectionsOfTheAxes) {
  const RcmFrame f(Vec3(1, 2, 3), Vec3(0, 0, -1));
  EXPECT_TRUE(f.Direction_W(0, 0).isApprox(Vec3(0, 0, -1), kEps));
  EXPECT_TRUE(f.Direction_W(kPi / 2, 0).isApprox(f.R_W_R().col(0), kEps));
  EXPECT_TRUE(f.Direction_W(kPi / 2, kPi / 2).isApprox(f.R_W_R().col(1), kEps));
  RodConfig c;
  ASSERT_EQ(f.TipToConfig(Vec3(1, 2, 2.9), &c), Status::kOk);
  EXPECT_NEAR(c.theta_rad, 0.0, kEps);
  EXPECT_NEAR(c.depth_m, 0.1, kEps);
}

// Property: (θ, φ, d) → tip → (θ, φ, d) and tip → config → tip, over random frames.
TEST(RcmFrame, RoundTripProperty) {
  std::mt19937_64 rng(test::Seed());
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  const std::size_t n = test::PropertyCases();
  std::size_t failures = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const Vec3 rcm = 0.2 * Vec3(u01(rng) - 0.5, u01(rng) - 0.5, u01(rng) - 0.5);
    const RcmFrame f(rcm, RandomUnitVector(rng));
    const RodConfig c{kPi * u01(rng), 2 * kPi * u01(rng), 1e-6 + 0.3 * u01(rng)};
    const Vec3 tip = f.ConfigToTip_W(c);
    RodConfig back;
    bool ok = f.TipToConfig(tip, &back) == Status::kOk;
    ok = ok && std::abs(back.depth_m - c.depth_m) <= kEps && back.phi_rad >= 0.0 &&
         back.phi_rad < 2 * kPi && (f.ConfigToTip_W(back) - tip).norm() <= kEps;
    // θ and φ are well conditioned away from the poles: 1e-9 rad there (rounding of a 0.2 m
    // offset is ~1e-17 m, relative to depths down to 1e-6 m).
    if (std::sin(c.theta_rad) > 1e-3) {
      ok = ok && std::abs(back.theta_rad - c.theta_rad) <= 1e-9 &&
           std::abs(std::remainder(back.phi_rad - c.phi_rad, 2 * kPi)) <= 1e-9;
    }
    if (!ok && ++failures <= 5) {
      ADD_FAILURE() << "case " << i << ": θ=" << c.theta_rad << " φ=" << c.phi_rad
                    << " d=" << c.depth_m << " → θ=" << back.theta_rad << " φ=" << back.phi_rad
                    << " d=" << back.depth_m;
    }
  }
  EXPECT_EQ(failures, 0u);
}

TEST(RcmFrame, TipAtRcmIsAnError) {
  const RcmFrame f(Vec3(0.1, 0, 0), Vec3::UnitZ());
  RodConfig c{1, 2, 3};
  EXPECT_EQ(f.TipToConfig(Vec3(0.1, 0, 0), &c), Status::kInvalidInput);
  EXPECT_EQ(f.TipToConfig(Vec3(NAN, 0, 0), &c), Status::kInvalidInput);
  EXPECT_EQ(c.theta_rad, 1.0);  // untouched
}

// Truth for eqs. (4)–(6): the kinematics of a rigid rod through the RCM. A material point of the
// rod at distance s from the RCM moves as x(t) = c + (s + d(t) − d(0)) u(θ(t), φ(t)); its velocity
// is the central finite difference of that, with the tip (s = d) as a special case.
TEST(RodVelocity, MatchesRigidRodKinematics) {
  std::mt19937_64 rng(test::Seed() + 7);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  const std::size_t n = test::PropertyCases();
  std::size_t failures = 0;
  constexpr double kH = 1e-6;  // [s] finite-difference step
  for (std::size_t i = 0; i < n; ++i) {
    const RcmFrame f(0.1 * Vec3(u01(rng), u01(rng), u01(rng)), RandomUnitVector(rng));
    const RodConfig c{0.1 + 1.3 * u01(rng), 2 * kPi * u01(rng), 0.01 + 0.2 * u01(rng)};
    const Vec3 rate(u01(rng) - 0.5, u01(rng) - 0.5, 0.1 * (u01(rng) - 0.5));  // θ̇, φ̇, ḋ
    const double s = c.depth_m * u01(rng);
    const auto material = [&](double t, double dist) {
      const RodConfig ct{c.theta_rad + rate.x() * t, c.phi_rad + rate.y() * t,
                         c.depth_m + rate.z() * t};
      return Vec3(f.origin_W() + (dist + rate.z() * t) * f.Direction_W(ct.theta_rad, ct.phi_rad));
    };
    const Vec3 tip_velocity = (material(kH, c.depth_m) - material(-kH, c.depth_m)) / (2 * kH);
    const Vec3 point_truth = (material(kH, s) - material(-kH, s)) / (2 * kH);
    const Vec3 tip = f.ConfigToTip_W(c);
    Vec3 point_velocity, tip_back;
    bool ok = TipToPointVelocity(f.origin_W(), tip, tip_velocity, s, &point_velocity) == Status::kOk;
    // Central differences are O(h²) accurate: ~1e-12 relative here; 1e-8 m/s is generous.
    ok = ok && (point_velocity - point_truth).norm() <= 1e-8;
    if (s > 1e-4) {
      ok = ok && PointToTipVelocity(f.origin_W(), tip, point_velocity, s, &tip_back) == Status::kOk &&
           (tip_back - tip_velocity).norm() <= 1e-9 * (1.0 + c.depth_m / s);
    }
    if (!ok && ++failures <= 5) {
      ADD_FAILURE() << "case " << i << ": ours=" << point_velocity.transpose()
                    << " truth=" << point_truth.transpose();
    }
  }
  EXPECT_EQ(failures, 0u);
}

// Case: the tip itself (s = d) moves with the tip velocity; the RCM point only axially.
TEST(RodVelocity, EndsOfTheRod) {
  const Vec3 rcm(0, 0, 0), tip(0, 0, 0.1), v(0.01, -0.02, 0.03);
  Vec3 out;
  ASSERT_EQ(TipToPointVelocity(rcm, tip, v, 0.1, &out), Status::kOk);
  EXPECT_TRUE(out.isApprox(v, kEps));
  ASSERT_EQ(TipToPointVelocity(rcm, tip, v, 0.0, &out), Status::kOk);
  EXPECT_TRUE(out.isApprox(Vec3(0, 0, 0.03), kEps));
  ASSERT_EQ(TipToPointVelocity(rcm, tip, v, 0.05, &out), Status::kOk);
  EXPECT_TRUE(out.isApprox(Vec3(0.005, -0.01, 0.03), kEps));
}

TEST(RodVelocity, DegenerateInputsAreErrorsNotNaN) {
  const Vec3 rcm(0.1, 0.2, 0.3);
  Vec3 out(7, 7, 7);
  EXPECT_EQ(TipToPointVelocity(rcm, rcm, Vec3(1, 0, 0), 0.01, &out), Status::kInvalidInput);
  EXPECT_EQ(PointToTipVelocity(rcm, rcm, Vec3(1, 0, 0), 0.01, &out), Status::kInvalidInput);
  EXPECT_EQ(PointToTipVelocity(rcm, rcm + Vec3(0, 0, 0.1), Vec3(1, 0, 0), 0.0, &out),
            Status::kInvalidInput);
  EXPECT_EQ(TipToPointVelocity(rcm, rcm + Vec3(0, 0, 0.1), Vec3(NAN, 0, 0), 0.01, &out),
            Status::kInvalidInput);
  EXPECT_EQ(TipToPointVelocity(rcm, rcm + Vec3(0, 0, 0.1), Vec3(1, 0, 0), -0.01, &out),
            Status::kInvalidInput);
  EXPECT_EQ(out, Vec3(7, 7, 7));  // untouched
  Vec3 u;
  EXPECT_EQ(RodDirection(rcm, rcm, &u), Status::kInvalidInput);
  ASSERT_EQ(RodDirection(rcm, rcm + Vec3(0, 0.3, 0.4), &u), Status::kOk);
  EXPECT_TRUE(u.isApprox(Vec3(0, 0.6, 0.8), kEps));
  EXPECT_TRUE(PointOnRod(rcm, u, 0.5).isApprox(rcm + Vec3(0, 0.3, 0.4), kEps));
}

}  // namespace
}  // namespace trocar
