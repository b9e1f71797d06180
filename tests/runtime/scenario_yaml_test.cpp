#include <gtest/gtest.h>

#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "trocar/runtime/scenario_yaml.hpp"
#include "trocar/common/status.hpp"

namespace trocar::runtime {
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
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
  }
}

TEST(ScenarioYaml, ErrorsNameTheKey) {
  ExpectError("nme: x\n", "s.yaml: nme: unknown key");
  ExpectError("fps: fast\n", "s.yaml: fps: expected a number, got string \"fast\"");
  ExpectError("organs:\n  - {name: a, centre_m: [0, 0]}\n", "organs[0].centre_m: expected [x, y, z]");
  ExpectError("instruments:\n  - {name: t, trocar_m: [0, 0, 0.1], keys: [{t_s: 0}]}\n", "instruments[0].keys[0]: needs t_s and tip_m");
  ExpectError("instruments:\n  - {name: t, keys: []}\n", "instruments[0].trocar_m: missing");
  ExpectError("task: {commanded_instrument: ghost}\n", "commanded_instrument 'ghost' is not an instrument");
  ExpectError("endoscope: {width: 12.5}\n", "endoscope.width: expected an integer");
  ExpectError("a: [\n", "not valid YAML");
  ExpectError("task: {max_jerk_mps3: 10}\n", "task.max_jerk_mps3: needs max_acceleration_mps2 and max_jerk_mps3 together");
  ExpectError("task: {max_acceleration_mps2: 0, max_jerk_mps3: 10}\n", "task.max_acceleration_mps2: must be in (0, 100]");
}

// The reference-shaping keys: absent by default, both round-trip through the writer.
TEST(ScenarioYaml, ReferenceShapingKeys) {
  datasets::Scenario s = datasets::DefaultScenario();
  EXPECT_FALSE(s.task.max_acceleration_mps2);
  EXPECT_FALSE(ParseScenario(ScenarioYaml(s), "x").task.max_jerk_mps3);
  s.task.max_acceleration_mps2 = 1.5;
  s.task.max_jerk_mps3 = 12.0;
  const datasets::Scenario back = ParseScenario(ScenarioYaml(s), "x");
  ASSERT_TRUE(back.task.max_acceleration_mps2 && back.task.max_jerk_mps3);
  EXPECT_EQ(*back.task.max_acceleration_mps2, 1.5);
  EXPECT_EQ(*back.task.max_jerk_mps3, 12.0);
}

// An instrument held by the dVRK PSM: the arm and tool files relative to the scenario's folder,
// joint keys, a round trip through the writer, and errors naming the key.
TEST(ScenarioYaml, PsmDrivenInstruments) {
  const std::string dvrk = std::string(TROCAR_SHARED_DATA) + "/dvrk/";
  const std::string yaml =
      "instruments:\n"
      "  - name: surgeon\n"
      "    trocar_m: [-0.1, -0.04, 0.05]\n"
      "    psm:\n"
      "      arm: kinematic_PSM.json\n"
      "      tool: tool_LARGE_NEEDLE_DRIVER_400006.json\n"
      "      aim_m: [0.02, 0.0, 0.04]\n"
      "      joint_keys:\n"
      "        - {t_s: 0, q: [0, 0, 0.1, 0, 0, 0], jaw_opening_rad: 0.3}\n"
      "        - {t_s: 2, q: [0.1, -0.1, 0.12, 0.2, 0.3, -0.2]}\n"
      "task: {commanded_instrument: surgeon}\n";
  const datasets::Scenario s = ParseScenario(yaml, "s.yaml", dvrk);
  ASSERT_EQ(s.instruments.size(), 1u);
  ASSERT_TRUE(s.instruments[0].psm.has_value());
  const datasets::PsmDrive& d = *s.instruments[0].psm;
  EXPECT_EQ(d.chain.size(), 6u);
  ASSERT_EQ(d.keys.size(), 2u);
  EXPECT_DOUBLE_EQ(d.keys[1].q[4], 0.3);
  EXPECT_DOUBLE_EQ(d.keys[0].jaw_opening_rad, 0.3);
  EXPECT_TRUE(std::filesystem::path(d.arm_file).is_absolute());
  const datasets::Scenario back = ParseScenario(ScenarioYaml(s), "back.yaml", "/nonexistent");  // absolute paths
  ASSERT_TRUE(back.instruments[0].psm.has_value());
  EXPECT_EQ(back.instruments[0].psm->arm_file, d.arm_file);
  EXPECT_EQ(back.instruments[0].psm->keys[1].q, d.keys[1].q);
  EXPECT_LT((back.instruments[0].psm->aim_W - d.aim_W).norm(), 1e-12);

  const auto error = [&](const std::string& text, const std::string& fragment) {
    try {
      (void)ParseScenario(text, "s.yaml", dvrk);
      ADD_FAILURE() << "no error for " << text;
    } catch (const ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
    }
  };
  const std::string head = "instruments:\n  - name: t\n    trocar_m: [0, 0, 0.1]\n";
  error(head + "    psm: {arm: kinematic_PSM.json, tool: tool_LARGE_NEEDLE_DRIVER_400006.json, joint_keys: []}\n",
        "instruments[0].psm.aim_m: missing");
  error(head + "    psm: {arm: nothere.json, tool: x.json, aim_m: [0, 0, 0], joint_keys: []}\n", "nothere.json: cannot open");
  error(head + "    keys: [{t_s: 0, tip_m: [0, 0, 0]}]\n    psm: {arm: a, tool: b, aim_m: [0, 0, 0], joint_keys: []}\n",
        "either keys (scripted tip) or psm");
  error(head + "    psm: {arm: kinematic_PSM.json, tool: tool_LARGE_NEEDLE_DRIVER_400006.json, aim_m: [0, 0, 0],\n"
               "          joint_keys: [{t_s: 0, q: [2.0, 0, 0.1, 0, 0, 0]}]}\n",
        "joint_keys[0]: yaw = 2");
}

// Task files: the schema of a scenario's task block at the top level.
TEST(TaskYaml, RoundTripsOverRandomTasksAndIsTheScenarioBlock) {
  std::mt19937_64 rng(18);
  std::uniform_real_distribution<double> u(-0.2, 0.2);
  for (int k = 0; k < 200; ++k) {
    datasets::TaskSpec t;
    t.commanded_instrument = "assistant";
    t.arm = k % 2 ? "/PSM1" : "/PSM2";
    t.goal_W = Vec3(u(rng), u(rng), u(rng));
    t.goal_normal_W = Vec3(u(rng), u(rng), 0.3);
    t.safe_W = Vec3(u(rng), u(rng), u(rng));
    t.push_depth_m = 0.01 + 0.1 * std::abs(u(rng));
    t.hold_s = 1.0 + std::abs(u(rng));
    t.appro_s = 3.0 + u(rng);
    if (k % 3 == 0) t.roll_rad = 5.0 * u(rng);
    const datasets::TaskSpec b = ParseTask(TaskYaml(t), "task.yaml");
    EXPECT_EQ(b.arm, t.arm);
    EXPECT_EQ(b.commanded_instrument, t.commanded_instrument);
    EXPECT_LT((b.goal_W - t.goal_W).norm(), 1e-12);
    EXPECT_LT((b.goal_normal_W - t.goal_normal_W).norm(), 1e-12);
    EXPECT_LT((b.safe_W - t.safe_W).norm(), 1e-12);
    EXPECT_NEAR(b.push_depth_m, t.push_depth_m, 1e-12);
    EXPECT_NEAR(b.appro_s, t.appro_s, 1e-12);
    ASSERT_EQ(b.roll_rad.has_value(), t.roll_rad.has_value());
    if (t.roll_rad) {
      EXPECT_NEAR(*b.roll_rad, *t.roll_rad, 1e-12);
    }
  }
  // The built-in scenario's task, written as a task file, reads back as the same task; and a
  // scenario's task block takes the task file's keys.
  const datasets::Scenario sc = datasets::DefaultScenario();
  const datasets::TaskSpec t = ParseTask(TaskYaml(sc.task), "task.yaml");
  EXPECT_LT((t.goal_W - sc.task.goal_W).norm(), 1e-12);
  EXPECT_EQ(t.commanded_instrument, sc.task.commanded_instrument);
  std::string yaml = ScenarioYaml(sc);
  yaml.replace(yaml.find("arm: /PSM2"), 10, "arm: /PSM3\n  roll_rad: 0.25");
  const datasets::Scenario sc2 = ParseScenario(yaml, "scenario.yaml");
  EXPECT_EQ(sc2.task.arm, "/PSM3");
  ASSERT_TRUE(sc2.task.roll_rad.has_value());
  EXPECT_DOUBLE_EQ(*sc2.task.roll_rad, 0.25);
}

TEST(TaskYaml, BadTasksNameTheFileTheKeyAndTheValue) {
  const std::string ok = "goal_m: [0.01, 0.02, 0.1]\ngoal_normal: [0, 0, -1]\nsafe_m: [0, 0, 0.05]\n";
  EXPECT_NO_THROW(ParseTask(ok, "t.yaml"));
  // A unit normal written with rounding (|n| a hair above 1) is a normal, not a position out of range.
  EXPECT_NO_THROW(ParseTask("goal_m: [0.01, 0.02, 0.1]\ngoal_normal: [0.1112926131699, -0.0361755297751, 0.9931290375874]\n"
                            "safe_m: [0, 0, 0.05]\n", "t.yaml"));
  struct Case {
    std::string yaml, want;
  };
  const std::vector<Case> cases = {
      {"goal_normal: [0, 0, -1]\nsafe_m: [0, 0, 0.05]\n", "t.yaml: goal_m: missing"},
      {ok + "bogus: 1\n", "t.yaml: bogus: unknown key"},
      {ok + "push_depth_m: .nan\n", "t.yaml: push_depth_m: expected a finite number, got nan"},
      {ok + "push_depth_m: 0.06\n", "push_depth_m: must be in [0, 0.05] m"},
      {ok + "push_depth_m: -0.001\n", "push_depth_m"},
      {ok + "hold_s: 1e308\n", "hold_s: must be in [0, 600] s"},
      {ok + "appro_s: 0\n", "appro_s: must be in [0.1, 600] s"},
      {ok + "depart_s: .inf\n", "depart_s"},
      {ok + "roll_rad: 1e9\n", "roll_rad: must be within"},
      {ok + "arm: PSM2\n", "arm: must be an absolute ROS namespace"},
      {"goal_m: [0.01, .nan, 0.1]\ngoal_normal: [0, 0, -1]\nsafe_m: [0, 0, 0.05]\n", "t.yaml: goal_m[1]: expected a finite number"},
      {"goal_m: [0.01, 0.02, 2]\ngoal_normal: [0, 0, -1]\nsafe_m: [0, 0, 0.05]\n", "goal_m: must be finite and within 1 m"},
      {"goal_m: [0.01, 0.02, 0.1]\ngoal_normal: [0, 0, 0]\nsafe_m: [0, 0, 0.05]\n", "goal_normal: must be a finite, non-zero vector"},
      {"goal_m: [0.01, 0.02]\ngoal_normal: [0, 0, 1]\nsafe_m: [0, 0, 0.05]\n", "goal_m: expected [x, y, z]"},
      {"goal_m: [0.01, 0.02, 0.1\n", "t.yaml: not valid YAML"},
  };
  for (const Case& c : cases) {
    try {
      (void)ParseTask(c.yaml, "t.yaml");
      ADD_FAILURE() << "accepted: " << c.yaml;
    } catch (const ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find(c.want), std::string::npos) << e.what() << "\nwanted: " << c.want;
    }
  }
}

}  // namespace
}  // namespace trocar::runtime
