// The planner threads of the task on a hand-made world (a floor of voxels, an instrument crossing
// above it) with the simulated PSM: the phases run in order, the tool never enters the floor, and
// the 100 Hz, 200 Hz and arm threads allocate nothing after warm-up.
#include <gtest/gtest.h>

#include <memory>

#include "alloc_counter.hpp"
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
std::unique_ptr<Rig> MakeRig(const Vec3& goal, double stamp) {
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
  rig->task = std::make_unique<TaskController>(tp, rig->arm.get(), &rig->world);
  return rig;
}

TEST(TaskController, RunsTheTaskWithoutAllocatingInTheControlThreads) {
  auto rig = MakeRig(Vec3(0.0, 0.0, 0.0), 0.0);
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
    if (t2.state() == TaskState::kZEmergency && at_emergency == Vec3::Zero()) at_emergency = t2.planned().back().tip_W;
  }
  ASSERT_EQ(t2.state(), TaskState::kZEmergency);
  const Transition& tr = t2.fsm().transition(t2.fsm().num_logged() - 1);
  EXPECT_NEAR(tr.t_s, 0.51, 0.011);  // the world's stamp is 0, the timeout 0.5 s
  // The retraction stays on the line RCM → tip and shortens the rod.
  const Vec3 rcm = rig->arm->rcm_W(), last = t2.planned().back().tip_W;
  EXPECT_LT((last - rcm).cross(at_emergency - rcm).norm() / ((last - rcm).norm() * (at_emergency - rcm).norm()), 1e-9);
  EXPECT_LT((last - rcm).norm(), (at_emergency - rcm).norm() - 0.01);
}

}  // namespace
}  // namespace trocar::control
