#include "trocar/planning/jerk_limited_filter.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "alloc_counter.hpp"
#include "trocar/common/status.hpp"

namespace trocar::planning {
namespace {

// The time-optimal rest-to-rest velocity change Δv under |a| ≤ A, |ȧ| ≤ J (the S-curve): ramp up
// at J, cruise at A, ramp down at J; without the cruise when Δv < A²/J.
struct SCurve {
  double dv, A, J, t1, T;
  SCurve(double dv_, double A_, double J_) : dv(dv_), A(A_), J(J_) {
    if (dv >= A * A / J) {
      t1 = A / J;
      T = dv / A + A / J;
    } else {
      t1 = std::sqrt(dv / J);
      T = 2.0 * t1;
    }
  }
  [[nodiscard]] double Velocity(double t) const {
    if (t <= 0.0) return 0.0;
    if (t >= T) return dv;
    if (t <= t1) return 0.5 * J * t * t;
    if (t >= T - t1) return dv - 0.5 * J * (T - t) * (T - t);
    return 0.5 * J * t1 * t1 + J * t1 * (t - t1);  // cruise at A = J t1
  }
};

struct Bounds {
  double max_a = 0.0, max_jerk = 0.0;
};

// Case (property, 3,000 random S-curves, seeded): from rest to a step target along a random
// direction, over Δv 1e-4–0.3 m/s, A 0.2–3 m/s², J 2–50 m/s³, at 1 kHz and at the controller's
// 200 Hz. Truth: the analytic S-curve. The filter never exceeds A or J (relative 1e-12), never
// overshoots, ends exactly at the target with zero acceleration (1e-12), no earlier than the
// analytic optimum T and at most 1.5 steps later (the discrete optimum is ⌈T/dt⌉ steps); where
// T ≥ 150 steps that is within 1 % of T; and the velocity follows the analytic curve to within
// A·dt (one step's lag).
TEST(JerkLimitedFilter, StepTargetsFollowTheTimeOptimalSCurve) {
  std::mt19937 rng(20261217);
  std::uniform_real_distribution<double> log_dv(-4.0, std::log10(0.3)), acc(0.2, 3.0), jerk(2.0, 50.0), unit(-1.0, 1.0);
  int long_cases = 0;
  for (int i = 0; i < 3000; ++i) {
    const double dv = std::pow(10.0, log_dv(rng)), A = acc(rng), J = jerk(rng);
    const double dt = i % 2 ? 0.001 : 0.005;
    Vec3 dir(unit(rng), unit(rng), unit(rng));
    if (dir.norm() < 1e-3) dir = Vec3::UnitX();
    dir.normalize();
    const SCurve s(dv, A, J);
    JerkLimitedFilter f({A, J});
    Vec3 a_prev = Vec3::Zero();
    double reached = -1.0, max_along = 0.0, max_curve_err = 0.0;
    Bounds b;
    for (int k = 1; k <= static_cast<int>((s.T + 0.5) / dt); ++k) {
      const Vec3 v = f.Step(dv * dir, dt);
      const double t = k * dt;
      b.max_a = std::max(b.max_a, f.acceleration().norm());
      b.max_jerk = std::max(b.max_jerk, (f.acceleration() - a_prev).norm() / dt);
      a_prev = f.acceleration();
      max_along = std::max(max_along, v.dot(dir));
      EXPECT_LE((v - v.dot(dir) * dir).norm(), 1e-12 * dv) << "left the line, case " << i;
      max_curve_err = std::max(max_curve_err, std::abs(v.dot(dir) - s.Velocity(t)));
      if (reached < 0.0 && (v - dv * dir).norm() <= 1e-12 && f.acceleration().norm() <= 1e-12) reached = t;
    }
    SCOPED_TRACE(testing::Message() << "case " << i << ": dv=" << dv << " A=" << A << " J=" << J << " dt=" << dt);
    EXPECT_LE(b.max_a, A * (1 + 1e-12));
    EXPECT_LE(b.max_jerk, J * (1 + 1e-9));
    EXPECT_LE(max_along, dv * (1 + 1e-9));
    ASSERT_GT(reached, 0.0) << "never settled";
    EXPECT_GE(reached, s.T - 1e-9);
    EXPECT_LE(reached, s.T + 1.5 * dt);
    if (s.T >= 150 * dt) {
      ++long_cases;
      EXPECT_LE(reached, 1.01 * s.T);
    }
    EXPECT_LE(max_curve_err, A * dt);
  }
  EXPECT_GT(long_cases, 200);  // the 1 % figure was checked on enough cases
}

// Case (property, 200 random runs of 4,000 steps at 200 Hz, seeded): the target jumps every
// 5–200 steps to a random velocity within 0.3 m/s, from whatever state the filter is in. The
// bounds hold at every step; a target held for at least the time the bounds need (from the state
// at its start: 2A/J + 2‖e‖/A + 2√(‖e‖/J), generous) is reached exactly and held.
TEST(JerkLimitedFilter, RandomTargetJumpsKeepTheBoundsAndSettle) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  std::uniform_int_distribution<int> hold(5, 200);
  const double dt = 0.005;
  int settled = 0;
  for (int run = 0; run < 200; ++run) {
    const JerkLimits lim{0.5 + 2.5 * (0.5 + 0.5 * unit(rng)), 5.0 + 45.0 * (0.5 + 0.5 * unit(rng))};
    JerkLimitedFilter f(lim);
    Vec3 a_prev = Vec3::Zero();
    int k = 0;
    while (k < 4000) {
      Vec3 target(unit(rng), unit(rng), unit(rng));
      target *= 0.3 * (0.5 + 0.5 * unit(rng)) / std::max(target.norm(), 1e-9);
      const int n = hold(rng);
      const double e = (target - f.velocity()).norm(), A = lim.max_acceleration_mps2, J = lim.max_jerk_mps3;
      const double need = 2 * A / J + 2 * e / A + 2 * std::sqrt(e / J) + f.acceleration().norm() / J;
      for (int i = 0; i < n; ++i, ++k) {
        f.Step(target, dt);
        ASSERT_LE(f.acceleration().norm(), A * (1 + 1e-12)) << "run " << run << " step " << k;
        ASSERT_LE((f.acceleration() - a_prev).norm(), J * dt * (1 + 1e-9)) << "run " << run << " step " << k;
        a_prev = f.acceleration();
      }
      if (n * dt >= need) {
        ++settled;
        EXPECT_LE((f.velocity() - target).norm(), 1e-9) << "run " << run;
        EXPECT_LE(f.acceleration().norm(), 1e-9) << "run " << run;
      }
    }
  }
  EXPECT_GT(settled, 1000);
}

// Case: a stop from a cruise at 0.25 m/s with A = 1, J = 10 is the S-curve down (T = 0.35 s) and
// travels the analytic distance v0 T / 2 (the curve is point-symmetric about its midpoint),
// within one step's travel.
TEST(JerkLimitedFilter, StoppingDistanceIsTheAnalyticOne) {
  JerkLimitedFilter f({1.0, 10.0});
  const double dt = 0.001, v0 = 0.25;
  f.Reset(Vec3(v0, 0, 0));
  double x = 0.0, t = 0.0;
  Vec3 v_prev = f.velocity();
  while (f.velocity().norm() > 1e-12 || f.acceleration().norm() > 1e-12) {
    const Vec3 v = f.Step(Vec3::Zero(), dt);
    x += 0.5 * dt * (v_prev.x() + v.x());
    v_prev = v;
    t += dt;
    ASSERT_LT(t, 1.0);
  }
  EXPECT_NEAR(t, 0.35, 1.5 * dt);
  EXPECT_NEAR(x, v0 * 0.35 / 2, v0 * dt);
}

// Case: bad input leaves the state as it was; bad limits name the field; Override follows the
// imposed velocity within the acceleration bound; a step allocates nothing.
TEST(JerkLimitedFilter, BadInputOverrideAndNoAllocation) {
  JerkLimitedFilter f({1.0, 10.0});
  f.Reset(Vec3(0.1, 0, 0), Vec3(0.5, 0, 0));
  f.Step(Vec3(NAN, 0, 0), 0.005);
  f.Step(Vec3::Zero(), 0.0);
  f.Step(Vec3::Zero(), -1.0);
  EXPECT_EQ(f.velocity(), Vec3(0.1, 0, 0));
  EXPECT_EQ(f.acceleration(), Vec3(0.5, 0, 0));
  f.Override(Vec3(0.2, 0, 0), Vec3(0.1, 0, 0), 0.005);  // 20 m/s² imposed: followed at 1 m/s²
  EXPECT_NEAR(f.velocity().x(), 0.105, 1e-15);
  EXPECT_NEAR(f.acceleration().x(), 1.0, 1e-12);
  f.Override(Vec3(0.1051, 0, 0), Vec3(0.105, 0, 0), 0.005);  // within the bound: taken as it is
  EXPECT_NEAR(f.velocity().x(), 0.1051, 1e-15);
  try {
    JerkLimitedFilter bad({1.0, -2.0});
    FAIL() << "accepted a negative jerk bound";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("JerkLimits.max_jerk_mps3 = -2"), std::string::npos) << e.what();
  }
  test::StartCountingAllocations();
  for (int i = 0; i < 1000; ++i) f.Step(Vec3(0.1 * std::sin(i * 0.01), 0.02, 0), 0.005);
  EXPECT_EQ(test::StopCountingAllocations(), 0);
}

}  // namespace
}  // namespace trocar::planning
