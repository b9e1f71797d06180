// The simulated RCM arm on the real dVRK PSM kinematics: inverse kinematics against forward
// kinematics over random joint values, the RCM property, limits, latency and speed limits.
#include <gtest/gtest.h>

#include <cstdio>
#include <random>
#include <string>

#include "trocar/common/rcm.hpp"
#include "trocar/control/arm.hpp"
#include "trocar/datasets/dvrk_io.hpp"

namespace trocar::control {
namespace {

SimulatedRcmArmParams PsmParams() {
  const std::string dir = std::string(TROCAR_SOURCE_DIR) + "/datasets/dvrk/";
  SimulatedRcmArmParams p;
  p.chain = datasets::ReadDvrkArmWithTool(dir + "kinematic_PSM.json", dir + "tool_LARGE_NEEDLE_DRIVER_400006.json");
  p.T_W_base = Pose3::Identity();
  p.T_W_base.translation() = Vec3(0.1, -0.05, 0.07);
  p.T_W_base.linear() = Eigen::AngleAxisd(0.7, Vec3(1, 2, 3).normalized()).toRotationMatrix();
  p.latency_s = 0.02;
  p.max_revolute_speed = 1.0;
  p.max_prismatic_speed = 0.1;
  return p;
}

std::vector<double> Zero(const SimulatedRcmArmParams& p) {
  std::vector<double> q(p.chain.size(), 0.0);
  q[2] = 0.1;
  return q;
}

JointState Js(const std::vector<double>& q) {
  JointState j;
  j.size = q.size();
  for (std::size_t i = 0; i < q.size(); ++i) j.position[i] = q[i];
  return j;
}

// A set-point the rod can take: the tip at `tip`, z along the shaft, the roll of `R_ref` held.
Pose3 ShaftPose(const SimulatedRcmArm& arm, const Vec3& tip, const Mat3& R_ref) {
  Pose3 T = Pose3::Identity();
  T.translation() = tip;
  T.linear() = ShaftOrientation(arm.rcm_W(), tip, R_ref);
  return T;
}

TEST(SimulatedRcmArm, InverseKinematicsInvertsForwardKinematicsOverRandomJoints) {
  const SimulatedRcmArmParams p = PsmParams();
  const SimulatedRcmArm arm(p, Zero(p), 0.0);
  std::mt19937 rng(11);
  const auto& j = p.chain.joints();
  std::uniform_real_distribution<double> yaw(-1.2, 1.2), pitch(-0.7, 0.7), ins(0.05, j[2].q_max - 0.01);
  std::uniform_real_distribution<double> jitter(-0.15, 0.15);
  for (int k = 0; k < 500; ++k) {
    std::vector<double> q = Zero(p);
    q[0] = yaw(rng), q[1] = pitch(rng), q[2] = ins(rng);
    const Vec3 tip = arm.ForwardTip(Js(q));
    // The RCM: the tip lies on the line through the base origin at distance set by the insertion.
    std::vector<double> hint_q = q;
    hint_q[0] += jitter(rng), hint_q[1] += jitter(rng), hint_q[2] = std::clamp(q[2] + 0.3 * jitter(rng), 0.0, j[2].q_max);
    JointState sol;
    ASSERT_EQ(arm.InverseKinematics(tip, Js(hint_q), &sol), Status::kOk) << k;
    EXPECT_LT((arm.ForwardTip(sol) - tip).norm(), 1e-7) << k;
    for (int c = 0; c < 3; ++c) EXPECT_NEAR(sol.position[c], q[c], 1e-5) << k << " joint " << c;
  }
}

TEST(SimulatedRcmArm, ShaftPassesThroughTheRcmAndUnreachableGoalsAreNamed) {
  const SimulatedRcmArmParams p = PsmParams();
  const SimulatedRcmArm arm(p, Zero(p), 0.0);
  const Vec3 rcm = arm.rcm_W();
  // Two insertions at the same angles: tips on one line through the RCM.
  std::vector<double> a = Zero(p), b = Zero(p);
  a[0] = b[0] = 0.4, a[1] = b[1] = -0.3, a[2] = 0.08, b[2] = 0.16;
  const Vec3 ta = arm.ForwardTip(Js(a)), tb = arm.ForwardTip(Js(b));
  EXPECT_LT((ta - rcm).cross(tb - rcm).norm() / ((ta - rcm).norm() * (tb - rcm).norm()), 1e-4);
  // Past the insertion limit along the same direction.
  const Vec3 far = rcm + (tb - rcm).normalized() * 0.35;
  const Reachability r = arm.Reachable(far);
  EXPECT_FALSE(r.ok);
  EXPECT_NE(std::string(r.reason.data()).find("insertion"), std::string::npos) << r.reason.data();
  // Behind the RCM (outside the cone of yaw and pitch).
  const Reachability r2 = arm.Reachable(rcm - (tb - rcm).normalized() * 0.1);
  EXPECT_FALSE(r2.ok);
  EXPECT_TRUE(arm.Reachable(tb).ok);
}

TEST(SimulatedRcmArm, ReachabilityDoesNotDependOnTheHintAndNamesTheCone) {
  // Over random tips: one made from joints within the limits is reachable from any current pose
  // (the IK is not trapped on the mirrored, negative-insertion branch by a far hint); one made
  // with yaw or pitch past its limit (insertion within range) is not, and its reason names the
  // RCM cone, not the insertion.
  const SimulatedRcmArmParams p = PsmParams();
  const auto& j = p.chain.joints();
  std::mt19937 rng(12);
  std::uniform_real_distribution<double> yaw(j[0].q_min + 0.02, j[0].q_max - 0.02), pitch(j[1].q_min + 0.02, j[1].q_max - 0.02);
  std::uniform_real_distribution<double> ins(0.03, j[2].q_max - 0.01), u(0.0, 1.0);
  int cone_cases = 0;
  for (int k = 0; k < 300; ++k) {
    std::vector<double> start = Zero(p);
    start[0] = yaw(rng), start[1] = pitch(rng), start[2] = ins(rng);
    const SimulatedRcmArm arm(p, start, 0.0);
    std::vector<double> q = Zero(p);
    q[0] = yaw(rng), q[1] = pitch(rng), q[2] = ins(rng);
    const Reachability in = arm.Reachable(arm.ForwardTip(Js(q)));
    EXPECT_TRUE(in.ok) << k << ": " << in.reason.data();
    // Past yaw's limit by 10–60° (mirrored through 180° this stays past it) or pitch's by 10–35°.
    const bool on_yaw = u(rng) < 0.5;
    const double over = (on_yaw ? 0.17 + 0.70 * u(rng) : 0.17 + 0.44 * u(rng)) * (u(rng) < 0.5 ? -1.0 : 1.0);
    const int c = on_yaw ? 0 : 1;
    q[static_cast<std::size_t>(c)] = (over > 0 ? j[static_cast<std::size_t>(c)].q_max : j[static_cast<std::size_t>(c)].q_min) + over;
    const Reachability out = arm.Reachable(arm.ForwardTip(Js(q)));
    EXPECT_FALSE(out.ok) << k;
    const std::string why = out.reason.data();
    if (!out.ok) {
      EXPECT_NE(why.find("RCM cone"), std::string::npos) << k << ": " << why;
      ++cone_cases;
    }
  }
  EXPECT_EQ(cone_cases, 300);
}

TEST(SimulatedRcmArm, GoalsArriveAfterTheLatencyAndJointsRespectTheirSpeedLimits) {
  const SimulatedRcmArmParams p = PsmParams();
  SimulatedRcmArm arm(p, Zero(p), 0.0);
  CartesianState start;
  ASSERT_TRUE(arm.measured_cp(0.0, &start));
  std::vector<double> q = Zero(p);
  q[0] = 0.3, q[2] = 0.15;
  const Pose3 goal = ShaftPose(arm, arm.ForwardTip(Js(q)), start.T_W_tip.linear());
  ASSERT_EQ(arm.servo_cp(0.0, goal), Status::kOk);
  CartesianState m;
  ASSERT_TRUE(arm.measured_cp(0.019, &m));  // before the latency: not moved
  EXPECT_LT((m.T_W_tip.translation() - start.T_W_tip.translation()).norm(), 1e-12);
  JointState prev, now;
  ASSERT_TRUE(arm.measured_js(0.02, &prev));
  double t = 0.02;
  for (int k = 0; k < 100; ++k) {
    t += 0.01;
    ASSERT_TRUE(arm.measured_js(t, &now));
    EXPECT_LE(std::abs(now.position[0] - prev.position[0]), 1.0 * 0.01 + 1e-12);
    EXPECT_LE(std::abs(now.position[2] - prev.position[2]), 0.1 * 0.01 + 1e-12);
    prev = now;
  }
  // 0.3 rad at 1 rad/s and 5 cm at 0.1 m/s: there after 0.5 s.
  ASSERT_TRUE(arm.measured_cp(0.6, &m));
  EXPECT_LT((m.T_W_tip.translation() - goal.translation()).norm(), 1e-7);
  // An unreachable goal is refused and leaves the setpoint.
  const Pose3 bad = ShaftPose(arm, arm.rcm_W() + (goal.translation() - arm.rcm_W()).normalized() * 0.4, goal.linear());
  EXPECT_EQ(arm.servo_cp(0.6, bad), Status::kNoSolution);
  ASSERT_TRUE(arm.measured_cp(1.0, &m));
  EXPECT_LT((m.T_W_tip.translation() - goal.translation()).norm(), 1e-7);
  arm.InjectFault();
  EXPECT_EQ(arm.operating_state(), OperatingState::kFault);
  EXPECT_NE(arm.servo_cp(1.0, goal), Status::kOk);
}

// The dVRK tool's tip frame with the wrist straight: its z axis runs along the shaft, from the
// RCM to the tip, for any yaw, pitch, insertion and roll (300 seeded joint sets). Within 2e-5 rad:
// the dVRK files give π/2 as 1.5708 (3.7e-6 rad short), several times along the chain.
TEST(SimulatedRcmArm, MeasuredTipFrameRunsAlongTheShaft) {
  const SimulatedRcmArmParams p = PsmParams();
  std::mt19937_64 rng(20261217);
  const auto& joints = p.chain.joints();
  double worst = 0.0;
  for (int k = 0; k < 300; ++k) {
    std::vector<double> q(p.chain.size(), 0.0);
    for (std::size_t j = 0; j < 4 && j < q.size(); ++j) {
      const double lo = std::max(joints[j].q_min, j == 2 ? 0.02 : -3.0), hi = std::min(joints[j].q_max, 3.0);
      q[j] = std::uniform_real_distribution<double>(lo, hi)(rng);
    }
    SimulatedRcmArm arm(p, q, 0.0);
    CartesianState m;
    ASSERT_TRUE(arm.measured_cp(0.0, &m));
    worst = std::max(worst, ShaftMisalignmentRad(arm.rcm_W(), m.T_W_tip));
    EXPECT_NEAR(m.T_W_tip.linear().determinant(), 1.0, 1e-9);
  }
  std::printf("tip frame z axis within %.1e rad of the shaft\n", worst);
  EXPECT_LT(worst, 2e-5);
}

// The commanded pose (z along the shaft, the measured roll held) is one the whole dVRK chain
// reaches with its wrist straight: a full-chain inverse kinematics (damped Newton on position and
// orientation over all joints, from the arm's joints) lands on the pose with the wrist joints at
// zero and the roll joint where it was. 200 seeded reachable tips.
TEST(SimulatedRcmArm, CommandedShaftPoseIsReachedWithTheWristStraight) {
  const SimulatedRcmArmParams p = PsmParams();
  const std::size_t n = p.chain.size();
  ASSERT_GE(n, 6u);
  std::mt19937_64 rng(7);
  const auto fk = [&](const std::vector<double>& q) {
    Pose3 T = p.T_W_base;
    for (std::size_t i = 0; i < n; ++i) T = T * DhChain::JointTransform(p.chain.joints()[i], q[i]);
    return Pose3(T * p.chain.T_last_tip());
  };
  const auto error = [&](const Pose3& T, const Pose3& goal) {
    Eigen::Matrix<double, 6, 1> e;
    e.head<3>() = T.translation() - goal.translation();
    const Eigen::AngleAxisd aa(goal.linear().transpose() * T.linear());
    e.tail<3>() = aa.angle() * aa.axis();
    return e;
  };
  double worst_wrist = 0.0, worst_roll = 0.0, worst_residual = 0.0;
  for (int k = 0; k < 200; ++k) {
    std::vector<double> q0(n, 0.0);
    q0[0] = std::uniform_real_distribution<double>(-0.8, 0.8)(rng);
    q0[1] = std::uniform_real_distribution<double>(-0.6, 0.6)(rng);
    q0[2] = std::uniform_real_distribution<double>(0.05, 0.2)(rng);
    q0[3] = std::uniform_real_distribution<double>(-1.5, 1.5)(rng);
    SimulatedRcmArm arm(p, q0, 0.0);
    CartesianState m;
    ASSERT_TRUE(arm.measured_cp(0.0, &m));
    // A new tip 1–3 cm away inside the workspace, commanded as the task controller does.
    std::vector<double> qt = q0;
    qt[0] += std::uniform_real_distribution<double>(-0.1, 0.1)(rng);
    qt[1] += std::uniform_real_distribution<double>(-0.1, 0.1)(rng);
    qt[2] += std::uniform_real_distribution<double>(-0.02, 0.02)(rng);
    const Pose3 goal = ShaftPose(arm, arm.ForwardTip(Js(qt)), m.T_W_tip.linear());
    const Vec3 u0 = (m.T_W_tip.translation() - arm.rcm_W()).normalized(), u1 = (goal.translation() - arm.rcm_W()).normalized();
    const double swing = std::atan2(u0.cross(u1).norm(), u0.dot(u1));
    ASSERT_EQ(arm.servo_cp(0.0, goal), Status::kOk);
    std::vector<double> q = q0;
    for (int it = 0; it < 60; ++it) {
      const Eigen::Matrix<double, 6, 1> e = error(fk(q), goal);
      if (e.norm() < 1e-12) break;
      Eigen::MatrixXd J(6, static_cast<long>(n));
      for (std::size_t j = 0; j < n; ++j) {
        std::vector<double> a = q, b = q;
        a[j] += 1e-7, b[j] -= 1e-7;
        J.col(static_cast<long>(j)) = (error(fk(a), goal) - error(fk(b), goal)) / 2e-7;
      }
      const Eigen::MatrixXd JJt = J * J.transpose() + 1e-12 * Eigen::MatrixXd::Identity(6, 6);
      const Eigen::VectorXd dq = J.transpose() * JJt.ldlt().solve(e);
      for (std::size_t j = 0; j < n; ++j) q[j] -= dq[static_cast<long>(j)];
    }
    worst_residual = std::max(worst_residual, error(fk(q), goal).norm());
    for (std::size_t j = 4; j < 6; ++j) worst_wrist = std::max(worst_wrist, std::abs(q[j]));
    // Holding the roll by the least rotation about the new shaft moves the roll joint by less
    // than the shaft swings (the yaw–pitch gimbal turns the frame about the shaft as it swings).
    worst_roll = std::max(worst_roll, std::abs(q[3] - q0[3]) / std::max(swing, 1e-9));
  }
  std::printf("full-chain IK of 200 commanded poses: residual %.1e, wrist joints within %.1e rad, roll joint moved "
              "at most %.2f x the shaft's swing\n",
              worst_residual, worst_wrist, worst_roll);
  EXPECT_LT(worst_residual, 1e-9);
  EXPECT_LT(worst_wrist, 2e-5);  // straight (the files' 1.5708); a 1° misaligned pose needs ~1.7e-2 rad
  EXPECT_LT(worst_roll, 1.0);
}

// What a real PSM would not end where it is told: a set-point whose z axis is off the shaft by
// more than 1°, a reflection, a matrix that is no rotation; and an arm not enabled or not homed.
TEST(SimulatedRcmArm, SetPointsTheRodCannotTakeAreRefused) {
  const SimulatedRcmArmParams p = PsmParams();
  SimulatedRcmArm arm(p, Zero(p), 0.0);
  CartesianState m;
  ASSERT_TRUE(arm.measured_cp(0.0, &m));
  const Vec3 tip = m.T_W_tip.translation() + 0.005 * (m.T_W_tip.translation() - arm.rcm_W()).normalized();
  const Pose3 ok = ShaftPose(arm, tip, m.T_W_tip.linear());
  const Vec3 side = ok.linear().col(0);
  for (double deg : {0.5, 0.9, 1.1, 5.0, 90.0}) {
    Pose3 tilted = ok;
    tilted.linear() = Eigen::AngleAxisd(deg * M_PI / 180.0, side).toRotationMatrix() * ok.linear();
    EXPECT_EQ(arm.servo_cp(0.0, tilted), deg <= 1.0 ? Status::kOk : Status::kInvalidInput) << deg << "°";
  }
  Pose3 mirrored = ok;
  mirrored.linear().col(0) *= -1.0;  // det −1, z still along the shaft
  EXPECT_EQ(arm.servo_cp(0.0, mirrored), Status::kInvalidInput);
  Pose3 scaled = ok;
  scaled.linear() *= 1.01;
  EXPECT_EQ(arm.servo_cp(0.0, scaled), Status::kInvalidInput);
  arm.SetOperatingState(OperatingState::kEnabled, false);
  EXPECT_FALSE(arm.homed());
  EXPECT_EQ(arm.servo_cp(0.0, ok), Status::kInvalidInput);
  arm.SetOperatingState(OperatingState::kDisabled, true);
  EXPECT_EQ(arm.servo_cp(0.0, ok), Status::kInvalidInput);
  arm.SetOperatingState(OperatingState::kEnabled, true);
  EXPECT_EQ(arm.servo_cp(0.0, ok), Status::kOk);
}

TEST(SimulatedRcmArm, BadConstructionIsAnInputError) {
  SimulatedRcmArmParams p = PsmParams();
  std::vector<double> q = Zero(p);
  q[2] = 1.0;  // past the insertion limit
  EXPECT_THROW(SimulatedRcmArm(p, q, 0.0), ConfigError);
  EXPECT_THROW(SimulatedRcmArm(p, std::vector<double>(2, 0.0), 0.0), ConfigError);
  p.max_revolute_speed = 0.0;
  EXPECT_THROW(SimulatedRcmArm(p, Zero(p), 0.0), ConfigError);
}

}  // namespace
}  // namespace trocar::control
