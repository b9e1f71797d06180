// trocar_planner_node: the planner of the paper as a ROS node. Its DTR (100 Hz) and DS (200 Hz)
// threads, the 20 Hz map and arm threads and the task FSM run on the wall clock and command the
// dVRK arm through the CRTK bridge (<ns>/interpolate_cp, measured_cp, measured_js, operating_state): full
// tip poses, z along the shaft with the roll held, once the arm reports ENABLED and homed.
// Its world (~world):
//   topics      (default) the perception node's: /trocar/tissue_map (octomap_msgs/Octomap: the
//               Embree scene's voxels; only the chunks of flipped voxels are rebuilt) and
//               /trocar/instruments (MarkerArray of tracks: each one a world snapshot);
//   in_process  the perception–mapping front end in this process, on the built-in scenario's
//               simulated endoscope (which renders the arm's measured tool).
// Publishes the task state on /trocar/fsm_state (std_msgs/String, latched) when it changes, and
// at 5 Hz the commanded tool, the phase's plan, the goals and the tip's trail on /trocar/plan
// (visualization_msgs/MarkerArray, frame world, namespace "plan": roslink::PlanMarkers).
// Ends with the run's outputs in ~out and exit 0 when the task completed, 1 in any other final
// state (a stale or dead arm, stale perception: Z-emergency), 2 for bad input. Private
// With ~action:=true the node serves tasks instead of running one: the actionlib action
// /trocar/task (trocar_msgs/Task: goal = a task file's text; feedback = FSM state, phase progress,
// least perceived clearances; result = final state and reason). A cancel aborts the task (the arm
// holds its measured pose, No-solution "aborted: ..."); a malformed task is aborted with the
// reader's error before anything moves, an unreachable one ends in No-solution from Idle with
// nothing sent. It then waits for the next goal until shut down.
// parameters: ~action (false), ~task (a task file, docs/control.md; default: the built-in scenario's task), ~ns (the task's
// arm, else /PSM2), ~verb (interpolate_cp, or servo_cp), ~out (planner_out), ~world (topics), ~timeout (s, 0.25), ~wait (s to
// wait for the arm and the world, 20), ~max_duration (s, until the task ends).
#include <actionlib/server/simple_action_server.h>
#include <octomap_msgs/Octomap.h>
#include <ros/callback_queue.h>
#include <ros/ros.h>
#include <nlohmann/json.hpp>
#include <std_msgs/String.h>
#include <visualization_msgs/MarkerArray.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>

#include "arm_bridge.hpp"
#include "convert.hpp"
#include "node_parts.hpp"
#include "node_params.hpp"
#include "psm_model.hpp"
#include "trocar/common/status.hpp"
#include "trocar_msgs/TaskAction.h"

namespace rl = trocar::roslink;

namespace {

// One task on the node's world; `callbacks` see it run. Writes the run's outputs to `out`.
rl::PlannerRunSummary RunTask(const std::string& world_mode, rl::RosArmPort* arm, rl::TopicWorld* world,
                              const std::string& out, double max_duration, const std::string& task_file,
                              const rl::TaskRunCallbacks& callbacks) {
  if (world_mode == "in_process") return rl::RunPlannerLoop(arm, out, max_duration, task_file, callbacks);
  return rl::RunPlannerOnTopics(arm, world, out, max_duration, callbacks, task_file);
}

void PrintSummary(const rl::PlannerRunSummary& s, const std::string& world_mode) {
  // NaN (not measured here, or no phase reached) is written as null.
  std::cout << nlohmann::json{{"final_state", s.final_state},
                              {"completed", s.completed},
                              {"world", world_mode},
                              {"states_visited", s.states_visited},
                              {"min_clearance_instruments_m", s.clearance_instruments_m},
                              {"min_clearance_tissue_m", s.clearance_tissue_m},
                              {"goal_error_m", s.goal_error_m},
                              {"deadline_misses", s.deadline_misses}}
                   .dump()
            << std::endl;
  if (!s.completed) std::cerr << "trocar_planner: final state " << s.final_state << ": " << s.last_reason << "\n";
}

}  // namespace

int main(int argc, char** argv) {
  ros::init(argc, argv, "trocar_planner", ros::init_options::NoSigintHandler);
  ros::NodeHandle nh, pn("~");
  return trocar::roslink::RunNode("trocar_planner", [&]() -> int {
    rl::ArmBridgeParams p;
    std::string out = "planner_out", world_mode = "topics", task_file;
    bool action = false;
    pn.param("action", action, action);
    pn.param<std::string>("task", task_file, task_file);
    // A task file names its arm; ~ns overrides it.
    if (!task_file.empty()) p.ns = rl::TaskArm(task_file);
    double wait = 20.0, max_duration = -1.0;
    pn.param<std::string>("ns", p.ns, p.ns);
    pn.param<std::string>("verb", p.verb, p.verb);
    pn.param<std::string>("out", out, out);
    pn.param<std::string>("world", world_mode, world_mode);
    pn.param("timeout", p.timeout_s, p.timeout_s);
    pn.param("wait", wait, wait);
    pn.param("max_duration", max_duration, max_duration);
    if (!(p.timeout_s > 0.0)) throw trocar::ConfigError("~timeout must be > 0");
    if (world_mode != "topics" && world_mode != "in_process") {
      throw trocar::ConfigError("~world: '" + world_mode + "' is neither topics nor in_process");
    }
    if (action && !task_file.empty()) throw trocar::ConfigError("~task: a serving node (~action) takes its tasks as goals");
    // The arm's model (limits, base frame): the built-in scenario's PSM, as trocar_sim_psm_node
    // and a dVRK console set up for it use.
    const trocar::Vec3 none = trocar::Vec3::Constant(NAN);
    p.model = rl::MakePsm(rl::DefaultArmFile(), rl::DefaultToolFile(), none, none, none, 0.02, "trocar_planner")->params();
    rl::RosArmPort arm(p);
    if (!arm.WaitForArm(wait)) {
      std::cerr << "trocar_planner: no " << p.ns << "/measured_cp and operating_state within " << wait << " s\n";
      return 1;
    }
    auto state_pub = nh.advertise<std_msgs::String>("/trocar/fsm_state", 10, true);
    rl::TaskRunCallbacks callbacks;
    callbacks.on_state = [&](const std::string& s) {
      std_msgs::String m;
      m.data = s;
      state_pub.publish(m);
    };
    auto plan_pub = nh.advertise<visualization_msgs::MarkerArray>("/trocar/plan", 2);
    callbacks.on_plan = [&](const rl::PlanDisplay& d) {
      if (plan_pub.getNumSubscribers() > 0) plan_pub.publish(rl::PlanMarkers(d, "world", ros::Time::now().toSec()));
    };
    // The world's subscriptions on a spinner thread of their own (scene updates never run on a
    // planner thread).
    std::unique_ptr<rl::TopicWorld> world;
    ros::NodeHandle wh;
    ros::CallbackQueue queue;
    wh.setCallbackQueue(&queue);
    ros::Subscriber map_sub, inst_sub;
    std::unique_ptr<ros::AsyncSpinner> spinner;
    if (world_mode == "topics") {
      world = std::make_unique<rl::TopicWorld>(0.005, arm.rcm_W());
      rl::TopicWorld* w = world.get();
      map_sub = wh.subscribe<octomap_msgs::Octomap>("/trocar/tissue_map", 1, [w](const octomap_msgs::Octomap::ConstPtr& m) {
        std::string problem, data;
        double res = 0.0;
        if (!rl::FromOctomapMsg(*m, &data, &res, &problem)) {
          ROS_ERROR_THROTTLE(5.0, "trocar_planner: /trocar/tissue_map: %s", problem.c_str());
          return;
        }
        try {
          w->SetTissueMap(data, res);
        } catch (const trocar::Error& e) {
          ROS_ERROR_THROTTLE(5.0, "trocar_planner: /trocar/tissue_map: %s", e.what());
        }
      });
      inst_sub = wh.subscribe<visualization_msgs::MarkerArray>(
          "/trocar/instruments", 1, [w](const visualization_msgs::MarkerArray::ConstPtr& m) {
            std::vector<trocar::mapping::InstrumentTrack> tracks;
            std::string problem;
            if (!rl::FromTrackMarkers(*m, "instruments", &tracks, &problem)) {
              ROS_ERROR_THROTTLE(5.0, "trocar_planner: /trocar/instruments: %s", problem.c_str());
              return;
            }
            const double age = m->markers.empty() ? 0.0 : (ros::Time::now() - m->markers.front().header.stamp).toSec();
            w->SetInstruments(std::move(tracks), age);
          }, ros::VoidConstPtr(), ros::TransportHints().tcpNoDelay());
      spinner = std::make_unique<ros::AsyncSpinner>(1, &queue);
      spinner->start();
      if (!world->WaitForWorld(wait)) {
        std::cerr << "trocar_planner: no /trocar/tissue_map and /trocar/instruments within " << wait << " s\n";
        return 1;
      }
    }
    if (!action) {
      const rl::PlannerRunSummary s = RunTask(world_mode, &arm, world.get(), out, max_duration, task_file, callbacks);
      if (spinner) spinner->stop();
      PrintSummary(s, world_mode);
      ros::shutdown();
      return s.completed ? 0 : 1;
    }
    // Serving /trocar/task: goals in turn, on the node's own spinner (the goal, cancel and status
    // topics), each run written to ~out/task_NNN.
    actionlib::SimpleActionServer<trocar_msgs::TaskAction> server(nh, "/trocar/task", false);
    ros::AsyncSpinner action_spinner(1);
    action_spinner.start();
    server.start();
    long served = 0;
    while (ros::ok()) {
      if (!server.isNewGoalAvailable()) {
        ros::WallDuration(0.01).sleep();
        continue;
      }
      const trocar_msgs::TaskGoalConstPtr goal = server.acceptNewGoal();
      if (!goal) continue;  // preempted before it was accepted
      char name[32];
      std::snprintf(name, sizeof name, "/task_%03ld", served++);
      const std::string dir = out + name;
      trocar_msgs::TaskResult result;
      std::string file;
      try {  // the goal's task, checked by the task-file reader before anything moves
        std::filesystem::create_directories(dir);
        file = dir + "/task.yaml";
        std::ofstream(file) << goal->task_yaml;
        (void)rl::TaskArm(file);
      } catch (const std::exception& e) {
        result.final_state = "Idle";
        result.reason = std::string("rejected: ") + e.what();
        server.setAborted(result, result.reason);
        std::cerr << "trocar_planner: task " << served - 1 << " " << result.reason << "\n";
        continue;
      }
      rl::TaskRunCallbacks cb = callbacks;
      cb.abort_requested = [&server] { return server.isPreemptRequested() || !ros::ok(); };
      cb.on_feedback = [&server](const std::string& state, double progress, double ci, double ct) {
        trocar_msgs::TaskFeedback f;
        f.state = state;
        f.phase_progress = progress;
        f.min_clearance_instruments_m = ci;
        f.min_clearance_tissue_m = ct;
        server.publishFeedback(f);
      };
      rl::PlannerRunSummary s;
      try {
        s = RunTask(world_mode, &arm, world.get(), dir, max_duration, file, cb);
      } catch (const std::exception& e) {  // a task the set-up cannot take: refused, the node serves on
        result.final_state = "Idle";
        result.reason = std::string("rejected: ") + e.what();
        server.setAborted(result, result.reason);
        std::cerr << "trocar_planner: task " << served - 1 << " " << result.reason << "\n";
        continue;
      }
      PrintSummary(s, world_mode);
      result.final_state = s.final_state;
      result.reason = s.last_reason;
      result.completed = s.completed;
      if (s.completed) {
        server.setSucceeded(result, s.last_reason);
      } else if (s.last_reason.rfind("aborted", 0) == 0) {
        server.setPreempted(result, s.last_reason);
      } else {
        server.setAborted(result, s.last_reason);
      }
    }
    if (spinner) spinner->stop();
    return 0;
  });
}
