// The CRTK arm bridge against trocar's simulated PSM running as a ROS node, through a real
// roscore (tests/ros/with_roscore.sh starts one on loopback): the bridge reads the arm where the
// model puts it, drives it to a servo_cp goal, and reports no measurement and a fault within its
// timeout once the arm node is killed (the task FSM's arm-fault guard turns that into
// Z-emergency: TaskFsm.OverPushAndArmFaultAreZEmergency).
#include <gtest/gtest.h>
#include <ros/ros.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>

#include <chrono>
#include <cstdio>
#include <cmath>
#include <thread>

#include "arm_bridge.hpp"
#include "psm_model.hpp"

extern char** environ;

namespace trocar::roslink {
namespace {

using Clock = std::chrono::steady_clock;

pid_t StartSimPsm() {
  const std::string exe = TROCAR_SIM_PSM_NODE;
  char* argv[] = {const_cast<char*>(exe.c_str()), nullptr};
  pid_t pid = -1;
  if (posix_spawn(&pid, exe.c_str(), nullptr, nullptr, argv, environ) != 0) return -1;
  return pid;
}

TEST(RosArmBridge, DrivesTheSimulatedPsmNodeAndFaultsWhenItDies) {
  if (std::getenv("ROS_MASTER_URI") == nullptr) GTEST_SKIP() << "no roscore (run through tests/ros/with_roscore.sh)";
  int argc = 0;
  ros::init(argc, nullptr, "trocar_arm_bridge_test", ros::init_options::NoSigintHandler | ros::init_options::AnonymousName);
  ASSERT_TRUE(ros::master::check()) << "roscore not reachable at " << std::getenv("ROS_MASTER_URI");
  const pid_t node = StartSimPsm();
  ASSERT_GT(node, 0);
  // The planner's side builds the same model of the arm (the built-in scenario's PSM).
  const Vec3 none = Vec3::Constant(NAN);
  auto model = MakePsm(DefaultArmFile(), DefaultToolFile(), none, none, none, 0.02, "test");
  ArmBridgeParams p;
  p.model = model->params();
  p.timeout_s = 0.25;
  RosArmPort arm(p);
  ASSERT_TRUE(arm.WaitForArm(20.0)) << "no measured_cp / operating_state from the node";
  control::CartesianState m0, ref;
  ASSERT_TRUE(arm.measured_cp(0.0, &m0));
  ASSERT_TRUE(model->measured_cp(0.0, &ref));
  EXPECT_LT((m0.T_W_tip.translation() - ref.T_W_tip.translation()).norm(), 1e-9);
  EXPECT_EQ(arm.operating_state(), control::OperatingState::kEnabled);
  EXPECT_LT((arm.rcm_W() - model->rcm_W()).norm(), 1e-12);

  // 1 cm deeper along the shaft, commanded at 20 Hz: the node's arm gets there (speed limits
  // 0.2 m/s insertion: well within 1.5 s).
  Pose3 goal = m0.T_W_tip;
  goal.translation() += 0.01 * (m0.T_W_tip.translation() - arm.rcm_W()).normalized();
  double err = INFINITY;
  for (int k = 0; k < 30 && err > 1e-5; ++k) {
    ASSERT_EQ(arm.servo_cp(0.05 * k, goal), Status::kOk);
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    control::CartesianState m;
    if (arm.measured_cp(0.05 * k, &m)) err = (m.T_W_tip.translation() - goal.translation()).norm();
  }
  EXPECT_LT(err, 1e-5);
  control::JointState q;
  EXPECT_TRUE(arm.measured_js(1.0, &q));
  EXPECT_EQ(q.size, model->params().chain.size());
  // Outside the workspace: refused before anything is published.
  Pose3 far = goal;
  far.translation() = arm.rcm_W() + 0.5 * (goal.translation() - arm.rcm_W()).normalized();
  EXPECT_EQ(arm.servo_cp(2.0, far), Status::kNoSolution);

  // The arm node dies: within the timeout (plus the 100 Hz publishing period and slack for a
  // loaded machine) the bridge has no measurement and reports a fault.
  ASSERT_EQ(kill(node, SIGKILL), 0);
  const auto killed = Clock::now();
  int status = 0;
  waitpid(node, &status, 0);
  double faulted_after = INFINITY;
  while (std::chrono::duration<double>(Clock::now() - killed).count() < 3.0) {
    control::CartesianState m;
    if (!arm.measured_cp(3.0, &m) && arm.operating_state() == control::OperatingState::kFault) {
      faulted_after = std::chrono::duration<double>(Clock::now() - killed).count();
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  std::printf("servo_cp goal reached to %.2e m; fault reported %.3f s after the kill (timeout %.2f s)\n", err,
              faulted_after, p.timeout_s);
  EXPECT_LE(faulted_after, p.timeout_s + 0.25);
  EXPECT_GE(faulted_after, 0.0);
  ros::shutdown();
}

}  // namespace
}  // namespace trocar::roslink
