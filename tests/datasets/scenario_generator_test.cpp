// Generated scenarios (datasets/scenario_generator.hpp): deterministic, valid, and within the
// ranges they promise, over many seeds.
#include "trocar/datasets/scenario_generator.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace trocar::datasets {
namespace {

const OrganSpec& Organ(const Scenario& s, const std::string& name) {
  for (const OrganSpec& o : s.organs) {
    if (o.name == name) return o;
  }
  throw std::runtime_error("no organ " + name);
}

TEST(ScenarioGenerator, TheSameSeedAndIndexGiveTheSameScene) {
  const Scenario base = DefaultScenario();
  const GeneratedScenario a = GenerateScenario(base, 42, 7), b = GenerateScenario(base, 42, 7);
  EXPECT_EQ(a.drawn, b.drawn);
  EXPECT_EQ(a.scenario.seed, b.scenario.seed);
  EXPECT_EQ(a.scenario.task.goal_W, b.scenario.task.goal_W);
  EXPECT_NE(GenerateScenario(base, 42, 8).scenario.task.goal_W, a.scenario.task.goal_W);
  EXPECT_NE(GenerateScenario(base, 43, 7).scenario.task.goal_W, a.scenario.task.goal_W);
}

// Property over 300 scenes of 3 seeds: valid; the goal on the target organ's (scaled, moved)
// surface within 30° of its top with the outward normal; the commanded rod from its trocar to an
// approach pose within the closed loop's standoff bound outside every organ; the safe pose 1 cm out of every organ; no other instrument's
// tip faster than 8 cm/s; what was drawn is listed.
TEST(ScenarioGenerator, PropertyScenesAreValidAndWithinTheirRanges) {
  const Scenario base = DefaultScenario();
  const ScenarioGeneratorParams p;
  int behaviours[3] = {0, 0, 0};
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    for (int i = 0; i < 100; ++i) {
      const GeneratedScenario g = GenerateScenario(base, seed, i);
      const Scenario& s = g.scenario;
      ASSERT_NO_THROW(s.Validate());
      const OrganSpec& o = Organ(s, s.task.target_organ);
      const Vec3 u = (s.task.goal_W - o.centre_W).cwiseQuotient(o.radii_m);
      EXPECT_NEAR(u.norm(), 1.0, 1e-9);
      EXPECT_LE(std::acos(std::clamp(u.z(), -1.0, 1.0)), p.goal_max_off_top_rad + 1e-9);
      EXPECT_NEAR(s.task.goal_normal_W.norm(), 1.0, 1e-12);
      EXPECT_GT(s.task.goal_normal_W.dot(s.task.goal_W - o.centre_W), 0.0);  // outward
      const InstrumentSpec* commanded = nullptr;
      for (const InstrumentSpec& t : s.instruments) {
        if (t.name == s.task.commanded_instrument) commanded = &t;
      }
      ASSERT_NE(commanded, nullptr);
      // Some approach standoff within the closed loop's bound puts the whole rod beyond the cannula
      // outside every organ by more than the tool's radius (exact ellipsoid test: scaled radii).
      bool reachable = false;
      for (double standoff = p.approach_standoff_m; standoff <= p.max_approach_standoff_m + 1e-9 && !reachable;
           standoff += 0.001) {
        const Vec3 approach = s.task.goal_W + standoff * s.task.goal_normal_W;
        bool outside = true;
        for (int k = 0; k <= 100 && outside; ++k) {
          const Vec3 q = commanded->trocar_W + (approach - commanded->trocar_W) * (k / 100.0);
          if ((q - commanded->trocar_W).norm() < 0.015) continue;
          for (const OrganSpec& x : s.organs) {
            const Vec3 grown = x.radii_m + Vec3::Constant(commanded->shaft_radius_m);
            outside = outside && ((q - x.centre_W).cwiseQuotient(grown)).norm() > 1.0;
          }
        }
        reachable = outside;
      }
      EXPECT_TRUE(reachable) << "seed " << seed << " scene " << i;
      for (const OrganSpec& x : s.organs) {
        EXPECT_GT(((s.task.safe_W - x.centre_W).cwiseQuotient(x.radii_m)).norm(), 1.0);
      }
      for (const InstrumentSpec& t : s.instruments) {
        for (std::size_t k = 1; k < t.keys.size(); ++k) {
          const double v = (t.keys[k].tip_W - t.keys[k - 1].tip_W).norm() / (t.keys[k].t_s - t.keys[k - 1].t_s);
          EXPECT_LE(v, p.instrument_max_speed_mps + 1e-9) << t.name << " key " << k;
        }
      }
      for (const std::string& d : g.drawn) {
        behaviours[0] += d.find(" crosses ") != std::string::npos;
        behaviours[1] += d.find(" follows ") != std::string::npos;
        behaviours[2] += d.find(" lingers ") != std::string::npos;
      }
      EXPECT_GE(g.drawn.size(), 4u);
    }
  }
  for (int b : behaviours) EXPECT_GT(b, 50);  // every behaviour drawn (about a third each)
}

}  // namespace
}  // namespace trocar::datasets
