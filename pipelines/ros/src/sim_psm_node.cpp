// trocar_sim_psm_node: trocar's simulated dVRK PSM (SimulatedRcmArm on the PSM and tool files)
// behind the dVRK's CRTK topics, so that the planner node drives it exactly as it would drive a
// real arm. Subscribes <ns>/interpolate_cp and <ns>/servo_cp; publishes <ns>/measured_cp, <ns>/measured_js and
// <ns>/operating_state (ENABLED) at `~rate` Hz, in its base frame (origin at the RCM).
// Private parameters: ~ns (/PSM2), ~arm_file, ~tool_file (dVRK JSON; default: trocar's shipped
// copies), ~trocar, ~goal, ~tip0 ([x, y, z] in W, m; default: the built-in scenario's commanded
// instrument and task), ~latency (s, 0.02), ~rate (Hz, 100). Exit 2 naming the parameter on bad
// input.
#include <crtk_msgs/operating_state.h>
#include <geometry_msgs/PoseStamped.h>
#include <ros/ros.h>
#include <sensor_msgs/JointState.h>
#include <std_msgs/UInt32.h>

#include <iostream>

#include <cmath>

#include "convert.hpp"
#include "node_params.hpp"
#include "psm_model.hpp"
#include "trocar/common/status.hpp"

namespace {

using trocar::Vec3;
using trocar::roslink::VecParam;

}  // namespace

int main(int argc, char** argv) {
  ros::init(argc, argv, "trocar_sim_psm", ros::init_options::NoSigintHandler);
  ros::NodeHandle nh, pn("~");
  return trocar::roslink::RunNode("trocar_sim_psm", [&]() -> int {
    std::string ns = "/PSM2", arm_file = trocar::roslink::DefaultArmFile(), tool_file = trocar::roslink::DefaultToolFile();
    pn.param<std::string>("ns", ns, ns);
    pn.param<std::string>("arm_file", arm_file, arm_file);
    pn.param<std::string>("tool_file", tool_file, tool_file);
    const Vec3 none = Vec3::Constant(NAN);  // the built-in scenario's
    double latency = 0.02, rate = 100.0;
    pn.param("latency", latency, latency);
    pn.param("rate", rate, rate);
    if (!(rate > 0.0) || !(latency >= 0.0)) throw trocar::ConfigError("~rate must be > 0 and ~latency >= 0");
    auto arm = trocar::roslink::MakePsm(arm_file, tool_file, VecParam(pn, "trocar", none), VecParam(pn, "goal", none),
                                        VecParam(pn, "tip0", none), latency, "trocar_sim_psm");
    const trocar::Pose3 T_base_W = arm->params().T_W_base.inverse();
    std::vector<std::string> names;
    for (const auto& j : arm->params().chain.joints()) names.push_back(j.name);
    const ros::WallTime start = ros::WallTime::now();
    const auto now_s = [&] { return (ros::WallTime::now() - start).toSec(); };
    // The servo callback and the publishing timer run on ros::spin()'s one thread (and the arm is
    // thread-safe itself): no lock of the node's own.
    auto cp_pub = nh.advertise<geometry_msgs::PoseStamped>(ns + "/measured_cp", 1);
    auto js_pub = nh.advertise<sensor_msgs::JointState>(ns + "/measured_js", 1);
    auto st_pub = nh.advertise<crtk_msgs::operating_state>(ns + "/operating_state", 1, true);
    // Both CRTK set-point verbs: the simulated arm tracks each goal in joint space at its speed
    // limits, which interpolates a 20 Hz stream as a real arm's interpolate_cp does. A pose whose z
    // axis is off the shaft is refused (the arm stays on its set-point), as a real PSM would end
    // elsewhere; refusals are counted on ~refused (std_msgs/UInt32).
    std::uint32_t refused = 0;
    auto refused_pub = pn.advertise<std_msgs::UInt32>("refused", 1, true);
    const auto on_setpoint = [&](const geometry_msgs::PoseStamped::ConstPtr& msg) {
      const trocar::Status s = arm->servo_cp(now_s(), arm->params().T_W_base * trocar::roslink::FromPose(msg->pose));
      if (s == trocar::Status::kInvalidInput) {
        std_msgs::UInt32 n;
        n.data = ++refused;
        refused_pub.publish(n);
        ROS_WARN_THROTTLE(2.0, "trocar_sim_psm: set-point refused (arm not enabled and homed, or its z axis off the shaft)");
      }
    };
    auto servo = nh.subscribe<geometry_msgs::PoseStamped>(ns + "/servo_cp", 1, on_setpoint, ros::VoidConstPtr(),
                                                          ros::TransportHints().tcpNoDelay());
    auto interpolate = nh.subscribe<geometry_msgs::PoseStamped>(ns + "/interpolate_cp", 1, on_setpoint,
                                                                ros::VoidConstPtr(), ros::TransportHints().tcpNoDelay());
    // What the console reports (~state ENABLED or DISABLED, ~homed): an arm not yet enabled or
    // homed takes no set-point, and the planner refuses its task.
    std::string state = "ENABLED";
    bool homed = true;
    pn.param<std::string>("state", state, state);
    pn.param("homed", homed, homed);
    if (state != "ENABLED" && state != "DISABLED") throw trocar::ConfigError("~state: '" + state + "' is neither ENABLED nor DISABLED");
    arm->SetOperatingState(state == "ENABLED" ? trocar::control::OperatingState::kEnabled
                                              : trocar::control::OperatingState::kDisabled, homed);
    crtk_msgs::operating_state st;
    st.state = state;
    st.is_homed = homed;
    auto timer = nh.createWallTimer(ros::WallDuration(1.0 / rate), [&](const ros::WallTimerEvent&) {
      const double t = now_s();
      trocar::control::CartesianState m;
      trocar::control::JointState q;
      if (!arm->measured_cp(t, &m) || !arm->measured_js(t, &q)) return;
      geometry_msgs::PoseStamped cp;
      cp.header.stamp = ros::Time::now();
      cp.header.frame_id = ns.substr(1) + "_base";
      cp.pose = trocar::roslink::ToPose(T_base_W * m.T_W_tip);
      cp_pub.publish(cp);
      sensor_msgs::JointState js = trocar::roslink::ToJointState(q, names);
      js.header.stamp = cp.header.stamp;
      js_pub.publish(js);
      st.header.stamp = cp.header.stamp;
      st_pub.publish(st);
    });
    ros::spin();
    return 0;
  });
}
