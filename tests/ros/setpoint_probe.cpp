// trocar_setpoint_probe: a separate process on the arm's CRTK set-point topics, as a dVRK console
// would see the planner's stream. Subscribes <ns>/interpolate_cp and <ns>/servo_cp
// (geometry_msgs/PoseStamped, the arm's base frame: its origin is the RCM) until SIGTERM, then
// writes a JSON summary to ~out: set-points per verb, their rate over the stream, the largest angle
// between a set-point's z axis and the RCM → tip direction (deg), the largest |det R − 1| and
// orthonormality error, and the receive times of the first and last set-point (wall clock, s).
// It also reads the planner's display, /trocar/plan (visualization_msgs/MarkerArray): messages,
// those with the commanded tool's cylinder, the FSM states their text names, and the states in
// which a planned path (a line strip of two points or more) was shown.
#include <geometry_msgs/PoseStamped.h>
#include <ros/ros.h>
#include <visualization_msgs/MarkerArray.h>

#include <Eigen/Geometry>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <csignal>
#include <fstream>
#include <iostream>
#include <mutex>
#include <set>
#include <string>

namespace {

std::atomic<bool> g_stop{false};
void OnSignal(int) { g_stop = true; }

struct Summary {
  long interpolate = 0, servo = 0;
  double first = NAN, last = NAN, max_angle_deg = 0.0, max_det_error = 0.0, max_orthonormal_error = 0.0;
  long plans = 0, plans_with_tool = 0;
  std::set<std::string> plan_states, states_with_path;
};

std::string JsonList(const std::set<std::string>& xs) {
  std::string out = "[";
  for (const std::string& x : xs) out += (out.size() > 1 ? ", \"" : "\"") + x + "\"";
  return out + "]";
}

}  // namespace

int main(int argc, char** argv) {
  ros::init(argc, argv, "trocar_setpoint_probe", ros::init_options::NoSigintHandler);
  std::signal(SIGTERM, OnSignal);
  std::signal(SIGINT, OnSignal);
  ros::NodeHandle nh, pn("~");
  std::string ns = "/PSM2", out = "setpoints.json", csv;
  pn.param<std::string>("ns", ns, ns);
  pn.param<std::string>("out", out, out);
  pn.param<std::string>("csv", csv, csv);  // every set-point: receive time (wall, s), x, y, z (base frame)
  std::ofstream rows;
  if (!csv.empty()) {
    rows.open(csv);
    rows << "t,x,y,z\n";
    rows.precision(17);
  }
  Summary s;
  std::mutex mu;
  const auto on = [&](bool interpolate) {
    return [&, interpolate](const geometry_msgs::PoseStamped::ConstPtr& m) {
      const Eigen::Quaterniond q(m->pose.orientation.w, m->pose.orientation.x, m->pose.orientation.y, m->pose.orientation.z);
      const Eigen::Matrix3d R = q.normalized().toRotationMatrix();
      // The message's quaternion as sent (not renormalised): its rotation matrix's defects.
      const double n2 = q.squaredNorm();
      const Eigen::Vector3d p(m->pose.position.x, m->pose.position.y, m->pose.position.z);
      const Eigen::Vector3d z = R.col(2), u = p.normalized();
      const double angle = std::atan2(z.cross(u).norm(), z.dot(u)) * 180.0 / M_PI;
      const double t = ros::WallTime::now().toSec();
      std::lock_guard<std::mutex> lock(mu);
      (interpolate ? s.interpolate : s.servo) += 1;
      if (std::isnan(s.first)) s.first = t;
      s.last = t;
      s.max_angle_deg = std::max(s.max_angle_deg, angle);
      s.max_det_error = std::max(s.max_det_error, std::abs(R.determinant() - 1.0));
      s.max_orthonormal_error = std::max(s.max_orthonormal_error, std::abs(n2 - 1.0));
      if (rows.is_open()) rows << t << "," << p.x() << "," << p.y() << "," << p.z() << "\n" << std::flush;
    };
  };
  auto a = nh.subscribe<geometry_msgs::PoseStamped>(ns + "/interpolate_cp", 100, on(true));
  auto b = nh.subscribe<geometry_msgs::PoseStamped>(ns + "/servo_cp", 100, on(false));
  auto c = nh.subscribe<visualization_msgs::MarkerArray>("/trocar/plan", 10, [&](const visualization_msgs::MarkerArray::ConstPtr& m) {
    std::string state;
    bool tool = false, path = false;
    for (const visualization_msgs::Marker& k : m->markers) {
      if (k.ns != "plan" || k.action != visualization_msgs::Marker::ADD) continue;
      if (k.type == visualization_msgs::Marker::CYLINDER && k.scale.z > 0.0) tool = true;
      if (k.type == visualization_msgs::Marker::LINE_STRIP && k.points.size() >= 2 && k.color.g > 0.5f && k.color.r < 0.5f) path = true;
      if (k.type == visualization_msgs::Marker::TEXT_VIEW_FACING) state = k.text;
    }
    std::lock_guard<std::mutex> lock(mu);
    ++s.plans;
    s.plans_with_tool += tool ? 1 : 0;
    if (!state.empty()) s.plan_states.insert(state);
    if (path && !state.empty()) s.states_with_path.insert(state);
  });
  ros::AsyncSpinner spinner(1);
  spinner.start();
  while (!g_stop && ros::ok()) ros::WallDuration(0.02).sleep();
  spinner.stop();
  std::lock_guard<std::mutex> lock(mu);
  const long n = s.interpolate + s.servo;
  const double span = n > 1 ? s.last - s.first : 0.0;
  std::ofstream f(out);
  f << "{\"interpolate_cp\": " << s.interpolate << ", \"servo_cp\": " << s.servo
    << ", \"rate_hz\": " << (span > 0 ? (n - 1) / span : 0.0) << ", \"max_z_angle_deg\": " << s.max_angle_deg
    << ", \"max_det_error\": " << s.max_det_error << ", \"max_quaternion_norm_error\": " << s.max_orthonormal_error
    << ", \"first_s\": " << (std::isnan(s.first) ? 0.0 : s.first) << ", \"last_s\": " << (std::isnan(s.last) ? 0.0 : s.last)
    << ", \"plan_messages\": " << s.plans << ", \"plan_messages_with_tool\": " << s.plans_with_tool
    << ", \"plan_states\": " << JsonList(s.plan_states) << ", \"plan_states_with_path\": " << JsonList(s.states_with_path)
    << "}\n";
  return f ? 0 : 1;
}
