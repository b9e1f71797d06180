// The task FSM's guards (paper §IV-B, Fig. 4), one by one, on hand-made inputs.
#include <gtest/gtest.h>

#include <cstring>
#include <string>

#include "trocar/control/task_fsm.hpp"

namespace trocar::control {
namespace {

FsmInputs Fresh(double t) {
  FsmInputs in;
  in.t_s = t;
  in.start = true;
  in.map_age_s = 0.05;
  in.push_depth_m = 0.008;
  return in;
}

std::string LastReason(const TaskFsm& f) { return f.transition(f.num_logged() - 1).reason.data(); }

TEST(TaskFsm, RunsThePhasesInOrderWhenEveryMotionCompletes) {
  TaskFsm f({.hold_s = 2.0});
  FsmInputs in = Fresh(0.0);
  in.start = false;
  EXPECT_FALSE(f.Evaluate(in));
  EXPECT_EQ(f.state(), TaskState::kIdle);
  in.start = true;
  EXPECT_TRUE(f.Evaluate(in));
  EXPECT_EQ(f.state(), TaskState::kAppro);
  in.t_s = 1.0;
  EXPECT_FALSE(f.Evaluate(in));  // motion not done
  in.motion_done = true;
  EXPECT_TRUE(f.Evaluate(in));
  EXPECT_EQ(f.state(), TaskState::kPush);
  in.contact_depth_m = 0.008;
  EXPECT_TRUE(f.Evaluate(in));
  EXPECT_EQ(f.state(), TaskState::kHold);
  in.t_s = 2.9;
  EXPECT_FALSE(f.Evaluate(in));  // 1.9 s of 2 s
  in.t_s = 3.0;
  EXPECT_TRUE(f.Evaluate(in));
  EXPECT_EQ(f.state(), TaskState::kRelease);
  in.contact_depth_m = -0.01;
  EXPECT_TRUE(f.Evaluate(in));
  EXPECT_EQ(f.state(), TaskState::kDepart);
  EXPECT_FALSE(f.completed());
  EXPECT_FALSE(f.Evaluate(in));
  EXPECT_TRUE(f.completed());
  EXPECT_EQ(f.state(), TaskState::kDepart);
  EXPECT_EQ(f.num_transitions(), 5u);
  for (std::size_t i = 0; i < f.num_logged(); ++i) EXPECT_GT(std::strlen(f.transition(i).reason.data()), 5u);
  const std::uint32_t want = (1u << 0) | (1u << 1) | (1u << 2) | (1u << 3) | (1u << 4) | (1u << 5);
  EXPECT_EQ(f.visited(), want);
}

TEST(TaskFsm, UnreachableGoalIsNoSolutionWithTheReason) {
  TaskFsm f;
  FsmInputs in = Fresh(0.0);
  in.goals.ok = false;
  std::snprintf(in.goals.reason.data(), in.goals.reason.size(), "push point: needs insertion = 0.31 m");
  EXPECT_TRUE(f.Evaluate(in));
  EXPECT_EQ(f.state(), TaskState::kNoSolution);
  EXPECT_NE(LastReason(f).find("insertion = 0.31"), std::string::npos) << LastReason(f);
  in.goals.ok = true;  // terminal: waits for the operator
  EXPECT_FALSE(f.Evaluate(in));
  EXPECT_EQ(f.state(), TaskState::kNoSolution);
}

// A started task leaves Idle only on a fresh map; no map for start_wait_s: No-solution saying so.
TEST(TaskFsm, TheTaskWaitsInIdleForAFreshMapThenGivesUpWithTheReason) {
  TaskFsm f;
  FsmInputs in = Fresh(0.0);
  in.map_age_s = INFINITY;  // no map yet
  for (double t = 0.0; t < 9.99; t += 0.01) {
    in.t_s = 0.5 + t;
    ASSERT_FALSE(f.Evaluate(in)) << t;
    ASSERT_EQ(f.state(), TaskState::kIdle);
  }
  TaskFsm g;
  FsmInputs late = Fresh(0.5);
  late.map_age_s = INFINITY;
  EXPECT_FALSE(g.Evaluate(late));
  late.t_s = 3.0;
  late.map_age_s = 0.05;  // the first map arrives: the task starts
  EXPECT_TRUE(g.Evaluate(late));
  EXPECT_EQ(g.state(), TaskState::kAppro);
  in.t_s = 10.51;
  EXPECT_TRUE(f.Evaluate(in));
  EXPECT_EQ(f.state(), TaskState::kNoSolution);
  EXPECT_NE(LastReason(f).find("no perception: no fresh map 10.0 s after the start"), std::string::npos) << LastReason(f);
}

// The truth's contact accounting: the retraction from a contact phase (a safety state) counts as
// contact until the tool has cleared the tissue; afterwards, and in any other phase, a negative
// gap is a penetration outside contact.
TEST(ContactEpisode, TheRetractionFromContactIsContactUntilTheToolClearsTheTissue) {
  ContactEpisode e;
  EXPECT_FALSE(e.Update(TaskState::kAppro, 0.004));
  EXPECT_FALSE(e.Update(TaskState::kAppro, -0.001));  // a real penetration in Appro
  EXPECT_TRUE(e.Update(TaskState::kPush, -0.002));
  EXPECT_TRUE(e.Update(TaskState::kZEmergency, -0.0018));  // retracting out of the push
  EXPECT_TRUE(e.Update(TaskState::kZEmergency, 0.0));
  EXPECT_FALSE(e.Update(TaskState::kZEmergency, 0.0005));  // cleared
  EXPECT_FALSE(e.Update(TaskState::kZEmergency, -0.001));  // touching again: outside contact
  ContactEpisode d;
  EXPECT_TRUE(d.Update(TaskState::kRelease, -0.001));
  EXPECT_FALSE(d.Update(TaskState::kDepart, -0.001));  // Depart is no contact phase
  ContactEpisode n;
  EXPECT_FALSE(n.Update(TaskState::kNoSolution, -0.001));  // never in contact: a penetration
}

TEST(TaskFsm, StalePerceptionIsZEmergencyInEveryMovingState) {
  for (int phases = 0; phases < 5; ++phases) {
    TaskFsm f({.perception_timeout_s = 0.5});
    FsmInputs in = Fresh(0.0);
    ASSERT_TRUE(f.Evaluate(in));
    in.motion_done = true;
    in.contact_depth_m = 0.008;
    for (int k = 0; k < phases; ++k) {
      in.t_s += 3.0;  // past the hold time too
      ASSERT_TRUE(f.Evaluate(in));
    }
    const TaskState before = f.state();
    in.motion_done = false;
    in.map_age_s = 0.5;  // at the timeout: still fresh
    EXPECT_FALSE(f.Evaluate(in)) << ToString(before);
    in.map_age_s = 0.51;
    EXPECT_TRUE(f.Evaluate(in));
    EXPECT_EQ(f.state(), TaskState::kZEmergency) << "from " << ToString(before);
    EXPECT_NE(LastReason(f).find("stale perception"), std::string::npos);
  }
  TaskFsm idle;  // Idle does not move: no map is needed yet
  FsmInputs in = Fresh(0.0);
  in.start = false;
  in.map_age_s = INFINITY;
  EXPECT_FALSE(idle.Evaluate(in));
  EXPECT_EQ(idle.state(), TaskState::kIdle);
}

TEST(TaskFsm, LocalEmergencyMustPersistAndGlobalNoSolutionMustPersist) {
  TaskFsm f({.no_solution_persist_s = 1.0, .ds_emergency_persist_s = 0.25});
  FsmInputs in = Fresh(0.0);
  ASSERT_TRUE(f.Evaluate(in));
  in.ds_status = Status::kEmergency;
  in.t_s = 0.1;
  EXPECT_FALSE(f.Evaluate(in));
  in.t_s = 0.2;
  in.ds_status = Status::kOk;  // resolved by the DS layer: the clock restarts
  EXPECT_FALSE(f.Evaluate(in));
  in.ds_status = Status::kEmergency;
  in.t_s = 0.3;
  EXPECT_FALSE(f.Evaluate(in));
  in.t_s = 0.54;
  EXPECT_FALSE(f.Evaluate(in));
  in.t_s = 0.56;
  EXPECT_TRUE(f.Evaluate(in));
  EXPECT_EQ(f.state(), TaskState::kZEmergency);

  TaskFsm g({.no_solution_persist_s = 1.0});
  in = Fresh(0.0);
  ASSERT_TRUE(g.Evaluate(in));
  in.dtr_status = Status::kNoSolution;
  in.dtr_blocked_cp = 4;
  in.t_s = 0.5;
  EXPECT_FALSE(g.Evaluate(in));
  in.t_s = 1.49;
  EXPECT_FALSE(g.Evaluate(in));
  in.t_s = 1.5;
  EXPECT_TRUE(g.Evaluate(in));
  EXPECT_EQ(g.state(), TaskState::kNoSolution);
  EXPECT_NE(LastReason(g).find("control point 4"), std::string::npos) << LastReason(g);
}

TEST(TaskFsm, OverPushAndArmFaultAreZEmergency) {
  TaskFsm f({.over_push_m = 0.003});
  FsmInputs in = Fresh(0.0);
  ASSERT_TRUE(f.Evaluate(in));
  in.motion_done = true;
  ASSERT_TRUE(f.Evaluate(in));  // Push
  in.motion_done = false;
  in.contact_depth_m = 0.0109;
  EXPECT_FALSE(f.Evaluate(in));
  in.contact_depth_m = 0.0111;
  EXPECT_TRUE(f.Evaluate(in));
  EXPECT_EQ(f.state(), TaskState::kZEmergency);
  EXPECT_NE(LastReason(f).find("over-push"), std::string::npos);

  TaskFsm g;
  in = Fresh(0.0);
  ASSERT_TRUE(g.Evaluate(in));
  in.arm_fault = true;
  EXPECT_TRUE(g.Evaluate(in));
  EXPECT_EQ(g.state(), TaskState::kZEmergency);
}

TEST(TaskFsm, InvalidParametersAreRejected) {
  EXPECT_THROW(TaskFsm({.perception_timeout_s = 0.0}), Error);
  EXPECT_THROW(TaskFsm({.hold_s = -1.0}), Error);
}

}  // namespace
}  // namespace trocar::control
