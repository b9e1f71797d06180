#include <gtest/gtest.h>

#include <filesystem>

#include "scenario_yaml.hpp"
#include "trocar/common/status.hpp"

namespace trocar::cli {
namespace {

void ExpectSame(const datasets::Scenario& a, const datasets::Scenario& b) {
  const double tol = 1e-12;
  EXPECT_EQ(a.name, b.name);
  EXPECT_EQ(a.seed, b.seed);
  EXPECT_EQ(a.fps, b.fps);
  ASSERT_EQ(a.organs.size(), b.organs.size());
  for (std::size_t i = 0; i < a.organs.size(); ++i) {
    EXPECT_EQ(a.organs[i].name, b.organs[i].name);
    EXPECT_LT((a.organs[i].centre_W - b.organs[i].centre_W).norm(), tol);
    EXPECT_LT((a.organs[i].radii_m - b.organs[i].radii_m).norm(), tol);
  }
  EXPECT_LT((a.wall.radii_m - b.wall.radii_m).norm(), tol);
  ASSERT_EQ(a.instruments.size(), b.instruments.size());
  for (std::size_t i = 0; i < a.instruments.size(); ++i) {
    EXPECT_LT((a.instruments[i].trocar_W - b.instruments[i].trocar_W).norm(), tol);
    ASSERT_EQ(a.instruments[i].keys.size(), b.instruments[i].keys.size());
    for (std::size_t k = 0; k < a.instruments[i].keys.size(); ++k)
      EXPECT_LT((a.instruments[i].keys[k].tip_W - b.instruments[i].keys[k].tip_W).norm(), tol);
  }
  EXPECT_LT((a.endoscope.position_W - b.endoscope.position_W).norm(), tol);
  EXPECT_EQ(a.endoscope.width, b.endoscope.width);
  EXPECT_EQ(a.task.commanded_instrument, b.task.commanded_instrument);
  EXPECT_LT((a.task.goal_W - b.task.goal_W).norm(), tol);
  EXPECT_NEAR(a.task.push_depth_m, b.task.push_depth_m, tol);
}

TEST(ScenarioYaml, TheShippedFileIsTheBuiltInScenario) {
  const auto shipped = LoadScenario(std::filesystem::path(TROCAR_SOURCE_DIR) / "datasets/scenarios/bladder_pushing.yaml");
  ExpectSame(shipped, datasets::DefaultScenario());
}

TEST(ScenarioYaml, RoundTrips) {
  ExpectSame(ParseScenario(ScenarioYaml(datasets::DefaultScenario()), "x"), datasets::DefaultScenario());
}

void ExpectError(const std::string& yaml, const std::string& fragment) {
  try {
    (void)ParseScenario(yaml, "s.yaml");
    ADD_FAILURE() << "no error for " << yaml;
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
  }
}

TEST(ScenarioYaml, ErrorsNameTheKey) {
  ExpectError("nme: x\n", "s.yaml: nme: unknown key");
  ExpectError("fps: fast\n", "s.yaml: fps: expected a number, got 'fast'");
  ExpectError("organs:\n  - {name: a, centre_m: [0, 0]}\n", "organs[0].centre_m: expected [x, y, z]");
  ExpectError("instruments:\n  - {name: t, trocar_m: [0, 0, 0.1], keys: [{t_s: 0}]}\n", "instruments[0].keys[0]: needs t_s and tip_m");
  ExpectError("instruments:\n  - {name: t, keys: []}\n", "instruments[0].trocar_m: missing");
  ExpectError("task: {commanded_instrument: ghost}\n", "commanded_instrument 'ghost' is not an instrument");
  ExpectError("endoscope: {width: 12.5}\n", "endoscope.width: expected an integer");
  ExpectError("a: [\n", "not valid YAML");
}

}  // namespace
}  // namespace trocar::cli
