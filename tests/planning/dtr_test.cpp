#include "trocar/planning/dtr.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>

#include "alloc_counter.hpp"
#include "random_vectors.hpp"
#include "test_config.hpp"
#include "trocar/mapping/depth_map.hpp"

namespace trocar::planning {
namespace {

using test::RandomUnitVector;

// Property (200 seeded cases): the surface-goal cubic starts at the tip, ends at the goal along
// the arrival direction with zero second derivative; the free-space cubic leaves along the start
// direction. CPs are equally spaced in arc length.
TEST(InitialCubic, EndConditionsAndSpacing) {
  std::mt19937_64 rng(test::Seed() + 31);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int k = 0; k < 200; ++k) {
    const Vec3 tip(0.03 * u(rng), 0.03 * u(rng), 0.08 + 0.02 * u(rng));
    TrajectoryGoal goal{Vec3(0.03 * u(rng), 0.03 * u(rng), 0.14 + 0.02 * u(rng)), RandomUnitVector(rng),
                        k % 2 == 0};
    const Vec3 start = RandomUnitVector(rng);
    const InitialCubic c(tip, goal, start);
    ASSERT_LE((c.Position(0) - tip).norm(), 1e-15);
    ASSERT_LE((c.Position(1) - goal.position_W).norm(), 1e-15);
    ASSERT_LE(c.Derivative(1).normalized().cross(goal.arrival_direction_W).norm(), 1e-12);
    ASSERT_GT(c.Derivative(1).dot(goal.arrival_direction_W), 0.0);
    if (goal.on_surface) {
      ASSERT_LE(c.SecondDerivative(1).norm(), 1e-12);
    } else {
      ASSERT_LE(c.Derivative(0).normalized().cross(start).norm(), 1e-12);
    }
    const auto cps = c.EquallySpaced(0.01);
    ASSERT_GE(cps.size(), 3u);
    ASSERT_EQ(cps.size(), static_cast<std::size_t>(std::max(2.0, std::ceil(c.Length() / 0.01))) + 1);
    // Equal arc length between consecutive CPs: each CP's arc-length coordinate, found on a
    // 20,000-sample polyline of the cubic, is k·L/n within two samples.
    constexpr int kS = 20000;
    std::vector<double> arc(kS + 1, 0.0);
    for (int i = 1; i <= kS; ++i) {
      arc[i] = arc[i - 1] + (c.Position(double(i) / kS) - c.Position(double(i - 1) / kS)).norm();
    }
    const double L = arc[kS];
    const double n = static_cast<double>(cps.size() - 1);
    for (std::size_t q = 0; q < cps.size(); ++q) {
      int best = 0;
      double bd = INFINITY;
      for (int i = 0; i <= kS; ++i) {
        const double d = (c.Position(double(i) / kS) - cps[q]).squaredNorm();
        if (d < bd) bd = d, best = i;
      }
      ASSERT_NEAR(arc[best], L * static_cast<double>(q) / n, 2.0 * L / kS + 1e-9) << k << " cp " << q;
    }
  }
}

DtrPlanner Planned(const DtrParams& p = {}) {
  DtrPlanner dtr(p);
  const TrajectoryGoal goal{Vec3(0.02, 0.0, 0.15), Vec3(0, 0, 1), true};
  EXPECT_EQ(dtr.Plan(Vec3::Zero(), Vec3(-0.02, 0.0, 0.08), Vec3(0, 0, 1), goal), Status::kOk);
  return dtr;
}

// Property: the spline of eqs. (1)–(3) passes through every CP, is C¹ at every knot (central
// differences across the knot), and ends with the goal gradient, over 200 random perturbations.
TEST(DtrSpline, InterpolatesAndIsC1) {
  std::mt19937_64 rng(test::Seed() + 32);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  DtrPlanner dtr = Planned();
  std::vector<HermiteSegment> segs;
  segs.reserve(64);
  for (int trial = 0; trial < 200; ++trial) {
    // Perturb by stepping against a random static capsule near the path.
    const DtrObstacle ob{{{Vec3(0.03 * u(rng), -0.03, 0.11 + 0.02 * u(rng)),
                           Vec3(0.03 * u(rng), 0.03, 0.11 + 0.02 * u(rng))}, 0.002}};
    for (int s = 0; s < 5; ++s) (void)dtr.Step(dtr.cps().front(), {&ob, 1}, nullptr, 0.01);
    const Vec3 gn = 0.05 * Vec3(0, 0, 1);
    dtr.Spline(0.0, 0.2, 2.5, Vec3(0.01, 0, 0.02), gn, &segs);
    const auto& cps = dtr.cps();
    ASSERT_EQ(segs.size(), cps.size() - 1);
    for (std::size_t i = 0; i < segs.size(); ++i) {
      ASSERT_LE((segs[i].Position(segs[i].t0_s()) - cps[i]).norm(), 1e-15);
      ASSERT_LE((segs[i].Position(segs[i].t1_s()) - cps[i + 1]).norm(), 1e-15);
      if (i + 1 < segs.size()) {
        const double t = segs[i].t1_s(), h = 1e-6;
        const Vec3 left = (segs[i].Position(t) - segs[i].Position(t - h)) / h;
        const Vec3 right = (segs[i + 1].Position(t + h) - segs[i + 1].Position(t)) / h;
        ASSERT_LE((left - right).norm(), 1e-4 * (1.0 + left.norm())) << "knot " << i;
        ASSERT_LE((segs[i].Velocity(t) - segs[i + 1].Velocity(t)).norm(), 1e-15);
      }
    }
    ASSERT_LE((segs.back().Velocity(segs.back().t1_s()) - gn).norm(), 1e-15);
  }
}

// Property: repulsion has no component along the trajectory gradient (500 random obstacles).
TEST(DtrPlanner, RepulsionIsPerpendicularToTheGradient) {
  std::mt19937_64 rng(test::Seed() + 33);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int active = 0;
  for (int trial = 0; trial < 500; ++trial) {
    DtrPlanner dtr = Planned();
    const Vec3 c(0.02 * u(rng), 0.02 * u(rng), 0.11 + 0.03 * u(rng));
    const Vec3 d = 0.02 * RandomUnitVector(rng);
    const DtrObstacle ob{{{c - d, c + d}, 0.002}};
    // The gradient at the CPs the forces are computed on (before they move).
    std::vector<Vec3> gradients;
    for (std::size_t k = 0; k < dtr.cps().size(); ++k) gradients.push_back(dtr.Gradient(k));
    (void)dtr.Step(dtr.cps().front(), {&ob, 1}, nullptr, 0.01);
    for (std::size_t k = 1; k + 1 < dtr.cps().size(); ++k) {
      const Vec3& r = dtr.last_repulsion()[k];
      if (r.norm() == 0.0) continue;
      ++active;
      ASSERT_LE(std::abs(r.dot(gradients[k])), 1e-12 * r.norm()) << trial;
    }
  }
  EXPECT_GT(active, 200);
}

// Scenario: a capsule approaches the middle of the chain, stays 1 s, and leaves. The CPs move
// away from it, and return to within 1e-4 m of their original positions within 300 steps (3 s).
TEST(DtrPlanner, CpsYieldToAnApproachingCapsuleAndReturn) {
  DtrParams params;
  DtrPlanner dtr = Planned(params);
  const auto original = dtr.original_cps();
  const std::size_t mid = original.size() / 2;
  const Vec3 side = Vec3(1, 0, 0).cross(dtr.Gradient(mid)).normalized();
  double worst_clearance = INFINITY;
  for (int step = 0; step < 400; ++step) {
    const double t = step * 0.01;
    // Approaches from 3 cm to 8 mm (axis distance) beside the middle CP, holds, then leaves.
    const double dist = t < 1.0 ? 0.03 - 0.022 * t : (t < 2.0 ? 0.008 : 0.008 + 0.5 * (t - 2.0));
    const Vec3 c = original[mid] + dist * side;
    const DtrObstacle ob{{{c - 0.02 * Vec3::UnitX(), c + 0.02 * Vec3::UnitX()}, 0.002}};
    const DtrStepReport rep = dtr.Step(original.front(), {&ob, 1}, nullptr, 0.01);
    if (t < 2.0) worst_clearance = std::min(worst_clearance, rep.min_clearance_m);
    if (std::abs(t - 1.5) < 1e-9) {
      // Moved away from the obstacle.
      EXPECT_LT((dtr.cps()[mid] - original[mid]).dot(side), -1e-4);
    }
  }
  EXPECT_GT(worst_clearance, params.safety_margin_m);
  // 2 s after it left (it is 1 m away): back home.
  for (std::size_t k = 0; k < original.size(); ++k) {
    EXPECT_LE((dtr.cps()[k] - original[k]).norm(), 1e-4) << k;
  }
}

// A CP in collision per the depth map is pulled towards the RCM until the map says it is free.
TEST(DtrPlanner, CpInCollisionIsPulledUntilFree) {
  DtrPlanner dtr = Planned();
  const std::size_t mid = dtr.cps().size() / 2;
  mapping::DepthMapSpec spec;
  spec.theta_max_rad = 0.8;
  spec.n_theta = 40;
  spec.n_phi = 90;
  spec.r_max_m = 0.3;
  mapping::DepthMap dm(spec);
  const double depth = dtr.cps()[mid].norm();
  // A wall 5 mm in front of the middle CP in every direction near it.
  RodConfig c;
  ASSERT_EQ(dm.frame().TipToConfig(dtr.cps()[mid], &c), Status::kOk);
  for (int i = 0; i < dm.rows(); ++i) {
    for (int j = 0; j < dm.cols(); ++j) {
      if (std::abs(dm.ThetaCentre(i) - c.theta_rad) < 0.08) dm.at(i, j) = static_cast<float>(depth - 0.005);
    }
  }
  ASSERT_FALSE(dm.IsCollisionFree(dtr.cps()[mid]));
  int steps = 0;
  while (!dm.IsCollisionFree(dtr.cps()[mid]) && steps < 500) {
    (void)dtr.Step(dtr.cps().front(), {}, &dm, 0.01);
    ++steps;
  }
  EXPECT_LT(steps, 500);
  EXPECT_TRUE(dm.IsCollisionFree(dtr.cps()[mid]));
}

// The same inputs give bit-identical outputs.
TEST(DtrPlanner, Deterministic) {
  const auto run = [] {
    DtrPlanner dtr = Planned();
    for (int s = 0; s < 100; ++s) {
      const DtrObstacle ob{{{Vec3(-0.02, 0.01 - 0.0002 * s, 0.11), Vec3(0.02, 0.01, 0.115)}, 0.002},
                           Vec3::Zero(), Vec3(0, -0.02, 0)};
      (void)dtr.Step(Vec3(-0.02, 0.0, 0.08), {&ob, 1}, nullptr, 0.01);
    }
    return dtr.cps();
  };
  const auto a = run(), b = run();
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t k = 0; k < a.size(); ++k) ASSERT_TRUE((a[k].array() == b[k].array()).all());
}

TEST(DtrPlanner, NoAllocationInTheStep) {
  DtrPlanner dtr = Planned();
  std::vector<DtrObstacle> obs(5, DtrObstacle{{{Vec3(-0.02, 0.012, 0.11), Vec3(0.02, 0.01, 0.12)}, 0.002}});
  mapping::DepthMap dm(mapping::DepthMapSpec{});
  (void)dtr.Step(dtr.cps().front(), obs, &dm, 0.01);
  test::StartCountingAllocations();
  for (int s = 0; s < 200; ++s) (void)dtr.Step(dtr.cps().front(), obs, &dm, 0.01);
  EXPECT_EQ(test::StopCountingAllocations(), 0);
}

// The paper's Appro phase (§IV-D): a second instrument, pivoting about its own trocar, crosses
// the commanded tool's path and then follows it. Every CP keeps the sum of the radii plus the
// margin (surface gap ≥ margin) at every step, and the trajectory still arrives along the normal.
TEST(DtrPlanner, ApproPhaseWithACrossingInstrument) {
  DtrParams params;
  DtrPlanner dtr(params);
  const TrajectoryGoal goal{Vec3(0.01, 0.0, 0.15), Vec3(0, 0, 1), true};
  const Vec3 tip0(-0.01, 0.0, 0.07);
  ASSERT_EQ(dtr.Plan(Vec3::Zero(), tip0, Vec3(0, 0, 1), goal), Status::kOk);
  // The surgeon's instrument: its trocar 7 cm to the side; its tip crosses the planned path at
  // mid-height (y from +3 cm to −1.5 cm at 1 cm/s), then follows the tool towards the goal.
  const Vec3 other_rcm(-0.07, 0.0, 0.01);
  double worst = INFINITY, moved = 0.0;
  int emergencies = 0;
  for (int step = 0; step < 800; ++step) {
    const double t = step * 0.01;
    const double y = t < 4.5 ? 0.03 - 0.01 * t : -0.015;
    const double z = t < 4.5 ? 0.095 : 0.095 + 0.004 * (t - 4.5);
    const Vec3 other_tip(-0.008, y, z);
    const Vec3 vel(0.0, t < 4.5 ? -0.01 : 0.0, t < 4.5 ? 0.0 : 0.004);
    const DtrObstacle ob{{{other_rcm, other_tip}, 0.004}, Vec3::Zero(), vel};
    // The tip itself advances along the current CPs (the local planner's job, idealised here).
    const Vec3 tip = tip0 + (dtr.original_cps()[1] - tip0) * std::min(1.0, t / 8.0);
    const DtrStepReport rep = dtr.Step(tip, {&ob, 1}, nullptr, 0.01);
    emergencies += rep.status == Status::kEmergency;
    worst = std::min(worst, rep.min_clearance_m);
    for (std::size_t k = 0; k < dtr.cps().size(); ++k) {
      moved = std::max(moved, (dtr.cps()[k] - dtr.original_cps()[k]).norm());
    }
  }
  EXPECT_GT(moved, 0.005) << "the instrument must actually reshape the trajectory";
  EXPECT_GE(worst, params.safety_margin_m) << "a CP came within the margin";
  std::vector<HermiteSegment> segs;
  segs.reserve(64);
  dtr.Spline(0.0, 0.3, 1.0 / 0.6, Vec3::Zero(), 0.03 * goal.arrival_direction_W, &segs);
  EXPECT_LE((segs.back().Position(segs.back().t1_s()) - goal.position_W).norm(), 1e-12);
  EXPECT_LE(segs.back().Velocity(segs.back().t1_s()).normalized().cross(goal.arrival_direction_W).norm(),
            1e-12);
  std::printf("[appro] min CP clearance %.4f m (margin %.4f), largest CP displacement %.4f m, "
              "emergencies %d\n", worst, params.safety_margin_m, moved, emergencies);
}

}  // namespace
}  // namespace trocar::planning

namespace trocar::planning {
namespace {

// Property over 100 seeded cases: a capsule approaches a random CP from a random side (speed
// 1–3 cm/s, to 6–10 mm from its axis), holds for 0.5 s and leaves at 20 cm/s. While it is near,
// the CP moves away from it (its displacement has a component away from the capsule); 300 steps
// (3 s) after it has left, every CP is within 1e-4 m of its original position.
TEST(DtrPlanner, YieldAndReturnProperty) {
  std::mt19937_64 rng(test::Seed() + 34);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  for (int trial = 0; trial < 100; ++trial) {
    DtrPlanner dtr = Planned();
    const auto original = dtr.original_cps();
    const std::size_t k = 1 + static_cast<std::size_t>(u01(rng) * static_cast<double>(original.size() - 2));
    const Vec3 g = dtr.Gradient(k);
    const Vec3 side = g.cross(RandomUnitVector(rng)).normalized();
    const Vec3 along = g.cross(side).normalized();  // the capsule's axis direction
    const double speed = 0.01 + 0.02 * u01(rng), closest = 0.006 + 0.004 * u01(rng);
    const double t_arrive = (0.03 - closest) / speed, t_leave = t_arrive + 0.5;
    bool moved_away = false;
    int step = 0;
    for (; step < 2000; ++step) {
      const double t = step * 0.01;
      const double dist = t < t_arrive ? 0.03 - speed * t
                                       : (t < t_leave ? closest : closest + 0.2 * (t - t_leave));
      if (dist > 0.5) break;
      const Vec3 c = original[k] + dist * side;
      const DtrObstacle ob{{{c - 0.02 * along, c + 0.02 * along}, 0.002}};
      (void)dtr.Step(original.front(), {&ob, 1}, nullptr, 0.01);
      if (t >= t_arrive && t < t_leave && (dtr.cps()[k] - original[k]).dot(side) < -1e-5) moved_away = true;
    }
    ASSERT_TRUE(moved_away) << trial;
    for (int s = 0; s < 300; ++s) (void)dtr.Step(original.front(), {}, nullptr, 0.01);
    for (std::size_t q = 0; q < original.size(); ++q) {
      ASSERT_LE((dtr.cps()[q] - original[q]).norm(), 1e-4) << "trial " << trial << " cp " << q;
    }
  }
}

}  // namespace
}  // namespace trocar::planning
