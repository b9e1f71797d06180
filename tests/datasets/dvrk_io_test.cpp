// The dVRK PSM with its large needle driver read from the shared dVRK configuration files, and
// the remote centre of motion that its geometry must have: whatever the joints, the shaft passes
// through the base origin, and the insertion joint slides the wrist along it.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <random>
#include <string>

#include "trocar/common/status.hpp"
#include "trocar/datasets/dvrk_io.hpp"

namespace trocar::datasets {
namespace {

const std::filesystem::path kDvrk = std::filesystem::path(TROCAR_SHARED_DATA) / "dvrk";

DhChain Psm() {
  return ReadDvrkArmWithTool(kDvrk / "kinematic_PSM.json", kDvrk / "tool_LARGE_NEEDLE_DRIVER_400006.json");
}

TEST(DvrkIo, ReadsThePsmAndItsToolWithCommentsAndTheTooltipOffset) {
  const DhChain psm = Psm();
  ASSERT_EQ(psm.size(), 6u);
  const char* names[] = {"yaw", "pitch", "insertion", "roll", "wrist_pitch", "wrist_yaw"};
  for (std::size_t i = 0; i < 6; ++i) EXPECT_EQ(psm.joints()[i].name, names[i]);
  EXPECT_TRUE(psm.joints()[2].prismatic);
  EXPECT_DOUBLE_EQ(psm.joints()[2].offset, -0.4318);
  EXPECT_DOUBLE_EQ(psm.joints()[2].q_max, 0.24);
  EXPECT_DOUBLE_EQ(psm.joints()[3].d, 0.4162);
  EXPECT_DOUBLE_EQ(psm.joints()[5].a, 0.0091);
  EXPECT_DOUBLE_EQ(psm.T_last_tip().linear()(0, 1), -1.0);
  EXPECT_DOUBLE_EQ(psm.T_last_tip().linear()(2, 0), -1.0);
}

TEST(DvrkIo, ThePsmShaftAlwaysPassesThroughTheRemoteCentreOfMotion) {
  const DhChain psm = Psm();
  std::mt19937 rng(11);
  for (int trial = 0; trial < 1000; ++trial) {
    std::vector<double> q;
    for (const auto& j : psm.joints()) q.push_back(std::uniform_real_distribution<double>(j.q_min, j.q_max)(rng));
    ASSERT_EQ(psm.FirstOutOfLimits(q), psm.size());
    // The roll frame (frame 4) sits on the shaft; its z axis is the shaft.
    const Pose3 roll = psm.T_base_frame(q, 4);
    const Vec3 p = roll.translation(), z = roll.linear().col(2);
    EXPECT_LT((p - p.dot(z) * z).norm(), 1e-12) << trial;  // the base origin is on the line
    EXPECT_NEAR(p.norm(), std::abs(q[2] - 0.4318 + 0.4162), 1e-12) << trial;
    // Insertion slides the wrist along the shaft, the rest fixed.
    std::vector<double> q2 = q;
    q2[2] += 0.01;
    EXPECT_LT((psm.T_base_frame(q2, 4).translation() - (p + 0.01 * z)).norm(), 1e-12) << trial;
    // Roll and the wrist do not move the shaft.
    std::vector<double> q3 = q;
    q3[3] += 0.3, q3[4] = 0.0, q3[5] = 0.0;
    EXPECT_LT((psm.T_base_frame(q3, 4).linear().col(2) - z).norm(), 1e-12) << trial;
  }
}

TEST(DvrkIo, ErrorsNameTheFileAndTheKey) {
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / "trocar_dvrk_io_test";
  std::filesystem::create_directories(dir);
  const auto write = [&](const char* name, const char* text) {
    std::ofstream(dir / name) << text;
    return dir / name;
  };
  const auto expect = [](const std::filesystem::path& arm, const std::filesystem::path& tool, const std::string& needle) {
    try {
      (void)ReadDvrkArmWithTool(arm, tool);
      ADD_FAILURE() << "no error, expected " << needle;
    } catch (const ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  const auto tool = kDvrk / "tool_LARGE_NEEDLE_DRIVER_400006.json";
  expect(dir / "missing.json", tool, "missing.json: cannot open");
  expect(write("bad.json", "{ // comment\n \"DH\": {\"convention\": \"modified\", \"joints\": [{\"alpha\": 1}]}}"), tool,
         "bad.json: DH.joints[0].A: missing");
  expect(write("std.json", "{\"DH\": {\"convention\": \"standard\", \"joints\": []}}"), tool, "std.json: DH.convention");
  expect(write("trunc.json", "{\"DH\": {"), tool, "trunc.json: not valid JSON");
  // The arm must be the PSM's remote-centre structure (revolute, revolute, prismatic) and the tool
  // all revolute: a tool file given as the arm, or a revolute insertion, is refused.
  expect(tool, tool, "tool_LARGE_NEEDLE_DRIVER_400006.json: DH.joints[2].type: expected prismatic");
  std::ifstream arm_in(kDvrk / "kinematic_PSM.json");
  std::string arm_text((std::istreambuf_iterator<char>(arm_in)), std::istreambuf_iterator<char>());
  std::string revolute = arm_text;
  revolute.replace(revolute.find("\"prismatic\""), 11, "\"revolute\"");
  expect(write("rev.json", revolute.c_str()), tool, "rev.json: DH.joints[2].type: expected prismatic (the insertion)");
  expect(kDvrk / "kinematic_PSM.json", kDvrk / "kinematic_PSM.json", "kinematic_PSM.json: DH.joints[2].type: expected revolute");
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace trocar::datasets
