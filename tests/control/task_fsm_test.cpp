// The task FSM's guards (paper §IV-B, Fig. 4), one by one, on hand-made inputs.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <random>
#include <string>

#include "trocar/common/status.hpp"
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
  EXPECT_THROW(TaskFsm({.perception_timeout_s = 0.0}), ConfigError);
  EXPECT_THROW(TaskFsm({.hold_s = -1.0}), ConfigError);
  EXPECT_THROW(TaskFsm({.stall_s = 0.0}), ConfigError);
  EXPECT_THROW(TaskFsm({.progress_m = -1e-3}), ConfigError);
}

// ---- The progress guard (TaskFsmParams::stall_s, progress_m), at the FSM's 100 Hz.

// An FSM in Appro at t = 0.
TaskFsm InAppro() {
  TaskFsm f;
  FsmInputs in = Fresh(0.0);
  EXPECT_TRUE(f.Evaluate(in));
  EXPECT_EQ(f.state(), TaskState::kAppro);
  return f;
}

// Feeds distances d(t) at 100 Hz over [t0, t1); returns the time of the first transition or NaN.
template <typename D>
double Feed(TaskFsm& f, double t0, double t1, D distance, FsmInputs in = Fresh(0.0)) {
  for (int k = 0; t0 + 0.01 * k < t1; ++k) {
    in.t_s = t0 + 0.01 * k;
    in.goal_distance_m = distance(in.t_s);
    if (f.Evaluate(in)) return in.t_s;
  }
  return NAN;
}

TEST(ProgressGuard, AStalledPhaseIsReplannedOnceThenEndsInNoSolutionNamingTheBlocker) {
  TaskFsm f = InAppro();
  FsmInputs in = Fresh(0.0);
  in.ds_gap_m = 0.0001;
  in.ds_obstacle_is_tissue = true;
  const auto hover = [](double t) { return 0.004 + 0.0002 * std::sin(7.0 * t); };  // ±0.2 mm, never closer
  const double replan = Feed(f, 0.0, 10.0, hover, in);
  EXPECT_NEAR(replan, 3.0, 0.011);
  EXPECT_EQ(f.state(), TaskState::kAppro);  // the same phase, planned afresh
  EXPECT_EQ(f.transition(f.num_logged() - 1).from, TaskState::kAppro);
  EXPECT_NE(LastReason(f).find("re-plan Appro: no progress for 3.0 s"), std::string::npos) << LastReason(f);
  const double gave_up = Feed(f, replan + 0.01, 20.0, hover, in);
  EXPECT_NEAR(gave_up - replan, 3.0, 0.021);
  EXPECT_EQ(f.state(), TaskState::kNoSolution);
  // (The closest approach counts afresh from the re-plan: 0.004 m ± 0.2 mm.)
  EXPECT_NE(LastReason(f).find("no solution in Appro: no progress for 3.0 s, 0.004"), std::string::npos) << LastReason(f);
  EXPECT_NE(LastReason(f).find("m from its goal; nearest obstacle tissue, 0.0001 m from its safety margin"),
            std::string::npos)
      << LastReason(f);
}

// Appro held by the tissue's margin (TaskFsmParams::appro_tissue_accept_m, appro_tissue_above_m):
// a stall with tissue as the blocker at its margin starts Push when the tool came within 2 mm of
// the pose, or sits on the approach axis (within 2 mm of it, at most 10 mm above the pose); the
// same stall with an instrument as the blocker (which stops the clock, then re-plans), farther
// than 2 mm and off the axis (2.5 mm off it, 11 mm above or 2.5 mm below the pose), or the tissue
// 2 mm off its margin, is a re-plan. Distances are all above stall_reach_m (1 mm), which has its
// own test.
TEST(ProgressGuard, AnApproachHeldOffByTheTissueNearItsPoseOrOnItsAxisStartsThePush) {
  const TaskFsmParams p;
  struct Case {
    double distance_m, lateral_m, height_m;
    bool tissue;
    double gap_m;
    TaskState expected;
    double at_s;
    const char* reason;
  };
  const Case cases[] = {{0.0012, 0.0006, 0.001, true, 0.0001, TaskState::kPush, p.stall_s, "reached within 0.0012 m:"},
                        {0.0019, 0.003, -0.003, true, 0.0009, TaskState::kPush, p.stall_s, "reached within 0.0019 m:"},
                        {0.0049, 0.0019, 0.0045, true, 0.0009, TaskState::kPush, p.stall_s, "of its axis, 0.0045 m above it"},
                        {0.0099, 0.0001, 0.0099, true, 0.0005, TaskState::kPush, p.stall_s, "of its axis, 0.0099 m above it"},
                        {0.0021, 0.0001, -0.0019, true, 0.0005, TaskState::kPush, p.stall_s, "of its axis, -0.0019 m above it"},
                        {0.0012, 0.0006, 0.001, false, 0.0001, TaskState::kAppro, p.stall_s + p.max_yield_s, ""},
                        {0.0027, 0.0025, 0.001, true, 0.0001, TaskState::kAppro, p.stall_s, ""},
                        {0.011, 0.0001, 0.011, true, 0.0001, TaskState::kAppro, p.stall_s, ""},
                        {0.0025, 0.0001, -0.0025, true, 0.0001, TaskState::kAppro, p.stall_s, ""},
                        {0.0012, 0.0006, 0.001, true, 0.002, TaskState::kAppro, p.stall_s, ""}};
  for (const Case& c : cases) {
    TaskFsm f = InAppro();
    FsmInputs in = Fresh(0.0);
    in.ds_gap_m = c.gap_m;
    in.ds_obstacle_is_tissue = c.tissue;
    in.approach_lateral_m = c.lateral_m;
    in.approach_height_m = c.height_m;
    const double at = Feed(f, 0.0, 20.0, [&](double) { return c.distance_m; }, in);
    SCOPED_TRACE(testing::Message() << "distance " << c.distance_m << " lateral " << c.lateral_m << " height " << c.height_m
                                    << " tissue " << c.tissue << " gap " << c.gap_m);
    EXPECT_NEAR(at, c.at_s, 0.021);
    EXPECT_EQ(f.state(), c.expected) << LastReason(f);
    if (c.expected == TaskState::kPush) {
      EXPECT_NE(LastReason(f).find(c.reason), std::string::npos) << LastReason(f);
    } else {
      EXPECT_NE(LastReason(f).find("re-plan Appro"), std::string::npos) << LastReason(f);
    }
  }
}

// A phase that hovers within stall_reach_m (1 mm) of its goal without settling has reached it, in
// every motion phase (Appro → Push, Push → Hold, Release → Depart, Depart completed), whatever the
// blocker; 1.2 mm away it is re-planned.
TEST(ProgressGuard, AHoverWithinAMillimetreOfTheGoalReachesIt) {
  const TaskFsmParams p;
  const TaskState next[] = {TaskState::kPush, TaskState::kHold, TaskState::kIdle, TaskState::kDepart, TaskState::kDepart};
  for (const double d : {0.0004, 0.0009, 0.0012}) {
    for (const TaskState phase : {TaskState::kAppro, TaskState::kPush, TaskState::kRelease, TaskState::kDepart}) {
      TaskFsm f = InAppro();
      FsmInputs in = Fresh(0.01);
      in.motion_done = true;
      while (f.state() != phase) {
        in.contact_depth_m = f.state() == TaskState::kPush ? 0.008 : 0.0;
        in.t_s += f.state() == TaskState::kHold ? p.hold_s + 0.01 : 0.01;
        ASSERT_TRUE(f.Evaluate(in)) << ToString(f.state());
      }
      in.motion_done = false;
      in.contact_depth_m = 0.0;
      in.ds_obstacle_is_tissue = true;
      in.ds_gap_m = 0.003;
      const double t0 = in.t_s + 0.01;
      const double at = Feed(f, t0, t0 + 10.0, [&](double t) { return d + 0.0001 * std::sin(9.0 * t); }, in);
      SCOPED_TRACE(testing::Message() << ToString(phase) << " at " << d << " m");
      if (d > p.stall_reach_m) {
        EXPECT_NEAR(at - t0, p.stall_s, 0.021);
        EXPECT_EQ(f.state(), phase);
        EXPECT_NE(LastReason(f).find("re-plan"), std::string::npos) << LastReason(f);
      } else if (phase == TaskState::kDepart) {
        EXPECT_TRUE(std::isnan(at));  // no transition: the task is completed
        EXPECT_TRUE(f.completed());
      } else {
        EXPECT_NEAR(at - t0, p.stall_s, 0.021);
        EXPECT_EQ(f.state(), next[static_cast<int>(phase) - static_cast<int>(TaskState::kAppro)]);
        EXPECT_NE(LastReason(f).find("m of its goal for 3.0 s"), std::string::npos) << LastReason(f);
      }
    }
  }
}

// An instrument holding the tool stops the progress clock (a surgeon's instrument lingering beside
// the approach pose), for at most max_yield_s per phase, and so does the global plan waiting for
// one across it (FsmInputs::plan_waits_for_instrument); tissue at the same gap does not, nor an
// instrument farther than resume_gap_m from its margin.
TEST(ProgressGuard, WaitingForAnInstrumentIsNoStallForAtMostMaxYield) {
  const TaskFsmParams p;
  struct Case {
    bool tissue;
    double gap_m;
    double replan_at_s;
    bool plan_waits = false;  // the global plan waits for an instrument across it, whatever the DS sees
  };
  for (const Case c : {Case{false, 0.002, p.stall_s + p.max_yield_s}, Case{false, p.resume_gap_m - 1e-4, p.stall_s + p.max_yield_s},
                       Case{true, 0.002, p.stall_s}, Case{false, p.resume_gap_m + 1e-4, p.stall_s},
                       Case{true, INFINITY, p.stall_s + p.max_yield_s, true}}) {
    TaskFsm f = InAppro();
    FsmInputs in = Fresh(0.0);
    in.ds_obstacle_is_tissue = c.tissue;
    in.ds_gap_m = c.gap_m;
    in.plan_waits_for_instrument = c.plan_waits;
    const double at = Feed(f, 0.0, 30.0, [](double) { return 0.006; }, in);
    SCOPED_TRACE(testing::Message() << "tissue " << c.tissue << " gap " << c.gap_m);
    EXPECT_NEAR(at, c.replan_at_s, 0.021);
    EXPECT_EQ(f.state(), TaskState::kAppro);
    EXPECT_NE(LastReason(f).find("re-plan Appro"), std::string::npos) << LastReason(f);
  }
  // The instrument passes after 5 s: the clock runs from then, the phase is re-planned 3 s later.
  TaskFsm f = InAppro();
  FsmInputs in = Fresh(0.0);
  for (int k = 0; k < 2000; ++k) {
    in.t_s = 0.01 * k;
    in.goal_distance_m = 0.006;
    in.ds_obstacle_is_tissue = false;
    in.ds_gap_m = in.t_s < 5.0 ? 0.001 : INFINITY;
    if (f.Evaluate(in)) break;
  }
  EXPECT_NEAR(in.t_s, 5.0 + p.stall_s, 0.021);
}

TEST(ProgressGuard, ASlowButSteadyApproachIsNotStalled) {
  // 0.2 mm/s (0.6 mm per 3 s, above progress_m = 0.5 mm): slow, but getting there.
  TaskFsm f = InAppro();
  EXPECT_TRUE(std::isnan(Feed(f, 0.0, 30.0, [](double t) { return 0.01 - 0.0002 * t; })));
  EXPECT_EQ(f.state(), TaskState::kAppro);
  EXPECT_EQ(f.num_transitions(), 1u);
}

TEST(ProgressGuard, AReplanThatHelpsLetsThePhaseGoOnAndASecondStallEndsIt) {
  TaskFsm f = InAppro();
  const double replan = Feed(f, 0.0, 10.0, [](double) { return 0.005; });
  ASSERT_EQ(f.state(), TaskState::kAppro);
  // The re-plan gets it moving: 6 s of progress, no transition ...
  EXPECT_TRUE(std::isnan(Feed(f, replan + 0.01, replan + 6.0, [&](double t) { return 0.005 - 0.0005 * (t - replan); })));
  // ... then it stalls again: it was re-planned once in this phase already, so No-solution, stall_s
  // after its last progress_m of progress (0.5 mm at 0.5 mm/s: within the last second before t1).
  const double t1 = replan + 6.0;
  const double gave_up = Feed(f, t1, t1 + 10.0, [](double) { return 0.002; });
  EXPECT_GE(gave_up - t1, 2.0 - 0.011);
  EXPECT_LE(gave_up - t1, 3.0 + 0.011);
  EXPECT_EQ(f.state(), TaskState::kNoSolution);
}

TEST(ProgressGuard, EachMotionPhaseHasItsOwnRePlanAndUnknownDistanceIsNoStall) {
  TaskFsm f = InAppro();
  (void)Feed(f, 0.0, 10.0, [](double) { return 0.005; });  // Appro's re-plan used
  FsmInputs in = Fresh(4.0);
  in.motion_done = true;
  EXPECT_TRUE(f.Evaluate(in));
  ASSERT_EQ(f.state(), TaskState::kPush);
  const double replan = Feed(f, 4.01, 20.0, [](double) { return 0.003; });  // Push: a re-plan first, not No-solution
  EXPECT_EQ(f.state(), TaskState::kPush);
  EXPECT_NE(LastReason(f).find("re-plan Push"), std::string::npos) << LastReason(f);
  // No measured distance (INFINITY: no arm measurement) is not a stall.
  EXPECT_TRUE(std::isnan(Feed(f, replan + 0.01, replan + 20.0, [](double) { return INFINITY; })));
}

// Property (seeded, 200 cases): a tip whose distance falls at least 1.2 progress_m per stall_s, with a
// wobble below 0.3 progress_m on it, is never stopped; once it stalls it is re-planned within
// stall_s (the wobble can make one last new closest approach within its period, 2π/13 s < 0.5 s).
TEST(ProgressGuard, PropertyMovingNeverTripsAndStalledAlwaysDoes) {
  std::mt19937 rng(19);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const TaskFsmParams p;
  for (int c = 0; c < 200; ++c) {
    TaskFsm f = InAppro();
    const double rate = (1.2 + 5.0 * u(rng)) * p.progress_m / p.stall_s;  // m/s
    const double d0_above = 0.002 + 0.05 * u(rng);  // where it stalls, above stall_reach_m
    const double wobble = 0.3 * p.progress_m * u(rng);  // noise below progress_m
    const double stall_at = 1.0 + 5.0 * u(rng);
    const double d0 = p.stall_reach_m + d0_above + rate * stall_at;
    const double phase = 10.0 * u(rng);
    const auto d = [&](double t) {
      const double moving = d0 - rate * std::min(t, stall_at);
      return moving + wobble * std::sin(13.0 * t + phase);
    };
    const double tripped = Feed(f, 0.0, stall_at + 2.0 * p.stall_s, d);
    ASSERT_FALSE(std::isnan(tripped)) << "case " << c;
    EXPECT_GT(tripped, stall_at) << "case " << c << ": stopped while moving at " << rate << " m/s";
    EXPECT_LE(tripped, stall_at + 0.5 + p.stall_s + 0.011) << "case " << c;
    EXPECT_EQ(f.state(), TaskState::kAppro) << "case " << c;  // the first trip re-plans
  }
}

}  // namespace
}  // namespace trocar::control

namespace trocar::control {
namespace {

// Drives a fresh FSM to `target` (Push, Hold or Release) with every motion done, at t = 1 s.
void DriveTo(TaskFsm* f, TaskState target) {
  FsmInputs in = Fresh(0.0);
  ASSERT_TRUE(f->Evaluate(in));  // Appro
  in.t_s = 0.5;
  in.motion_done = true;
  while (f->state() != target) {
    in.contact_depth_m = f->state() == TaskState::kPush ? 0.008 : 0.0;
    in.t_s += f->state() == TaskState::kHold ? f->params().hold_s : 0.01;
    ASSERT_TRUE(f->Evaluate(in)) << ToString(f->state());
  }
}

// Yield in contact: an instrument within 4 mm of its margin withdraws the task (a logged
// self-transition); between 4 and 8 mm it stays withdrawn, whatever the motion says; clear of
// 8 mm for 0.5 s it resumes (Push from Push and Hold); Release departs as soon as the
// withdrawal is done, whatever the instrument. Tissue as the
// critical obstacle never yields; a yield of 10 s, or a fourth yield, is No-solution naming the
// instrument; with yield_gap_m = 0 nothing yields.
// A Release withdrawal that the DS layer turned aside: below the approach height, it departs once
// the rod is as clear of the tissue as the approach pose (clear_of_tissue), and not before; the
// same in Push and Hold resumes nothing (their contact is taken up again, they wait for the
// instrument).
TEST(YieldInContact, ReleaseDepartsOnceTheRodIsClearOfTheTissueBelowTheApproachHeight) {
  for (const TaskState phase : {TaskState::kPush, TaskState::kHold, TaskState::kRelease}) {
    TaskFsm f({.hold_s = 2.0});
    DriveTo(&f, phase);
    const double t0 = f.entered_at_s() + 0.1;
    FsmInputs in = Fresh(t0);
    in.contact_depth_m = 0.004;
    in.ds_gap_m = 0.001;
    ASSERT_TRUE(f.Evaluate(in)) << ToString(phase);
    ASSERT_TRUE(f.yielding());
    in.ds_gap_m = 0.006;  // the instrument still near
    in.contact_depth_m = -0.009;
    in.approach_height_m = -0.005;
    in.t_s = t0 + 1.0;
    EXPECT_FALSE(f.Evaluate(in)) << ToString(phase);
    in.clear_of_tissue = true;
    in.t_s = t0 + 1.01;
    if (phase != TaskState::kRelease) {
      EXPECT_FALSE(f.Evaluate(in)) << ToString(phase);
      EXPECT_TRUE(f.yielding());
      continue;
    }
    ASSERT_TRUE(f.Evaluate(in));
    EXPECT_EQ(f.state(), TaskState::kDepart);
    EXPECT_NE(LastReason(f).find("(clear of the tissue)"), std::string::npos) << LastReason(f);
  }
  // Neither at the height nor clear for max_yield_s: No-solution saying both.
  TaskFsm f({.hold_s = 2.0});
  DriveTo(&f, TaskState::kRelease);
  const double t0 = f.entered_at_s() + 0.1;
  FsmInputs in = Fresh(t0);
  in.ds_gap_m = 0.001;
  ASSERT_TRUE(f.Evaluate(in));
  in.ds_gap_m = 0.05;
  in.approach_height_m = -0.01;
  in.t_s = t0 + 9.99;
  EXPECT_FALSE(f.Evaluate(in));
  in.t_s = t0 + 10.0;
  ASSERT_TRUE(f.Evaluate(in));
  EXPECT_EQ(f.state(), TaskState::kNoSolution);
  EXPECT_NE(LastReason(f).find("below the approach height and nearer the tissue than the approach pose"), std::string::npos)
      << LastReason(f);
}

TEST(YieldInContact, WithdrawsWhileAnInstrumentIsNearAndResumesWhenClear) {
  for (const TaskState phase : {TaskState::kPush, TaskState::kHold, TaskState::kRelease}) {
    TaskFsm f({.hold_s = 2.0});
    DriveTo(&f, phase);
    const double t0 = f.entered_at_s() + 0.1;  // within the hold time
    FsmInputs in = Fresh(t0);
    in.contact_depth_m = 0.004;
    in.ds_gap_m = 0.0035;
    in.ds_obstacle_is_tissue = true;  // tissue is no reason to yield
    EXPECT_FALSE(f.Evaluate(in)) << ToString(phase);
    EXPECT_FALSE(f.yielding());
    in.ds_obstacle_is_tissue = false;
    ASSERT_TRUE(f.Evaluate(in)) << ToString(phase);
    EXPECT_EQ(f.state(), phase);
    EXPECT_TRUE(f.yielding());
    EXPECT_NE(LastReason(f).find("yield in"), std::string::npos) << LastReason(f);
    // Between the gaps, and the motion "done", the hold time long past: it stays withdrawn
    // (Release until the withdrawal reaches the approach height, then departs).
    in.ds_gap_m = 0.006;
    in.motion_done = true;
    in.approach_height_m = -0.01;
    for (double t = t0; t < t0 + 4.0; t += 0.01) {
      in.t_s = t;
      ASSERT_FALSE(f.Evaluate(in)) << t << " " << LastReason(f);
    }
    if (phase == TaskState::kRelease) {
      in.ds_gap_m = 0.05;  // clear, the withdrawal under way: no resume, it waits for the height
      in.t_s = t0 + 4.0;
      EXPECT_FALSE(f.Evaluate(in));
      in.t_s = t0 + 4.6;
      in.approach_height_m = -0.0021;
      EXPECT_FALSE(f.Evaluate(in));
      EXPECT_EQ(f.state(), TaskState::kRelease);
      in.approach_height_m = -0.0019;
      ASSERT_TRUE(f.Evaluate(in));
      EXPECT_FALSE(f.yielding());
      EXPECT_EQ(f.state(), TaskState::kDepart);
      EXPECT_NE(LastReason(f).find("released by the withdrawal"), std::string::npos) << LastReason(f);
      continue;
    }
    // Clear for 0.49 s: not yet; 0.5 s: resumed.
    in.ds_gap_m = 0.009;
    in.t_s = t0 + 4.0;
    EXPECT_FALSE(f.Evaluate(in));
    in.t_s = t0 + 4.49;
    EXPECT_FALSE(f.Evaluate(in));
    in.t_s = t0 + 4.5;
    ASSERT_TRUE(f.Evaluate(in));
    EXPECT_FALSE(f.yielding());
    EXPECT_EQ(f.state(), TaskState::kPush) << ToString(phase);
    EXPECT_NE(LastReason(f).find("resume after"), std::string::npos) << LastReason(f);
  }
  TaskFsm f({.hold_s = 2.0});
  DriveTo(&f, TaskState::kHold);
  const double t0 = f.entered_at_s() + 0.1;
  FsmInputs in = Fresh(t0);
  in.ds_gap_m = 0.001;
  ASSERT_TRUE(f.Evaluate(in));
  in.t_s = t0 + 9.99;
  EXPECT_FALSE(f.Evaluate(in));
  in.t_s = t0 + 10.0;
  ASSERT_TRUE(f.Evaluate(in));
  EXPECT_EQ(f.state(), TaskState::kNoSolution);
  EXPECT_NE(LastReason(f).find("an instrument stayed within"), std::string::npos) << LastReason(f);
  TaskFsm never({.hold_s = 2.0, .yield_gap_m = 0.0});
  DriveTo(&never, TaskState::kPush);
  in = Fresh(5.0);
  in.ds_gap_m = 0.001;
  EXPECT_FALSE(never.Evaluate(in));
  EXPECT_FALSE(never.yielding());
  EXPECT_THROW(TaskFsm({.yield_gap_m = 0.01, .resume_gap_m = 0.005}), Error);
  EXPECT_THROW(TaskFsm({.max_yields = 0}), Error);
  // An instrument that keeps coming back: three yields and resumes, the fourth is No-solution.
  TaskFsm again({.hold_s = 2.0, .max_yields = 3});
  DriveTo(&again, TaskState::kPush);
  double t = again.entered_at_s() + 0.1;
  for (int k = 0; k < 3; ++k) {
    FsmInputs near = Fresh(t);
    near.ds_gap_m = 0.002;
    ASSERT_TRUE(again.Evaluate(near)) << k;
    EXPECT_TRUE(again.yielding());
    FsmInputs clear = Fresh(t + 0.1);
    clear.ds_gap_m = 0.05;
    EXPECT_FALSE(again.Evaluate(clear));
    clear.t_s = t + 0.65;  // clear for 0.55 s
    ASSERT_TRUE(again.Evaluate(clear)) << k;
    EXPECT_EQ(again.state(), TaskState::kPush);
    t += 1.0;
  }
  FsmInputs near = Fresh(t);
  near.ds_gap_m = 0.002;
  ASSERT_TRUE(again.Evaluate(near));
  EXPECT_EQ(again.state(), TaskState::kNoSolution);
  EXPECT_NE(LastReason(again).find("(4 yields)"), std::string::npos) << LastReason(again);
}

}  // namespace
}  // namespace trocar::control
