// The planner threads of the task on a hand-made world (a floor of voxels, an instrument crossing
// above it) with the simulated PSM: the phases run in order, the tool never enters the floor, and
// the 100 Hz, 200 Hz and arm threads allocate nothing after warm-up.
#include <gtest/gtest.h>

#include <array>
#include <functional>
#include <memory>
#include <optional>
#include <string>

#include "alloc_counter.hpp"
#include "trocar/common/rcm.hpp"
#include "trocar/control/task_controller.hpp"
#include "trocar/datasets/dvrk_io.hpp"

namespace trocar::control {
namespace {

struct Rig {
  std::unique_ptr<SimulatedRcmArm> arm;
  WorldMailbox world;
  std::unique_ptr<TaskController> task;
  std::shared_ptr<mapping::RaycastScene> scene;
};

// A 6 × 6 cm floor of 1 mm voxels at z ∈ [−1, 0] mm; the RCM 12 cm above it.
std::unique_ptr<Rig> MakeRig(const Vec3& goal, double stamp, const std::vector<mapping::VoxelBox>& extra = {},
                             std::optional<planning::JerkLimits> shaping = std::nullopt,
                             const std::function<void(TaskControllerParams*)>& tweak = {}) {
  auto rig = std::make_unique<Rig>();
  const std::string dir = std::string(TROCAR_SOURCE_DIR) + "/datasets/dvrk/";
  SimulatedRcmArmParams p;
  p.chain = datasets::ReadDvrkArmWithTool(dir + "kinematic_PSM.json", dir + "tool_LARGE_NEEDLE_DRIVER_400006.json");
  const Vec3 rcm(0.03, -0.02, 0.12);
  std::vector<double> q(p.chain.size(), 0.0);
  q[2] = 0.1;
  p.T_W_base.setIdentity();
  p.T_W_base.translation() = rcm;
  p.T_W_base.linear() = Eigen::Quaterniond::FromTwoVectors(p.chain.T_base_tip(q).translation().normalized(),
                                                           (goal - rcm).normalized()).toRotationMatrix();
  const Vec3 start(0.025, -0.015, 0.06);
  SimulatedRcmArm probe(p, q, 0.0);
  JointState hint, sol;
  hint.size = q.size();
  for (std::size_t i = 0; i < q.size(); ++i) hint.position[i] = q[i];
  EXPECT_EQ(probe.InverseKinematics(start, hint, &sol), Status::kOk);
  std::vector<double> q0(sol.position.begin(), sol.position.begin() + static_cast<long>(q.size()));
  rig->arm = std::make_unique<SimulatedRcmArm>(p, q0, 0.0);
  std::vector<mapping::VoxelBox> voxels;
  for (int i = -30; i < 30; ++i) {
    for (int j = -30; j < 30; ++j) voxels.push_back({Vec3((i + 0.5) * 1e-3, (j + 0.5) * 1e-3, -0.5e-3), 1e-3});
  }
  voxels.insert(voxels.end(), extra.begin(), extra.end());
  rig->scene = std::make_shared<mapping::RaycastScene>(mapping::RaycastSceneParams{.view_origin_W = rcm});
  rig->scene->SetVoxels(voxels);
  rig->scene->Commit();
  auto w = std::make_shared<WorldSnapshot>();
  w->scene = rig->scene->Snapshot();
  w->stamp_s = stamp;
  w->version = 1;
  rig->world.Publish(w);
  TaskControllerParams tp;
  tp.goal_W = goal;
  tp.goal_normal_W = Vec3::UnitZ();
  tp.push_depth_m = 0.003;
  tp.safe_W = start;
  tp.appro_s = 3.0, tp.push_s = 1.0, tp.release_s = 1.0, tp.depart_s = 3.0;
  tp.fsm.hold_s = 0.5;
  tp.fsm.perception_timeout_s = 1e9;  // the world is static here
  tp.map.theta_max_rad = 1.0;
  tp.map.n_theta = 20;
  tp.map.n_phi = 60;
  tp.local.jerk_limits = shaping;
  if (tweak) tweak(&tp);
  rig->task = std::make_unique<TaskController>(tp, rig->arm.get(), &rig->world);
  return rig;
}

// 20 Hz perception of another instrument pivoting about `other_rcm`: the rig's world with it as a
// track (its tip at tip(t), the velocity of the next 50 ms), or without it when not `seen`.
void PublishInstrument(Rig* rig, double t, long* version, int id, const Vec3& other_rcm,
                       const std::function<Vec3(double)>& tip, bool seen = true) {
  auto w = std::make_shared<WorldSnapshot>();
  w->scene = rig->scene->Snapshot();
  mapping::InstrumentTrack tr;
  tr.id = id;
  tr.rcm_W = other_rcm;
  tr.tip_W = tip(t);
  tr.tip_velocity_W = (tip(t + 0.05) - tr.tip_W) / 0.05;
  tr.radius_m = 0.0025;
  tr.stamp_s = t;
  if (seen) w->instruments = {tr};
  w->stamp_s = t;
  w->version = (*version)++;
  rig->world.Publish(w);
}

// With and without the jerk-limited shaping of the reference (task keys max_acceleration_mps2,
// max_jerk_mps3).
class TaskControllerRun : public testing::TestWithParam<bool> {};

TEST_P(TaskControllerRun, RunsTheTaskWithoutAllocatingInTheControlThreads) {
  auto rig = MakeRig(Vec3(0.0, 0.0, 0.0), 0.0, {},
                     GetParam() ? std::optional<planning::JerkLimits>(planning::JerkLimits{1.0, 10.0}) : std::nullopt);
  TaskController& task = *rig->task;
  task.StepMaps(0.0);
  task.Start();
  long allocations = 0;
  double min_gap = INFINITY;
  for (int k = 0; k <= 200 * 14; ++k) {  // 14 s at 200 Hz
    const double t = k * 0.005;
    if (k % 40 == 0) task.StepMaps(t);
    const bool warm = t > 0.2;
    if (warm) test::StartCountingAllocations();
    if (k % 2 == 0) task.StepGlobal(t);
    task.StepLocal(t);
    if (k % 10 == 0) task.StepArm(t);
    if (warm) allocations += test::StopCountingAllocations();
    if (task.state() == TaskState::kAppro || task.state() == TaskState::kDepart) {
      min_gap = std::min(min_gap, task.planned().back().tip_W.z());
    }
    if (task.finished()) break;
  }
  EXPECT_TRUE(task.completed()) << ToString(task.state());
  EXPECT_EQ(task.fsm().visited(), 0b111111u);
  EXPECT_EQ(allocations, 0);
  // Outside the contact phases the tip (a 2.5 mm rod) stays above the floor's top at z = 0.
  EXPECT_GT(min_gap, 0.0025);
  for (TaskState s : {TaskState::kAppro, TaskState::kPush, TaskState::kRelease, TaskState::kDepart}) {
    EXPECT_LT(task.phase_goal_error_m(s), 0.001) << ToString(s);
  }
}

INSTANTIATE_TEST_SUITE_P(Shaping, TaskControllerRun, testing::Bool(),
                         [](const testing::TestParamInfo<bool>& i) { return i.param ? "JerkLimited" : "Unshaped"; });

// What a display reads while the loops run (CurrentPlan): in Appro and Depart the DTR's control
// points from the reference tip (CP_0 follows it) to the phase goal, in Push and Release the straight
// segment to it, nothing while the tip holds or once the task is done; the goals are the task's.
TEST(TaskController, TheCurrentPlanRunsFromThePhaseStartToItsGoal) {
  auto rig = MakeRig(Vec3(0.0, 0.0, 0.0), 0.0);
  TaskController& task = *rig->task;
  task.StepMaps(0.0);
  task.Start();
  const Vec3 push = Vec3(0.0, 0.0, -0.003), safe(0.025, -0.015, 0.06);
  std::array<int, kNumTaskStates> seen{};
  TaskState last = TaskState::kIdle;
  Vec3 phase_start_tip = Vec3::Zero();
  // CP_0 is the reference of the last 100 Hz step: at most 10 ms of reference motion at the DS's
  // speed bound (0.25 m/s) behind the newest one.
  const double cp0_tol = 0.25 * 0.010 + 1e-9;
  TaskController::PlanView v;
  for (int k = 0; k <= 200 * 14 && !task.finished(); ++k) {
    const double t = k * 0.005;
    if (k % 40 == 0) task.StepMaps(t);
    if (k % 2 == 0) task.StepGlobal(t);
    task.StepLocal(t);
    if (k % 10 == 0) task.StepArm(t);
    task.CurrentPlan(&v);
    if (v.state != last) phase_start_tip = v.reference_tip_W;  // the reference the phase began from
    last = v.state;
    ++seen[static_cast<std::size_t>(v.state)];
    EXPECT_NEAR((v.push_W - push).norm(), 0.0, 1e-12);
    EXPECT_NEAR((v.safe_W - safe).norm(), 0.0, 1e-12);
    const double tol = 1e-6;  // the reference moves within the step that changed the phase
    if (task.completed()) {  // at the safe pose, still in Depart: nothing planned
      EXPECT_TRUE(v.path_W.empty());
      continue;
    }
    switch (v.state) {
      case TaskState::kAppro:
      case TaskState::kDepart: {
        ASSERT_GE(v.path_W.size(), 2u);
        const Vec3 goal = v.state == TaskState::kAppro ? v.approach_W : v.safe_W;
        EXPECT_LT((v.path_W.back() - goal).norm(), tol) << ToString(v.state);
        EXPECT_LT((v.path_W.front() - v.reference_tip_W).norm(), cp0_tol) << ToString(v.state);
        break;
      }
      case TaskState::kPush:
      case TaskState::kRelease:
        ASSERT_EQ(v.path_W.size(), 2u);
        EXPECT_LT((v.path_W.front() - phase_start_tip).norm(), tol);
        EXPECT_LT((v.path_W.back() - (v.state == TaskState::kPush ? v.push_W : v.approach_W)).norm(), tol);
        break;
      default: EXPECT_TRUE(v.path_W.empty()) << ToString(v.state);
    }
  }
  ASSERT_TRUE(task.completed());
  for (TaskState s : {TaskState::kAppro, TaskState::kPush, TaskState::kHold, TaskState::kRelease, TaskState::kDepart}) {
    EXPECT_GT(seen[static_cast<std::size_t>(s)], 0) << ToString(s);
  }
}

// Yield in contact, in the whole controller: once Push has begun, another instrument (a pivoting
// rod) moves in beside the tool's tip at 3 cm/s, rests there 1.5 s and leaves. The task
// withdraws along the shaft out of the tissue (the planned withdrawal within 2° of the shaft;
// the DS layer may still deflect the reference) at no more than the contact speed while the tip
// is below the goal surface, resumes once the instrument is clear, and
// completes; the true surface gap between the tool's rod and the instrument stays positive.
TEST(TaskController, YieldsToAnInstrumentInContactAndResumes) {
  auto rig = MakeRig(Vec3(0.0, 0.0, 0.0), 0.0);
  TaskController& task = *rig->task;
  const Vec3 rcm(0.03, -0.02, 0.12), other_rcm(-0.09, 0.0, 0.11);
  const Vec3 far_tip(-0.04, -0.002, 0.012), near_tip(-0.0035, -0.002, 0.012);
  double push_at = -1.0;
  // The instrument's tip at time t (moving in from push_at + 0.2 s, resting, leaving).
  const auto other_tip = [&](double t) -> Vec3 {
    if (push_at < 0.0) return far_tip;
    const double u = t - push_at - 0.2;
    const double in = std::clamp(u / 1.2, 0.0, 1.0), out = std::clamp((u - 2.7) / 1.2, 0.0, 1.0);
    return far_tip + (near_tip - far_tip) * (in - out);
  };
  task.StepMaps(0.0);
  task.Start();
  bool yielded = false, resumed = false;
  double min_gap = INFINITY, worst_angle_deg = 0.0, withdrawal_m = 0.0, in_tissue_speed = 0.0;
  long version = 2;
  TaskController::PlanView v;
  for (int k = 0; k <= 200 * 30 && !task.finished(); ++k) {
    const double t = k * 0.005;
    if (k % 10 == 0) PublishInstrument(rig.get(), t, &version, 7, other_rcm, other_tip);
    if (k % 10 == 0) task.StepMaps(t);
    if (k % 2 == 0) task.StepGlobal(t);
    task.StepLocal(t);
    if (k % 10 == 0) task.StepArm(t);
    if (push_at < 0.0 && task.state() == TaskState::kPush) push_at = t;
    const bool y = task.fsm().yielding();
    task.CurrentPlan(&v);
    if (y && v.path_W.size() == 2) {  // the withdrawal: from where the yield began, up the shaft
      const Vec3 d = v.path_W[1] - v.path_W[0], shaft = (rcm - v.path_W[0]).normalized();
      if (d.norm() > 1e-4) worst_angle_deg = std::max(worst_angle_deg, std::acos(std::clamp(d.normalized().dot(shaft), -1.0, 1.0)) * 180.0 / M_PI);
      withdrawal_m = std::max(withdrawal_m, d.norm());
    }
    // The withdrawal's speed while the tip is still in the tissue (below the goal surface).
    const auto& planned = task.planned();
    if (y && planned.size() >= 2) {
      const Vec3 tip = planned.back().tip_W;
      const double depth = (task.params().goal_W - tip).dot(task.params().goal_normal_W.normalized());
      const double speed = (tip - planned[planned.size() - 2].tip_W).norm() / 0.005;
      if (depth > 0.0) in_tissue_speed = std::max(in_tissue_speed, speed);
    }
    yielded = yielded || y;
    resumed = resumed || (yielded && !y);
    const CapsuleDistance cd = Distance({{rcm, task.planned().back().tip_W}, 0.0025}, {{other_rcm, other_tip(t)}, 0.0025});
    min_gap = std::min(min_gap, cd.distance_m);
  }
  EXPECT_TRUE(task.completed()) << ToString(task.state());
  EXPECT_TRUE(yielded);
  EXPECT_TRUE(resumed);
  EXPECT_LT(worst_angle_deg, 2.0);
  // Out of the tissue to the approach height, and at least yield_withdraw_m (the RCM is 12 cm away).
  EXPECT_GE(withdrawal_m, task.params().yield_withdraw_m - 1e-9);
  EXPECT_GT(min_gap, 0.0);
  // In the tissue the withdrawal keeps the contact speed (the DS barrier, which may exceed it, has
  // nothing to do here: the instrument stays 4 mm and more away).
  EXPECT_GT(in_tissue_speed, 0.0);
  EXPECT_LE(in_tissue_speed, task.params().contact_speed_mps + 1e-9);
  bool logged_yield = false, logged_resume = false;
  for (std::size_t i = 0; i < task.fsm().num_logged(); ++i) {
    const std::string r = task.fsm().transition(i).reason.data();
    logged_yield = logged_yield || r.find("yield in") != std::string::npos;
    logged_resume = logged_resume || r.find("resume after") != std::string::npos;
  }
  EXPECT_TRUE(logged_yield);
  EXPECT_TRUE(logged_resume);
  for (std::size_t i = 0; i < task.fsm().num_logged(); ++i) std::printf("  %.2f %s\n", task.fsm().transition(i).t_s, task.fsm().transition(i).reason.data());
  std::printf("[yield] least rod gap to the instrument %.2f mm, withdrawal %.1f mm within %.2f deg of the shaft, at up to %.4f m/s "
              "in the tissue\n", 1e3 * min_gap, 1e3 * withdrawal_m, worst_angle_deg, in_tissue_speed);
}

// An instrument (a pivoting rod) lies across the rod of the approach pose, 2 cm of it beyond:
// the tool cannot get there round it. It is first seen at 0.9 s, already there (it comes out from
// behind the tool or into the view), and at `leave_s` withdraws along its own axis at 4 cm/s by
// 8 cm (never, for leave_s = ∞; no instrument at all for seen_s = ∞). Returns the run's figures.
struct AcrossRun {
  bool completed = false;
  double appro_path_m = 0.0, appro_s = 0.0, least_gap_m = INFINITY;
  int replans = 0;
  std::string final_reason;
};
AcrossRun RunWithAnInstrumentAcrossTheApproach(bool wait, double leave_s, double seen_s = 0.9) {
  auto rig = MakeRig(Vec3(-0.02, 0.015, 0.0), 0.0, {}, std::nullopt,
                     [&](TaskControllerParams* p) { p->wait_for_instruments = wait; });
  TaskController& task = *rig->task;
  const Vec3 rcm(0.03, -0.02, 0.12), other_rcm(-0.0619, -0.0609, 0.0541), across_tip(-0.0015, 0.0254, 0.0225);
  const Vec3 back = (other_rcm - across_tip).normalized();
  const auto other_tip = [&](double t) { return Vec3(across_tip + back * std::clamp(0.04 * (t - leave_s), 0.0, 0.08)); };
  task.StepMaps(0.0);
  task.Start();
  AcrossRun r;
  long version = 2;
  for (int k = 0; k <= 200 * 40 && !task.finished(); ++k) {
    const double t = k * 0.005;
    if (k % 10 == 0) {
      PublishInstrument(rig.get(), t, &version, 3, other_rcm, other_tip, t >= seen_s);
      task.StepMaps(t);
    }
    if (k % 2 == 0) task.StepGlobal(t);
    task.StepLocal(t);
    if (k % 10 == 0) task.StepArm(t);
    const auto& planned = task.planned();
    if (planned.size() >= 2 && planned.back().state == TaskState::kAppro) {
      r.appro_path_m += (planned.back().tip_W - planned[planned.size() - 2].tip_W).norm();
      r.appro_s += 0.005;
    }
    if (!planned.empty() && t >= seen_s) {
      const Capsule tool{{rcm, planned.back().tip_W}, 0.0025}, other{{other_rcm, other_tip(t)}, 0.0025};
      r.least_gap_m = std::min(r.least_gap_m, Distance(tool, other).distance_m);
    }
  }
  r.completed = task.completed();
  for (std::size_t i = 0; i < task.fsm().num_logged(); ++i) {
    const std::string why = task.fsm().transition(i).reason.data();
    r.replans += why.find("re-plan") != std::string::npos;
    r.final_reason = why;
  }
  std::printf("[across] wait %d, seen at %.1f s, leaves at %.1f s: %s, Appro %.1f mm of reference in %.2f s, least rod gap %.2f mm, "
              "%d re-plans; %s\n", wait, seen_s, leave_s, r.completed ? "completed" : ToString(task.state()).data(), 1e3 * r.appro_path_m,
              r.appro_s, 1e3 * r.least_gap_m, r.replans, r.final_reason.c_str());
  return r;
}

// TaskControllerParams::wait_for_instruments: while the plan ahead passes through an instrument
// the tool stops where it is and the plan's clock stands still; once it has left, the approach
// goes on along a fresh plan from there, as long as the undisturbed approach within 10 % (the
// same rig without the instrument), the rod never touching it, and the wait is no stall (no
// re-plan). An instrument that never leaves is waited for TaskFsmParams::max_yield_s; then the
// progress guard ends the task in No-solution naming the instrument, still clear of it.
TEST(TaskController, WaitsForAnInstrumentAcrossThePlanAndThenGoesStraightOn) {
  const AcrossRun alone = RunWithAnInstrumentAcrossTheApproach(true, INFINITY, INFINITY);
  const AcrossRun waits = RunWithAnInstrumentAcrossTheApproach(true, 2.5);
  ASSERT_TRUE(alone.completed);
  EXPECT_TRUE(waits.completed);
  EXPECT_GT(waits.least_gap_m, 0.0);
  EXPECT_EQ(waits.replans, 0);
  EXPECT_LT(waits.appro_path_m, 1.1 * alone.appro_path_m);
  EXPECT_GT(waits.appro_s, alone.appro_s + 1.0);  // it waited
  (void)RunWithAnInstrumentAcrossTheApproach(false, 2.5);  // for the log: the plan without the wait
  const AcrossRun stays = RunWithAnInstrumentAcrossTheApproach(true, INFINITY);
  EXPECT_FALSE(stays.completed);
  EXPECT_GT(stays.least_gap_m, 0.0);
  EXPECT_GE(stays.appro_s, TaskFsmParams{}.max_yield_s);
  EXPECT_NE(stays.final_reason.find("instrument"), std::string::npos) << stays.final_reason;
}

// Brute-force oracle: the surface gap between a rod (RCM-side end, tip, radius) and voxel cubes,
// sampled every 0.1 mm along the rod with exact point-to-box distances (error ≤ 0.05 mm).
double RodGap(const Vec3& a, const Vec3& b, double radius, const std::vector<mapping::VoxelBox>& boxes) {
  double best = INFINITY;
  const int n = static_cast<int>(std::ceil((b - a).norm() / 1e-4));
  for (int k = 0; k <= n; ++k) {
    const Vec3 q = a + (b - a) * (static_cast<double>(k) / n);
    for (const mapping::VoxelBox& v : boxes) {
      const Vec3 d = ((q - v.centre_W).cwiseAbs() - Vec3::Constant(v.size_m / 2)).cwiseMax(0.0);
      best = std::min(best, d.norm());
    }
  }
  return best - radius;
}

// A ridge of tissue under the rod behind the tip: the approach pose backs off along the normal to
// the lowest standoff (1 mm steps) at which the whole rod keeps approach_rod_gap_m (checked against
// the oracle: admissible there, not 1 mm lower); a ridge no standoff clears is No-solution naming it.
TEST(TaskController, TheApproachPoseBacksOffUntilTheRodIsAdmissible) {
  double previous_standoff = 0.0;
  for (const double ridge_top : {0.0, 0.008, 0.013, 0.06}) {
    std::vector<mapping::VoxelBox> ridge;
    for (int i = 8; i < 14; ++i) {
      for (int j = -10; j < -4; ++j) {
        for (int k = 0; k * 1e-3 < ridge_top; ++k) ridge.push_back({Vec3((i + 0.5) * 1e-3, (j + 0.5) * 1e-3, (k + 0.5) * 1e-3), 1e-3});
      }
    }
    auto rig = MakeRig(Vec3(0.0, 0.0, 0.0), 0.0, ridge);
    TaskController& task = *rig->task;
    const TaskControllerParams& p = task.params();
    task.StepMaps(0.0);
    task.Start();
    task.StepGlobal(0.0);
    const Vec3 rcm = rig->arm->rcm_W();
    const auto gap_at = [&](double standoff) {
      const Vec3 approach = p.goal_W + standoff * p.goal_normal_W.normalized();
      const Vec3 from = rcm + (approach - rcm).normalized() * p.rcm_exclusion_m;
      return RodGap(from, approach, p.local.ds.tool_radius_m, ridge);
    };
    if (ridge_top > 0.05) {
      EXPECT_EQ(task.state(), TaskState::kNoSolution);
      const std::string reason = task.fsm().transition(task.fsm().num_logged() - 1).reason.data();
      EXPECT_NE(reason.find("approach pose not admissible up to 30 mm above the goal"), std::string::npos) << reason;
      continue;
    }
    ASSERT_EQ(task.state(), TaskState::kAppro) << ridge_top;
    const double standoff = (task.approach_W() - p.goal_W).norm();
    EXPECT_GE(gap_at(standoff), p.approach_rod_gap_m - 1e-4) << "ridge " << ridge_top;
    if (standoff > p.approach_standoff_m + 1e-9) {
      EXPECT_LT(gap_at(standoff - 0.001), p.approach_rod_gap_m + 1e-4) << "ridge " << ridge_top << ": not the lowest";
    }
    // No ridge: the configured standoff; a higher ridge: a higher pose.
    if (ridge_top == 0.0) {
      EXPECT_NEAR(standoff, p.approach_standoff_m, 1e-12);
    } else {
      EXPECT_GT(standoff, previous_standoff) << "ridge " << ridge_top;
    }
    previous_standoff = standoff;
  }
}

TEST(TaskController, StaleWorldEndsInZEmergencyAndTheToolRetractsAlongItsAxis) {
  auto rig = MakeRig(Vec3(0.0, 0.0, 0.0), 0.0);
  TaskController& task = *rig->task;
  // perception_timeout_s is huge in the rig; a fresh controller with the default timeout:
  TaskControllerParams tp = task.params();
  tp.fsm.perception_timeout_s = 0.5;
  TaskController t2(tp, rig->arm.get(), &rig->world);
  t2.StepMaps(0.0);
  t2.Start();
  Vec3 at_emergency = Vec3::Zero();
  for (int k = 0; k <= 200 * 3; ++k) {
    const double t = k * 0.005;
    if (k % 2 == 0) t2.StepGlobal(t);
    t2.StepLocal(t);
    if (k % 10 == 0) t2.StepArm(t);
    if (t2.state() == TaskState::kZEmergency && at_emergency == Vec3::Zero()) {
      at_emergency = t2.planned().back().tip_W;
      t2.Abort();  // an operator's cancel during the retraction does not stop it
    }
  }
  ASSERT_EQ(t2.state(), TaskState::kZEmergency);
  const Transition& tr = t2.fsm().transition(t2.fsm().num_logged() - 1);
  EXPECT_NEAR(tr.t_s, 0.51, 0.011);  // the world's stamp is 0, the timeout 0.5 s
  // The retraction stays on the line RCM → tip and shortens the rod.
  const Vec3 rcm = rig->arm->rcm_W(), last = t2.planned().back().tip_W;
  EXPECT_LT((last - rcm).cross(at_emergency - rcm).norm() / ((last - rcm).norm() * (at_emergency - rcm).norm()), 1e-9);
  EXPECT_LT((last - rcm).norm(), (at_emergency - rcm).norm() - 0.01);
}

// The arm port between the controller and the simulated PSM, recording every set-point.
class RecordingArm final : public ArmPort {
 public:
  explicit RecordingArm(SimulatedRcmArm* arm) : arm_(arm) {
    sent.reserve(4096);
    measured_before.reserve(4096);
  }
  [[nodiscard]] OperatingState operating_state() const noexcept override { return arm_->operating_state(); }
  [[nodiscard]] bool homed() const noexcept override { return arm_->homed(); }
  bool measured_cp(double t, CartesianState* o) noexcept override { return arm_->measured_cp(t, o); }
  bool measured_js(double t, JointState* o) noexcept override { return arm_->measured_js(t, o); }
  bool setpoint_cp(double t, CartesianState* o) noexcept override { return arm_->setpoint_cp(t, o); }
  bool setpoint_js(double t, JointState* o) noexcept override { return arm_->setpoint_js(t, o); }
  Status servo_cp(double t, const Pose3& goal) noexcept override {
    if (sent.size() < sent.capacity()) {
      CartesianState m;
      arm_->measured_cp(t, &m);
      sent.push_back(goal);
      measured_before.push_back(m.T_W_tip.linear());
    }
    return arm_->servo_cp(t, goal);
  }
  [[nodiscard]] Reachability Reachable(const Vec3& tip) const noexcept override { return arm_->Reachable(tip); }
  [[nodiscard]] Vec3 rcm_W() const noexcept override { return arm_->rcm_W(); }
  std::vector<Pose3> sent;
  std::vector<Mat3> measured_before;  // the arm's orientation when each set-point was sent

 private:
  SimulatedRcmArm* arm_;
};

// Runs the rig's task at the paper's rates for `seconds` through `arm`.
void RunTask(TaskController* task, double seconds) {
  task->StepMaps(0.0);
  task->Start();
  for (int k = 0; k <= static_cast<int>(200 * seconds); ++k) {
    const double t = k * 0.005;
    if (k % 40 == 0) task->StepMaps(t);
    if (k % 2 == 0) task->StepGlobal(t);
    task->StepLocal(t);
    if (k % 10 == 0) task->StepArm(t);
    if (task->finished()) break;
  }
}

// Every set-point of a whole task is a full pose the rod can take: z along RCM → tip (1e-9 rad),
// a proper rotation, the measured roll held (the x axis of each set-point is the measured x axis
// of the arm's last arm-loop sample, 50 ms earlier, projected onto the plane normal to the shaft).
TEST(TaskController, EverySetPointRunsAlongTheShaftWithTheRollHeld) {
  auto rig = MakeRig(Vec3(0.0, 0.0, 0.0), 0.0);
  RecordingArm arm(rig->arm.get());
  TaskController task(rig->task->params(), &arm, &rig->world);
  CartesianState m0;
  ASSERT_TRUE(rig->arm->measured_cp(0.0, &m0));
  RunTask(&task, 14.0);
  EXPECT_TRUE(task.completed()) << ToString(task.state());
  ASSERT_GT(arm.sent.size(), 100u);
  double worst_axis = 0.0, worst_det = 0.0, worst_twist = 0.0;
  Vec3 x_measured = m0.T_W_tip.linear().col(0);  // the controller's last sample before the first
  for (std::size_t k = 0; k < arm.sent.size(); ++k) {
    const Pose3& T = arm.sent[k];
    worst_axis = std::max(worst_axis, ShaftMisalignmentRad(arm.rcm_W(), T));
    worst_det = std::max(worst_det, std::abs(T.linear().determinant() - 1.0));
    const Vec3 z = T.linear().col(2), x = T.linear().col(0);
    const Vec3 x_proj = (x_measured - x_measured.dot(z) * z).normalized();
    worst_twist = std::max(worst_twist, (x - x_proj).norm());
    x_measured = arm.measured_before[k].col(0);  // the controller samples after sending
  }
  EXPECT_LT(worst_axis, 1e-9);
  EXPECT_LT(worst_det, 1e-12);
  EXPECT_LT(worst_twist, 1e-6);
  // A task roll overrides the measured one: every set-point's x axis at that roll from the RCM
  // frame's.
  TaskControllerParams tp = rig->task->params();
  tp.roll_rad = 0.4;
  auto rig2 = MakeRig(Vec3(0.0, 0.0, 0.0), 0.0);
  RecordingArm arm2(rig2->arm.get());
  TaskController rolled(tp, &arm2, &rig2->world);
  RunTask(&rolled, 2.0);
  ASSERT_FALSE(arm2.sent.empty());
  for (const Pose3& T : arm2.sent) {
    const Mat3 R = ShaftOrientationWithRoll(arm2.rcm_W(), T.translation(), 0.4);
    EXPECT_LT((T.linear() - R).cwiseAbs().maxCoeff(), 1e-12);
  }
}

// An arm the console has not enabled, or not homed, refuses the task with the reason and is sent
// nothing; a faulted one too.
TEST(TaskController, ArmNotEnabledOrNotHomedRefusesTheTaskAndIsSentNothing) {
  struct Case {
    OperatingState state;
    bool homed;
    const char* reason;
  };
  for (const Case& c : {Case{OperatingState::kDisabled, true, "DISABLED"}, Case{OperatingState::kEnabled, false, "not homed"},
                        Case{OperatingState::kFault, true, "FAULT"}}) {
    auto rig = MakeRig(Vec3(0.0, 0.0, 0.0), 0.0);
    rig->arm->SetOperatingState(c.state, c.homed);
    RecordingArm arm(rig->arm.get());
    TaskController task(rig->task->params(), &arm, &rig->world);
    RunTask(&task, 1.0);
    EXPECT_EQ(task.state(), TaskState::kNoSolution) << c.reason;
    ASSERT_GE(task.fsm().num_logged(), 1u);
    const std::string why = task.fsm().transition(task.fsm().num_logged() - 1).reason.data();
    EXPECT_NE(why.find("arm not ready"), std::string::npos) << why;
    EXPECT_NE(why.find(c.reason), std::string::npos) << why;
    EXPECT_TRUE(arm.sent.empty()) << c.reason << ": " << arm.sent.size() << " set-points sent";
  }
}

// The approach speed limit is a braking curve: the contact speed within near_tissue_m / 2, and
// beyond it v² − v_c² = 2 a (gap − near_tissue_m / 2), so that braking along the gap at exactly
// approach_decel_mps2 stays on it (checked over a fine grid of gaps against that identity and
// against the bounds), the free speed from the analytic gap on, and with no tissue in reach.
TEST(TaskController, TheApproachSpeedLimitIsABrakingCurve) {
  TaskControllerParams p;
  p.free_speed_mps = 0.2;
  const double h = 0.5 * p.near_tissue_m, a = p.approach_decel_mps2, vc = p.contact_speed_mps;
  const double g_free = h + (p.free_speed_mps * p.free_speed_mps - vc * vc) / (2 * a);
  EXPECT_EQ(ApproachSpeedLimit(0.0, p), vc);
  EXPECT_EQ(ApproachSpeedLimit(h, p), vc);
  EXPECT_EQ(ApproachSpeedLimit(INFINITY, p), p.free_speed_mps);
  EXPECT_NEAR(ApproachSpeedLimit(g_free, p), p.free_speed_mps, 1e-12);
  double prev = 0.0;
  for (double g = -0.01; g <= 0.1; g += 1e-4) {
    const double v = ApproachSpeedLimit(g, p);
    EXPECT_GE(v, prev - 1e-15) << g;  // never faster closer to the tissue
    EXPECT_GE(v, vc);
    EXPECT_LE(v, p.free_speed_mps);
    if (g > h && g < g_free) {
      EXPECT_NEAR(v * v - vc * vc, 2 * a * (g - h), 1e-12) << g;
    }
    prev = v;
  }
}

}  // namespace
}  // namespace trocar::control
