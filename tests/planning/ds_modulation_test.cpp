#include "trocar/planning/ds_modulation.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "alloc_counter.hpp"
#include "test_config.hpp"

namespace trocar::planning {
namespace {

constexpr double kEps = 1e-12;

DsParams PureModulation() {
  DsParams p;
  p.safety_filter = SafetyFilter::kOff;
  p.max_tip_speed_mps = 1e6;
  p.escape_speed_mps = 0.02;
  return p;
}

DsObstacle StaticCapsule(const Vec3& a, const Vec3& b, double r) {
  DsObstacle o;
  o.capsule = {{a, b}, r};
  return o;
}

// Case: no obstacle, the desired velocity passes through.
TEST(DsModulator, NoObstaclePassesThrough) {
  const DsModulator ds(DsParams{});
  auto out = ds.MakeOutput();
  DsInput in;
  in.rcm = Vec3::Zero();
  in.tip = Vec3(0, 0, 0.1);
  in.desired_tip_velocity = Vec3(0.01, -0.02, 0.005);
  ASSERT_EQ(ds.Update(in, &out), Status::kOk);
  EXPECT_TRUE(out.tip_velocity.isApprox(in.desired_tip_velocity, kEps));
  EXPECT_TRUE(out.next_tip.isApprox(in.tip + 0.005 * in.desired_tip_velocity, kEps));
}

// Property: as Γ → 1 the normal component of the modulated relative velocity vanishes like
// λ_n = 1 − 1/Γ^{1/ρ} ≈ (Γ − 1)/ρ (one obstacle, w = 1).
TEST(DsModulator, NormalVelocityVanishesAtBoundary) {
  for (double rho : {0.5, 1.0, 2.0}) {
    DsParams p = PureModulation();
    p.reactivity_rho = rho;
    const DsModulator ds(p);
    auto out = ds.MakeOutput();
    const double r = p.tool_radius_m + 0.003 + p.safety_margin_m;
    double previous = INFINITY;
    for (double eps : {1e-1, 1e-2, 1e-3, 1e-4, 1e-6}) {
      const double d = r * std::sqrt(1.0 + eps);  // Γ = 1 + ε
      // Tool along z, obstacle a horizontal capsule crossing in front of its middle.
      const DsObstacle ob = StaticCapsule(Vec3(d, -0.05, 0.05), Vec3(d, 0.05, 0.05), 0.003);
      DsInput in;
      in.tip = Vec3(0, 0, 0.1);
      in.desired_tip_velocity = Vec3(0.03, 0.01, 0.0);  // towards the obstacle
      in.obstacles = {&ob, 1};
      ASSERT_EQ(ds.Update(in, &out), Status::kOk);
      EXPECT_NEAR(out.obstacles[0].gamma, 1.0 + eps, 1e-9);
      const Vec3 n = out.obstacles[0].E.col(0);
      const double normal = std::abs(n.dot(out.modulated_relative_velocity)) /
                            out.relative_velocity.norm();
      EXPECT_LE(normal, 1.01 * eps / rho + 1e-12) << "rho=" << rho << " eps=" << eps;
      EXPECT_LT(normal, previous);
      previous = normal;
    }
  }
}

// Property: far from every obstacle, M̄ → I: ‖M̄ − I‖ ≤ 2 Σ w/Γ^{1/ρ}.
TEST(DsModulator, FarAwayIsIdentity) {
  const DsModulator ds(PureModulation());
  auto out = ds.MakeOutput();
  const DsObstacle ob[2] = {StaticCapsule(Vec3(5, -1, 0), Vec3(5, 1, 0), 0.003),
                            StaticCapsule(Vec3(-3, 0, 1), Vec3(-3, 0, 4), 0.003)};
  DsInput in;
  in.tip = Vec3(0, 0, 0.1);
  in.desired_tip_velocity = Vec3(0.03, 0.01, 0.02);
  in.obstacles = ob;
  ASSERT_EQ(ds.Update(in, &out), Status::kOk);
  double bound = 0.0;
  for (const auto& rep : out.obstacles) bound += 2.0 * rep.weight / rep.gamma;
  EXPECT_LE((out.modulation - Mat3::Identity()).norm(), bound);
  EXPECT_LT(bound, 1e-4);
  EXPECT_LE((out.tip_velocity - in.desired_tip_velocity).norm(), 1e-4 * 0.04);
}

// Property: the result is unchanged by a rigid transform of the whole scene (1,000 seeded random
// scenes with 1–5 obstacles; default parameters, barrier on). Tolerance 1e-9 m/s.
TEST(DsModulator, RigidTransformInvariance) {
  std::mt19937_64 rng(test::Seed() + 11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const DsModulator ds(DsParams{});
  auto out1 = ds.MakeOutput(), out2 = ds.MakeOutput();
  int modulated = 0;
  for (int trial = 0; trial < 1000; ++trial) {
    const Pose3 T = [&] {
      Pose3 X = Pose3::Identity();
      X.linear() = Eigen::Quaterniond(Eigen::Vector4d(u(rng), u(rng), u(rng), u(rng)).normalized())
                       .toRotationMatrix();
      X.translation() = Vec3(u(rng), u(rng), u(rng));
      return X;
    }();
    std::vector<DsObstacle> obs(1 + trial % 5), obs_T;
    for (auto& o : obs) {
      const Vec3 c(0.03 * u(rng), 0.03 * u(rng), 0.08 + 0.03 * u(rng));
      const Vec3 d(0.03 * u(rng), 0.03 * u(rng), 0.03 * u(rng));
      o.capsule = {{c - d, c + d}, 0.001 + 0.003 * std::abs(u(rng))};
      o.motion = (trial % 2) ? DsObstacle::Motion::kPivot : DsObstacle::Motion::kEndpoints;
      o.velocity_a = o.motion == DsObstacle::Motion::kPivot ? Vec3::Zero() : Vec3(0.02 * u(rng), 0.02 * u(rng), 0.02 * u(rng));
      o.velocity_b = Vec3(0.02 * u(rng), 0.02 * u(rng), 0.02 * u(rng));
    }
    for (const auto& o : obs) {
      DsObstacle t = o;
      t.capsule.axis = {T * o.capsule.axis.a, T * o.capsule.axis.b};
      t.velocity_a = T.linear() * o.velocity_a;
      t.velocity_b = T.linear() * o.velocity_b;
      obs_T.push_back(t);
    }
    DsInput in;
    in.rcm = Vec3::Zero();
    in.tip = Vec3(0.02 * u(rng), 0.02 * u(rng), 0.1);
    in.desired_tip_velocity = Vec3(0.03 * u(rng), 0.03 * u(rng), 0.03 * u(rng));
    in.obstacles = obs;
    DsInput in_T = in;
    in_T.rcm = T * in.rcm;
    in_T.tip = T * in.tip;
    in_T.desired_tip_velocity = T.linear() * in.desired_tip_velocity;
    in_T.obstacles = obs_T;
    const Status s1 = ds.Update(in, &out1);
    const Status s2 = ds.Update(in_T, &out2);
    ASSERT_EQ(s1, s2) << trial;
    ASSERT_LE((T.linear() * out1.tip_velocity - out2.tip_velocity).norm(), 1e-9) << trial;
    for (std::size_t k = 0; k < obs.size(); ++k) {
      ASSERT_NEAR(out1.obstacles[k].gamma, out2.obstacles[k].gamma, 1e-9 * out1.obstacles[k].gamma);
    }
    if ((out1.tip_velocity - in.desired_tip_velocity).norm() > 1e-6) ++modulated;
  }
  EXPECT_GT(modulated, 300);  // the scenes do exercise the modulation
}

// Khansari-Zadeh & Billard 2012 for a point robot ξ and a sphere (centre c, radius R), derived here
// independently: Γ(ξ) = ‖ξ − c‖² / R², E = [∇Γ, e¹, e²] with the tangents of their eq. (16)
// (e^i = −∂Γ/∂ξ_i in the first row, ∂Γ/∂ξ₁ in row i), D = diag(1 ∓ 1/Γ^{1/ρ}), M = E D E⁻¹.
Vec3 KhansariZadehBillard(const Vec3& xi, const Vec3& c, double R, double rho, const Vec3& v) {
  const Vec3 g = 2.0 * (xi - c) / (R * R);  // ∇Γ
  const double gamma = (xi - c).squaredNorm() / (R * R);
  Mat3 E;
  E.col(0) = g;
  E.col(1) = Vec3(-g(1), g(0), 0.0);
  E.col(2) = Vec3(-g(2), 0.0, g(0));
  const double f = 1.0 / std::pow(gamma, 1.0 / rho);
  const Mat3 D = Vec3(1.0 - f, 1.0 + f, 1.0 + f).asDiagonal();
  return E * D * E.inverse() * v;
}

// Property: a zero-length capsule (a sphere) just beyond the tip: the closest rod point is the tip,
// eq. (6) is the identity there, and the step must equal the classic point modulation.
TEST(DsModulator, SphereAtTipEqualsPointModulation) {
  std::mt19937_64 rng(test::Seed() + 13);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int checked = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    DsParams p = PureModulation();
    p.tool_radius_m = 0.0;
    p.safety_margin_m = 0.0;
    p.tail_effect = TailEffect::kOn;
    p.reactivity_rho = 0.5 + 2.0 * std::abs(u(rng));
    const DsModulator ds(p);
    auto out = ds.MakeOutput();
    const Vec3 rcm(0.01 * u(rng), 0.01 * u(rng), 0.0);
    const Vec3 tip = rcm + Vec3(0.03 * u(rng), 0.03 * u(rng), 0.1);
    const Vec3 axis = (tip - rcm).normalized();
    const double R = 0.002 + 0.005 * std::abs(u(rng));
    // Centre ahead of the tip (so the tip is the closest rod point), at Γ in (1.05, 6).
    Vec3 dir = (axis + 0.8 * Vec3(u(rng), u(rng), u(rng))).normalized();
    if (dir.dot(axis) < 0.2) continue;
    const double dist = R * std::sqrt(1.05 + 5.0 * std::abs(u(rng)));
    const Vec3 c = tip + dist * dir;
    const Vec3 g = tip - c;
    if (std::abs(g(0)) < 0.2 * g.norm()) continue;  // eq. (16)'s tangents need ∂Γ/∂ξ₁ ≠ 0
    DsObstacle ob = StaticCapsule(c, c, R);
    DsInput in;
    in.rcm = rcm;
    in.tip = tip;
    in.desired_tip_velocity = Vec3(0.03 * u(rng), 0.03 * u(rng), 0.03 * u(rng));
    in.obstacles = {&ob, 1};
    ASSERT_EQ(ds.Update(in, &out), Status::kOk);
    ASSERT_NEAR(out.obstacles[0].tool_point_distance_m, (tip - rcm).norm(), 1e-12);
    const Vec3 expected = KhansariZadehBillard(tip, c, R, p.reactivity_rho, in.desired_tip_velocity);
    ASSERT_LE((out.tip_velocity - expected).norm(), 1e-10 * (1.0 + expected.norm())) << trial;
    ++checked;
  }
  EXPECT_GT(checked, 500);
}

// Case: tail effect off (default) leaves an obstacle out when moving away; on modulates it.
TEST(DsModulator, TailEffect) {
  const DsObstacle ob = StaticCapsule(Vec3(0.008, -0.05, 0.08), Vec3(0.008, 0.05, 0.08), 0.002);
  DsInput in;
  in.tip = Vec3(0, 0, 0.1);
  in.desired_tip_velocity = Vec3(-0.02, 0.0, 0.0);  // away from the obstacle
  in.obstacles = {&ob, 1};
  DsParams p = PureModulation();
  const DsModulator off(p);
  auto out = off.MakeOutput();
  ASSERT_EQ(off.Update(in, &out), Status::kOk);
  EXPECT_FALSE(out.obstacles[0].modulated);
  EXPECT_TRUE(out.tip_velocity.isApprox(in.desired_tip_velocity, kEps));
  p.tail_effect = TailEffect::kOn;
  const DsModulator on(p);
  ASSERT_EQ(on.Update(in, &out), Status::kOk);
  EXPECT_TRUE(out.obstacles[0].modulated);
  EXPECT_GT((out.tip_velocity - in.desired_tip_velocity).norm(), 1e-4);
}

// Case: at and inside the boundary: kEmergency with a unit escape direction that increases the
// distance, within the speed limit; never NaN, even with intersecting axes. With the barrier on,
// the push-out comes from the barrier (its rate grows with the penetration); with it off, the tip
// moves along the escape direction at escape_speed_mps.
TEST(DsModulator, EmergencyAtAndInsideBoundary) {
  for (SafetyFilter filter : {SafetyFilter::kOn, SafetyFilter::kOff}) {
    DsParams p;
    p.safety_filter = filter;
    const DsModulator ds(p);
    auto out = ds.MakeOutput();
    const double r = p.tool_radius_m + 0.002 + p.safety_margin_m;
    for (double d : {r, 0.5 * r, 0.0}) {
      const DsObstacle ob = StaticCapsule(Vec3(d, -0.05, 0.05), Vec3(d, 0.05, 0.05), 0.002);
      DsInput in;
      in.tip = Vec3(0, 0, 0.1);
      in.desired_tip_velocity = Vec3(0.05, 0, 0);
      in.obstacles = {&ob, 1};
      ASSERT_EQ(ds.Update(in, &out), Status::kEmergency) << d;
      ASSERT_TRUE(out.tip_velocity.allFinite());
      ASSERT_NEAR(out.escape_direction.norm(), 1.0, kEps);
      EXPECT_GT(out.tip_velocity.norm(), 0.0);
      EXPECT_LE(out.tip_velocity.norm(), p.max_tip_speed_mps * (1 + 1e-12));
      if (filter == SafetyFilter::kOff) {
        EXPECT_NEAR(out.tip_velocity.norm(), p.escape_speed_mps, kEps);
      }
      const Segment before{in.rcm, in.tip}, after{in.rcm, out.next_tip};
      EXPECT_GT(ClosestPoints(after, ob.capsule.axis).distance_m(),
                ClosestPoints(before, ob.capsule.axis).distance_m())
          << "d=" << d;
    }
  }
}

TEST(DsModulator, InvalidInputIsDefined) {
  const DsModulator ds(DsParams{});
  auto out = ds.MakeOutput();
  DsInput in;
  in.rcm = in.tip = Vec3(0.1, 0, 0);
  in.desired_tip_velocity = Vec3(0.01, 0, 0);
  EXPECT_EQ(ds.Update(in, &out), Status::kInvalidInput);
  EXPECT_TRUE(out.tip_velocity.isZero());
  in.tip = Vec3(0.1, 0, 0.1);
  in.desired_tip_velocity = Vec3(NAN, 0, 0);
  EXPECT_EQ(ds.Update(in, &out), Status::kInvalidInput);
  in.desired_tip_velocity = Vec3::Zero();
  std::vector<DsObstacle> many(DsParams{}.max_obstacles + 1,
                               StaticCapsule(Vec3(1, 0, 0), Vec3(1, 1, 0), 0.001));
  in.obstacles = many;
  EXPECT_EQ(ds.Update(in, &out), Status::kInvalidInput);
}

TEST(DsModulator, RejectsBadParams) {
  DsParams p;
  p.reactivity_rho = 0.0;
  EXPECT_THROW(DsModulator{p}, ConfigError);
  p = DsParams{};
  p.barrier_rate = 1.5;
  try {
    DsModulator{p};
    FAIL();
  } catch (const ConfigError& e) {  // the one configuration error: field, value, requirement
    EXPECT_STREQ(e.what(), "DsParams.barrier_rate = 1.5: must be in (0, 1]");
  }
  p = DsParams{};
  p.escape_speed_mps = 1.0;  // above max_tip_speed_mps
  EXPECT_THROW(DsModulator{p}, ConfigError);
}

// Property (seeded, 500 random steps): with a phase's lower speed limit set, no output is faster
// than it unless the safety filter had to give way to an obstacle (filter_active, or an escape at
// escape_speed_mps), and never faster than max_tip_speed_mps.
TEST(DsModulator, ASetSpeedLimitBoundsEveryOutput) {
  DsParams p;
  DsModulator ds(p);
  ds.SetSpeedLimit(0.02);
  EXPECT_DOUBLE_EQ(ds.speed_limit(), 0.02);
  ds.SetSpeedLimit(1.0);  // never above the modulator's own bound
  EXPECT_DOUBLE_EQ(ds.speed_limit(), p.max_tip_speed_mps);
  ds.SetSpeedLimit(0.02);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  DsOutput out = ds.MakeOutput();
  int emergencies = 0, given_way = 0;
  for (int k = 0; k < 500; ++k) {
    const Vec3 rcm(0, 0, 0.1);
    const Vec3 tip(0.02 * u(rng), 0.02 * u(rng), 0.02 + 0.01 * u(rng));
    // An obstacle near the rod, sometimes inside the margin, sometimes moving at up to 8 cm/s.
    const Vec3 c = tip + Vec3(0.008 * u(rng), 0.008 * u(rng), 0.03 * u(rng));
    DsObstacle o;
    o.capsule = {{c, c + Vec3(0.01, 0, 0)}, 0.003};
    o.motion = DsObstacle::Motion::kEndpoints;
    o.velocity_a = o.velocity_b = 0.08 * Vec3(u(rng), u(rng), u(rng)).normalized() * std::abs(u(rng));
    const std::array<DsObstacle, 1> obs = {o};
    DsInput in;
    in.rcm = rcm;
    in.tip = tip;
    in.desired_tip_velocity = 0.3 * Vec3(u(rng), u(rng), u(rng));
    in.obstacles = obs;
    in.dt_s = 0.005;
    const Status s = ds.Update(in, &out);
    emergencies += s == Status::kEmergency;
    ASSERT_LE(out.tip_velocity.norm(), p.max_tip_speed_mps + 1e-12);
    if (!out.filter_active && s != Status::kEmergency) {
      ASSERT_LE(out.tip_velocity.norm(), 0.02 + 1e-12) << "step " << k << " status " << ToString(s);
    } else {
      ++given_way;
    }
  }
  EXPECT_GT(emergencies, 10);  // the escapes were exercised
  EXPECT_GT(given_way, 10);
}

// Property: no heap allocation in Update after MakeOutput(), with 5 obstacles and the barrier.
TEST(DsModulator, NoAllocationAfterWarmUp) {
  const DsModulator ds(DsParams{});
  auto out = ds.MakeOutput();
  std::vector<DsObstacle> obs;
  for (int k = 0; k < 5; ++k) {
    obs.push_back(StaticCapsule(Vec3(0.008 + 0.002 * k, -0.05, 0.06 + 0.01 * k),
                                Vec3(0.008 + 0.002 * k, 0.05, 0.06 + 0.01 * k), 0.001));
  }
  DsInput in;
  in.tip = Vec3(0, 0, 0.1);
  in.desired_tip_velocity = Vec3(0.05, 0.01, 0.0);
  in.obstacles = obs;
  (void)ds.Update(in, &out);  // warm-up
  test::StartCountingAllocations();
  for (int i = 0; i < 1000; ++i) {
    in.desired_tip_velocity.y() = 0.01 * std::sin(i);
    (void)ds.Update(in, &out);
  }
  EXPECT_EQ(test::StopCountingAllocations(), 0);
}

}  // namespace
}  // namespace trocar::planning
