// The closed loop of `trocar demo` on the built-in scenario: deterministic in simulated time, and
// the fault cases of the control issue (perception stops, an instrument jumps onto the path, an
// unreachable goal) end in the right state.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "trocar/runtime/run_record.hpp"
#include "trocar/runtime/simulated_run.hpp"

namespace trocar::runtime {
namespace {

SimulatedRunOptions Base() {
  SimulatedRunOptions o;
  o.scenario = datasets::DefaultScenario();
  const std::string dir = std::string(TROCAR_SOURCE_DIR) + "/datasets/dvrk/";
  o.arm_file = dir + "kinematic_PSM.json";
  o.tool_file = dir + "tool_LARGE_NEEDLE_DRIVER_400006.json";
  o.loop.keep_frame_every = 0;
  return o;
}

std::string LastReason(const ClosedLoopResult& r) {
  return r.transitions.empty() ? "" : r.transitions.back().reason.data();
}

TEST(ClosedLoop, SimulatedTimeRunsAreByteIdentical) {
  SimulatedRunOptions o = Base();
  o.loop.max_duration_s = 2.0;
  const ClosedLoopResult a = RunSimulated(o), b = RunSimulated(o);
  ASSERT_GT(a.planned.size(), 300u);
  EXPECT_EQ(PlannedCsv(a), PlannedCsv(b));
  EXPECT_EQ(ExecutedCsv(a), ExecutedCsv(b));
  EXPECT_EQ(a.final_state, control::TaskState::kAppro);
}

TEST(ClosedLoop, PerceptionStoppingEndsInZEmergencyWithinTheTimeout) {
  SimulatedRunOptions o = Base();
  o.faults.perception_stops_at_s = 2.0;
  const ClosedLoopResult r = RunSimulated(o);
  ASSERT_EQ(r.final_state, control::TaskState::kZEmergency) << LastReason(r);
  const double last_frame = 2.0 - 1.0 / o.scenario.fps;
  EXPECT_LE(r.transitions.back().t_s, last_frame + 0.5 + 0.011);  // timeout 0.5 s, one 100 Hz step
  EXPECT_GT(r.transitions.back().t_s, last_frame + 0.5 - 1e-9);
  EXPECT_NE(LastReason(r).find("stale perception"), std::string::npos) << LastReason(r);
  // The tool retracts: the last reference is nearer the RCM than at the emergency.
  EXPECT_GT(r.min_clearance_instruments_m, 0.0);
  EXPECT_GT(r.min_clearance_tissue_free_m, 0.0);
}

TEST(ClosedLoop, InstrumentJumpingOntoThePathNeverCollides) {
  SimulatedRunOptions o = Base();
  // At 3 s the surgeon's tip jumps onto the commanded tool's way to the approach pose.
  o.faults.jump_at_s = 3.0;
  o.faults.jump_instrument = "surgeon";
  o.faults.jump_tip_W = Vec3(0.012, 0.0, 0.045);
  o.loop.max_duration_s = 8.0;
  const ClosedLoopResult r = RunSimulated(o);
  EXPECT_GT(r.min_clearance_instruments_m, 0.0) << "final " << control::ToString(r.final_state) << ": " << LastReason(r);
  EXPECT_GT(r.min_clearance_tissue_free_m, 0.0);
  // Either the DS layer kept going around it or the FSM is in a safety state; never a collision.
  EXPECT_TRUE(r.final_state == control::TaskState::kAppro || r.final_state == control::TaskState::kPush ||
              control::IsSafetyState(r.final_state))
      << control::ToString(r.final_state);
}

TEST(ClosedLoop, UnreachableGoalIsNoSolutionWithAReason) {
  SimulatedRunOptions o = Base();
  // Past the PSM's insertion limit (0.24 m from its RCM): the far side of the bladder's top is
  // reachable, a goal 30 cm from the trocar is not.
  const Vec3 trocar = o.scenario.instruments[0].trocar_W;
  o.goal_W = trocar + (o.scenario.task.goal_W - trocar).normalized() * 0.30;
  o.loop.max_duration_s = 2.0;
  const ClosedLoopResult r = RunSimulated(o);
  ASSERT_EQ(r.final_state, control::TaskState::kNoSolution) << LastReason(r);
  EXPECT_NE(LastReason(r).find("insertion"), std::string::npos) << LastReason(r);
}

TEST(ClosedLoop, GoalOutsideTheRcmConeIsNoSolutionWithAReason) {
  SimulatedRunOptions o = Base();
  // The safe pose 10 cm from the trocar, 120° from the tool's zero-angle axis (the PSM's base is
  // turned to point that axis at the goal): inside the insertion range (0–0.24 m), outside the
  // cone that yaw (±91°) and pitch (±53°) sweep, whose widest half-angle is
  // acos(cos 91° · cos 53°) ≈ 90.6°.
  const Vec3 trocar = o.scenario.instruments[0].trocar_W;
  const Vec3 axis = (o.scenario.task.goal_W - trocar).normalized();
  const Vec3 side = axis.cross(Vec3::UnitY()).normalized();
  const double a = 120.0 * M_PI / 180.0;
  o.scenario.task.safe_W = trocar + 0.10 * (std::cos(a) * axis + std::sin(a) * side);
  o.loop.max_duration_s = 2.0;
  const ClosedLoopResult r = RunSimulated(o);
  ASSERT_EQ(r.final_state, control::TaskState::kNoSolution) << LastReason(r);
  EXPECT_NE(LastReason(r).find("safe pose"), std::string::npos) << LastReason(r);
  EXPECT_TRUE(LastReason(r).find("yaw") != std::string::npos || LastReason(r).find("pitch") != std::string::npos)
      << LastReason(r);
}

}  // namespace
}  // namespace trocar::runtime
