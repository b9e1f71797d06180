// trocar_planner_node: the planner of the paper as a ROS node. Its DTR (100 Hz) and DS (200 Hz)
// threads, the 20 Hz map and arm threads and the task FSM run on the wall clock and command the
// dVRK arm through the CRTK bridge (<ns>/servo_cp, measured_cp, measured_js, operating_state);
// the perception–mapping front end runs in-process on the built-in bladder-pushing scenario's
// endoscope (its simulated camera renders the arm's measured tool). Ends with the demo's outputs
// in ~out and exit 0 when the task completed, 1 in any other final state (a stale or dead arm:
// Z-emergency), 2 for bad input. Private parameters: ~ns (/PSM2), ~out (planner_out),
// ~timeout (s, 0.25), ~wait (s to wait for the arm, 20), ~max_duration (s, until the task ends).
#include <ros/ros.h>

#include <cmath>
#include <iostream>

#include "arm_bridge.hpp"
#include "psm_model.hpp"
#include "trocar/common/status.hpp"

int main(int argc, char** argv) {
  ros::init(argc, argv, "trocar_planner", ros::init_options::NoSigintHandler);
  ros::NodeHandle pn("~");
  try {
    trocar::roslink::ArmBridgeParams p;
    std::string out = "planner_out";
    double wait = 20.0, max_duration = -1.0;
    pn.param<std::string>("ns", p.ns, p.ns);
    pn.param<std::string>("out", out, out);
    pn.param("timeout", p.timeout_s, p.timeout_s);
    pn.param("wait", wait, wait);
    pn.param("max_duration", max_duration, max_duration);
    if (!(p.timeout_s > 0.0)) throw trocar::InputError("~timeout must be > 0");
    // The arm's model (limits, base frame): the built-in scenario's PSM, as trocar_sim_psm_node
    // and a dVRK console set up for it use.
    const trocar::Vec3 none = trocar::Vec3::Constant(NAN);
    p.model = trocar::roslink::MakePsm(trocar::roslink::DefaultArmFile(), trocar::roslink::DefaultToolFile(), none,
                                       none, none, 0.02, "trocar_planner")
                  ->params();
    trocar::roslink::RosArmPort arm(p);
    if (!arm.WaitForArm(wait)) {
      std::cerr << "trocar_planner: no " << p.ns << "/measured_cp and operating_state within " << wait << " s\n";
      return 1;
    }
    const trocar::roslink::PlannerRunSummary s = trocar::roslink::RunPlannerLoop(&arm, out, max_duration);
    std::cout << "{\"final_state\":\"" << s.final_state << "\",\"completed\":" << (s.completed ? "true" : "false")
              << ",\"states_visited\":[";
    for (std::size_t i = 0; i < s.states_visited.size(); ++i) std::cout << (i ? "," : "") << '"' << s.states_visited[i] << '"';
    std::cout << "],\"min_clearance_instruments_m\":" << s.clearance_instruments_m
              << ",\"min_clearance_tissue_m\":" << s.clearance_tissue_m << ",\"goal_error_m\":" << s.goal_error_m
              << ",\"deadline_misses\":" << s.deadline_misses << "}" << std::endl;
    if (!s.completed) std::cerr << "trocar_planner: final state " << s.final_state << ": " << s.last_reason << "\n";
    ros::shutdown();
    return s.completed ? 0 : 1;
  } catch (const trocar::InputError& e) {
    std::cerr << "trocar_planner: " << e.what() << "\n";
    return 2;
  }
}
