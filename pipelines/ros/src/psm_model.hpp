#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "trocar/control/arm.hpp"

namespace trocar::roslink {

/// The commanded PSM of a closed-loop set-up (trocar/cli MakeSimulatedPsm): the dVRK files, its
/// base at the trocar turned towards the goal, its tip first at `tip0_W`. For the nodes, which
/// are C++17 (ROS 1) and so cannot include the closed loop's C++20 headers. A non-finite vector
/// takes the built-in scenario's value (its commanded instrument's trocar and first tip, its
/// task goal). Throws ConfigError naming `who`.
std::unique_ptr<control::SimulatedRcmArm> MakePsm(const std::string& arm_file, const std::string& tool_file,
                                                  Vec3 trocar_W, Vec3 goal_W, Vec3 tip0_W, double latency_s,
                                                  const std::string& who);

/// What the planner is doing, for a display (the planner node's /trocar/plan markers), in W.
struct PlanDisplay {
  std::string state;
  Vec3 rcm_W = Vec3::Zero(), tip_W = Vec3::Zero();  ///< the commanded tool: its RCM and measured tip
  double shaft_radius_m = 0.0;
  Vec3 reference_tip_W = Vec3::Zero();              ///< the newest 200 Hz reference
  /// The phase's plan (control::TaskController::CurrentPlan): the DTR's control points in Appro
  /// and Depart, the straight segment in Push and Release; empty while the tip holds still.
  std::vector<Vec3> path_W;
  Vec3 approach_W = Vec3::Zero(), push_W = Vec3::Zero(), safe_W = Vec3::Zero();
  std::vector<Vec3> trail_W;  ///< the measured tip so far, 5 Hz, the newest last (at most 5 min)
};

/// What a task's caller sees of it while it runs (the planner node's /trocar/task action).
struct TaskRunCallbacks {
  std::function<void(const std::string& state)> on_state;  ///< when the FSM's state changes
  /// Every 200 ms: the state, the fraction of the current phase's nominal time passed, and the
  /// least clearances of the commanded tool to the perceived instruments and tissue so far [m].
  std::function<void(const std::string& state, double phase_progress, double clearance_instruments_m,
                     double clearance_tissue_m)>
      on_feedback;
  /// Polled every 50 ms: true aborts the task (the arm then holds its measured pose).
  std::function<bool()> abort_requested;
  /// Every 200 ms: the plan and the tool, for display.
  std::function<void(const PlanDisplay&)> on_plan;
};

/// What a planner run ended in (C++17-safe: the nodes read it).
struct PlannerRunSummary {
  std::string final_state;
  bool completed = false;
  std::vector<std::string> states_visited;
  std::string last_reason;        ///< of the last FSM transition
  double clearance_instruments_m = 0.0, clearance_tissue_m = 0.0, goal_error_m = 0.0;
  long deadline_misses = 0;       ///< over trocar's own loops
};

/// The closed loop of `trocar demo` on the built-in scenario on the wall clock, its commanded
/// instrument driven through `arm` (the planner node: a RosArmPort); writes the demo's outputs to
/// `out_dir`. `max_duration_s` < 0: until the task ends.
PlannerRunSummary RunPlannerLoop(control::ArmPort* arm, const std::string& out_dir, double max_duration_s,
                                 const std::string& task_file = "", const TaskRunCallbacks& callbacks = {});

/// The arm namespace a task file names (its `arm`); throws ConfigError naming the file and key.
std::string TaskArm(const std::string& task_file);

/// The built-in scenario's commanded trocar, task goal and left-camera pose (W).
Vec3 ScenarioTrocar();
Vec3 ScenarioGoal();
Pose3 ScenarioCameraPose();

/// trocar's shipped dVRK PSM and tool files.
std::string DefaultArmFile();
std::string DefaultToolFile();

}  // namespace trocar::roslink
