// The local planner in closed loop (issue acceptance): seeded random scenes integrated at 200 Hz
// for 10 s. No obstacle's Γ may reach 1 at any step, and the tip must reach its control point
// whenever the straight path to it is collision-free once the obstacles have stopped.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>

#include "ds_scenes.hpp"
#include "test_config.hpp"
#include "trocar/planning/local_planner.hpp"

namespace trocar::planning {
namespace {

constexpr double kDt = 0.005;       // [s] 200 Hz
constexpr int kSteps = 2000;        // 10 s
constexpr double kReachTol = 1e-3;  // [m] tip within 1 mm of the control point at the end

// A straight tip path from `from` to `to` is collision-free when every rod along it (sampled every
// 0.2 mm) keeps Γ > 1 against every obstacle at its final pose.
bool StraightPathFree(const test::DsScene& s, const Vec3& from, const Vec3& to,
                      const DsParams& p) {
  const int n = std::max(2, static_cast<int>((to - from).norm() / 2e-4));
  for (int i = 0; i <= n; ++i) {
    const Vec3 tip = from + (to - from) * (static_cast<double>(i) / n);
    for (const auto& o : s.obstacles) {
      if (test::Gamma(s.rcm, tip, o.At(1e9), p) <= 1.0) return false;
    }
  }
  return true;
}

TEST(LocalPlannerClosedLoop, RandomScenesNeverCollideAndReachTheControlPoint) {
  LocalPlannerParams params;
  params.jerk_limits = JerkLimits{1.0, 10.0};  // with the reference shaping (the barrier overrides it)
  const std::size_t n_scenes = static_cast<std::size_t>(test::EnvOr("TROCAR_DS_SCENES", 1000));
  test::DsSceneGenerator gen(test::Seed() + 99, params.ds);
  LocalPlanner planner(params);
  DsOutput out = planner.MakeOutput();
  std::vector<DsObstacle> obstacles;
  obstacles.reserve(8);

  std::size_t collisions = 0, emergencies = 0, filter_steps = 0, reach_checked = 0, missed = 0;
  std::size_t modulated_steps = 0, overridden_steps = 0, total_steps = 0;
  double max_shaped_acc = 0.0;
  double min_gamma_all = INFINITY, max_speed = 0.0;
  for (std::size_t scene_i = 0; scene_i < n_scenes; ++scene_i) {
    const test::DsScene s = gen.Next();
    planner.Reset(0.0, s.start, Vec3::Zero(), {s.goal_time_s, s.goal, Vec3::Zero()});
    planner.Stop();  // each scene starts at rest
    Vec3 tip_at_stop = s.start, v_prev = Vec3::Zero();
    bool prev_overridden = false;
    bool collided = false;
    for (int step = 0; step < kSteps; ++step) {
      const double t = step * kDt;
      if (t <= s.last_stop_s) tip_at_stop = planner.tip();
      obstacles.clear();
      for (const auto& o : s.obstacles) obstacles.push_back(o.At(t));
      const Status status = planner.Step(s.rcm, obstacles, kDt, &out);
      ++total_steps;
      ASSERT_NE(status, Status::kInvalidInput) << "scene " << scene_i << " step " << step;
      if (status == Status::kEmergency) ++emergencies;
      if (out.filter_active) ++filter_steps;
      // The reference's acceleration stays within the shaper's bound between two steps the
      // barrier or the escape did not override (the safety filter is not bound by it).
      if (out.shaping_overridden) {
        ++overridden_steps;
      } else if (!prev_overridden) {
        max_shaped_acc = std::max(max_shaped_acc, (out.tip_velocity - v_prev).norm() / kDt);
      }
      prev_overridden = out.shaping_overridden;
      v_prev = out.tip_velocity;
      if (out.closest_obstacle >= 0 && out.obstacles[static_cast<std::size_t>(out.closest_obstacle)].modulated) {
        ++modulated_steps;
      }
      ASSERT_TRUE(out.tip_velocity.allFinite());
      max_speed = std::max(max_speed, out.tip_velocity.norm());
      // Γ after the step, against the obstacles' true poses at t + dt.
      for (const auto& o : s.obstacles) {
        const double g = test::Gamma(s.rcm, planner.tip(), o.At(t + kDt), params.ds);
        min_gamma_all = std::min(min_gamma_all, g);
        if (g <= 1.0 && !collided) {
          collided = true;
          ++collisions;
          ADD_FAILURE() << "scene " << scene_i << ": Γ = " << g << " at t = " << t + kDt;
        }
      }
    }
    if (StraightPathFree(s, tip_at_stop, s.goal, params.ds)) {
      ++reach_checked;
      const double miss = (planner.tip() - s.goal).norm();
      if (miss > kReachTol) {
        ++missed;
        ADD_FAILURE() << "scene " << scene_i << ": tip ends " << miss << " m from the control point";
      }
    }
  }
  std::printf("[closed loop] scenes=%zu collisions=%zu min Γ=%.6f emergencies=%zu "
              "barrier steps=%zu modulated steps=%zu reach checked=%zu missed=%zu max speed=%.4f "
              "shaping overridden in %zu of %zu steps, max shaped acceleration %.4f m/s^2\n",
              n_scenes, collisions, min_gamma_all, emergencies, filter_steps, modulated_steps,
              reach_checked, missed, max_speed, overridden_steps, total_steps, max_shaped_acc);
  EXPECT_EQ(collisions, 0u);
  EXPECT_EQ(missed, 0u);
  EXPECT_LE(max_speed, params.ds.max_tip_speed_mps * (1 + 1e-12));
  ASSERT_TRUE(params.jerk_limits);
  EXPECT_LE(max_shaped_acc, params.jerk_limits->max_acceleration_mps2 * (1 + 1e-9));
  EXPECT_LE(overridden_steps, filter_steps + emergencies);  // only the safety layer overrides it
  // The scenes must exercise what they test.
  EXPECT_GT(modulated_steps, n_scenes * 10);
  EXPECT_GT(reach_checked, n_scenes / 3);
}

// No equilibrium short of an admissible target (issue 19): in every seeded random scene whose
// control point is admissible once the obstacles have stopped — Γ > 1 along the whole rod there,
// with its margins, against every obstacle — the DS loop with its retract-pivot-insert escape
// ends within 1 mm of it after 30 s, whether or not the straight path to it is free. Without the
// escape the modulation alone rests 1.5–8.6 cm short in 79 of 774 such scenes (a rod through a
// fixed RCM cannot slide round an obstacle between it and its target). Scenes whose target is
// inadmissible are not judged here (the task controller backs such a target off, or reports
// No-solution).
TEST(LocalPlannerClosedLoop, TheLoopHasNoEquilibriumShortOfAnAdmissibleTarget) {
  LocalPlannerParams params;
  params.retract_escape = LocalPlannerParams::RetractEscape{};
  const std::size_t n_scenes = static_cast<std::size_t>(test::EnvOr("TROCAR_DS_SCENES", 1000));
  test::DsSceneGenerator gen(test::Seed() + 1919, params.ds);
  LocalPlanner planner(params);
  DsOutput out = planner.MakeOutput();
  std::vector<DsObstacle> obstacles;
  obstacles.reserve(8);
  std::size_t admissible = 0, blocked_straight = 0, missed = 0;
  double worst_miss = 0.0;
  for (std::size_t scene_i = 0; scene_i < n_scenes; ++scene_i) {
    const test::DsScene s = gen.Next();
    bool target_ok = true;
    for (const auto& o : s.obstacles) target_ok = target_ok && test::Gamma(s.rcm, s.goal, o.At(1e9), params.ds) > 1.0;
    if (!target_ok) continue;
    ++admissible;
    planner.Reset(0.0, s.start, Vec3::Zero(), {s.goal_time_s, s.goal, Vec3::Zero()});
    planner.Stop();
    Vec3 tip_at_stop = s.start;
    for (int step = 0; step < 3 * kSteps; ++step) {  // 30 s
      const double t = step * kDt;
      if (t <= s.last_stop_s) tip_at_stop = planner.tip();
      obstacles.clear();
      for (const auto& o : s.obstacles) obstacles.push_back(o.At(t));
      ASSERT_NE(planner.Step(s.rcm, obstacles, kDt, &out), Status::kInvalidInput);
    }
    blocked_straight += StraightPathFree(s, tip_at_stop, s.goal, params.ds) ? 0 : 1;
    const double miss = (planner.tip() - s.goal).norm();
    worst_miss = std::max(worst_miss, miss);
    if (miss > kReachTol) {
      ++missed;
      ADD_FAILURE() << "scene " << scene_i << ": the loop rests " << miss << " m short of an admissible control point"
;
    }
  }
  std::printf("[no equilibrium] scenes=%zu admissible targets=%zu of which the straight path was blocked=%zu "
              "missed=%zu worst miss=%.2e m, retract-pivot-insert manoeuvres=%ld\n", n_scenes, admissible, blocked_straight,
              missed, worst_miss, planner.retractions());
  EXPECT_EQ(missed, 0u);
  EXPECT_GT(admissible, n_scenes / 2);
  EXPECT_GT(blocked_straight, 0u);  // the scenes must include targets behind an obstacle
}

}  // namespace
}  // namespace trocar::planning

namespace trocar::planning {
namespace {

// Tissue enters the DS layer as its closest point to the tool (what the mapping distance query
// returns): here an analytic breathing surface z = z0 + A sin(2π f t) below a goal that lies 5 mm
// beyond its mean. The tool must hold off at the margin (Γ > 1 at every step) and rest on it.
// The contact depth limit: a plane between the start and the control point (normal within 0.5 rad
// of start − goal), max depth 0. Over seeded random scenes with moving obstacles the tip never
// goes beyond the plane (1e-12 m) with the limit, and does without it (the test can fail).
TEST(LocalPlannerClosedLoop, DepthLimitHoldsWhateverTheModulation) {
  LocalPlannerParams params;
  test::DsSceneGenerator gen(test::Seed() + 7, params.ds);
  std::mt19937 rng(test::Seed() + 8);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  LocalPlanner limited(params), free(params);
  DsOutput out = limited.MakeOutput();
  std::vector<DsObstacle> obstacles;
  int crossed_without = 0;
  constexpr int kScenes = 200;
  for (int scene_i = 0; scene_i < kScenes; ++scene_i) {
    const test::DsScene s = gen.Next();
    const Vec3 axis = (s.start - s.goal).normalized();
    Vec3 n = axis;
    for (;;) {
      n = (axis + 0.5 * Vec3(u(rng), u(rng), u(rng))).normalized();
      if (n.dot(axis) > std::cos(0.5)) break;
    }
    const Vec3 point = s.start + 0.5 * (s.goal - s.start);
    limited.Reset(0.0, s.start, Vec3::Zero(), {s.goal_time_s, s.goal, Vec3::Zero()});
    free.Reset(0.0, s.start, Vec3::Zero(), {s.goal_time_s, s.goal, Vec3::Zero()});
    limited.SetDepthLimit(point, n, 0.0);
    double worst = -INFINITY, worst_free = -INFINITY;
    for (int step = 0; step < kSteps; ++step) {
      obstacles.clear();
      for (const auto& o : s.obstacles) obstacles.push_back(o.At(step * kDt));
      (void)limited.Step(s.rcm, obstacles, kDt, &out);
      (void)free.Step(s.rcm, obstacles, kDt, &out);
      worst = std::max(worst, (point - limited.tip()).dot(n));
      worst_free = std::max(worst_free, (point - free.tip()).dot(n));
    }
    EXPECT_LE(worst, 1e-12) << "scene " << scene_i;
    crossed_without += worst_free > 1e-4;
  }
  EXPECT_GT(crossed_without, kScenes / 4);
}

TEST(LocalPlannerClosedLoop, HoldsOffBreathingTissue) {
  LocalPlannerParams params;
  LocalPlanner planner(params);
  DsOutput out = planner.MakeOutput();
  constexpr double kZ0 = 0.12, kA = 0.003, kF = 0.25;  // [m], [m], [Hz]: ≤ 4.7 mm/s
  const auto surface = [&](double t) { return kZ0 + kA * std::sin(2 * std::numbers::pi * kF * t); };
  const auto surface_rate = [&](double t) {
    return kA * 2 * std::numbers::pi * kF * std::cos(2 * std::numbers::pi * kF * t);
  };
  // The deepest point of a rod inserted along +z is its tip, so the closest surface point is below it.
  const auto tissue = [&](const Vec3& tip, double t) {
    DsObstacle o;
    o.capsule = {{Vec3(tip.x(), tip.y(), surface(t)), Vec3(tip.x(), tip.y(), surface(t))}, 0.0};
    o.velocity_a = o.velocity_b = Vec3(0, 0, surface_rate(t));
    return o;
  };
  const Vec3 rcm = Vec3::Zero(), goal(0.01, 0.0, kZ0 + 0.005);
  planner.Reset(0.0, Vec3(-0.01, 0.01, 0.08), Vec3::Zero(), {3.0, goal, Vec3::Zero()});
  const double r = params.ds.tool_radius_m + params.ds.safety_margin_m;
  double min_gamma = INFINITY;
  for (int step = 0; step < kSteps; ++step) {
    const double t = step * kDt;
    const DsObstacle o = tissue(planner.tip(), t);
    ASSERT_NE(planner.Step(rcm, {&o, 1}, kDt, &out), Status::kInvalidInput);
    const double gap = surface(t + kDt) - planner.tip().z();
    min_gamma = std::min(min_gamma, (gap / r) * (gap / r));
    ASSERT_GT(gap, r) << "t = " << t + kDt;
  }
  std::printf("[tissue] min Γ = %.6f\n", min_gamma);
  // At the end it rests above the goal, within 1 mm (buffer, headway) of the margin surface.
  EXPECT_NEAR(planner.tip().x(), goal.x(), 1e-3);
  EXPECT_LT(surface(kSteps * kDt) - planner.tip().z() - r, 1e-3);
}

}  // namespace
}  // namespace trocar::planning
