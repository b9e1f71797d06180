// trocar_setpoint_probe: a separate process on the arm's CRTK set-point topics, as a dVRK console
// would see the planner's stream. Subscribes <ns>/interpolate_cp and <ns>/servo_cp
// (geometry_msgs/PoseStamped, the arm's base frame: its origin is the RCM) until SIGTERM, then
// writes a JSON summary to ~out: set-points per verb, their rate over the stream, the largest angle
// between a set-point's z axis and the RCM → tip direction (deg), the largest |det R − 1| and
// orthonormality error, and the receive times of the first and last set-point (wall clock, s).
#include <geometry_msgs/PoseStamped.h>
#include <ros/ros.h>

#include <Eigen/Geometry>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <csignal>
#include <fstream>
#include <iostream>
#include <mutex>
#include <string>

namespace {

std::atomic<bool> g_stop{false};
void OnSignal(int) { g_stop = true; }

struct Summary {
  long interpolate = 0, servo = 0;
  double first = NAN, last = NAN, max_angle_deg = 0.0, max_det_error = 0.0, max_orthonormal_error = 0.0;
};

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
    << "}\n";
  return f ? 0 : 1;
}
