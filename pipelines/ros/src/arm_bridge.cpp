#include "arm_bridge.hpp"

#include <crtk_msgs/operating_state.h>
#include <geometry_msgs/PoseStamped.h>
#include <ros/callback_queue.h>
#include <ros/ros.h>
#include <sensor_msgs/JointState.h>

#include <mutex>
#include <thread>

#include "convert.hpp"
#include "trocar/common/status.hpp"

namespace trocar::roslink {
namespace {

using Clock = std::chrono::steady_clock;

double Age(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

}  // namespace

struct RosArmPort::Impl {
  ros::NodeHandle nh;
  ros::CallbackQueue queue;
  std::unique_ptr<ros::AsyncSpinner> spinner;
  ros::Publisher servo;
  ros::Subscriber cp_sub, js_sub, state_sub;
  std::unique_ptr<control::SimulatedRcmArm> model;  // reachability only
  Pose3 T_base_W = Pose3::Identity();

  mutable control::PiMutex mu;
  control::CartesianState cp;  // in W
  control::JointState js;
  Pose3 setpoint_W = Pose3::Identity();
  bool have_setpoint = false;
  Clock::time_point cp_at{}, js_at{}, state_at{};
  bool have_cp = false, have_js = false, have_state = false;
  control::OperatingState state = control::OperatingState::kDisabled;
  bool homed = false;
};

RosArmPort::RosArmPort(const ArmBridgeParams& params) : params_(params), impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.nh.setCallbackQueue(&m.queue);
  m.T_base_W = params.model.T_W_base.inverse();
  std::vector<double> q0(params.model.chain.size(), 0.0);
  const auto& joints = params.model.chain.joints();
  for (std::size_t i = 0; i < q0.size(); ++i) {
    if (joints[i].prismatic) q0[i] = 0.5 * (joints[i].q_min + joints[i].q_max);
  }
  m.model = std::make_unique<control::SimulatedRcmArm>(params.model, q0, 0.0);
  const std::string ns = params.ns;
  if (params.verb != "interpolate_cp" && params.verb != "servo_cp") {
    throw ConfigError("arm bridge: verb '" + params.verb + "' is neither interpolate_cp nor servo_cp");
  }
  if (params.command) m.servo = m.nh.advertise<geometry_msgs::PoseStamped>(ns + "/" + params.verb, 1);
  m.cp_sub = m.nh.subscribe<geometry_msgs::PoseStamped>(
      ns + "/measured_cp", 1, [this](const geometry_msgs::PoseStamped::ConstPtr& msg) {
        const Pose3 T_W_tip = params_.model.T_W_base * FromPose(msg->pose);
        std::lock_guard<control::PiMutex> lock(impl_->mu);
        impl_->cp.T_W_tip = T_W_tip;
        impl_->cp.stamp_s = msg->header.stamp.toSec();
        impl_->cp_at = Clock::now();
        impl_->have_cp = true;
      },
      ros::VoidConstPtr(), ros::TransportHints().tcpNoDelay());
  m.js_sub = m.nh.subscribe<sensor_msgs::JointState>(
      ns + "/measured_js", 1, [this](const sensor_msgs::JointState::ConstPtr& msg) {
        control::JointState q;
        std::string problem;
        if (!FromJointState(*msg, &q, &problem)) return;  // a malformed message is not a measurement
        std::lock_guard<control::PiMutex> lock(impl_->mu);
        impl_->js = q;
        impl_->js_at = Clock::now();
        impl_->have_js = true;
      },
      ros::VoidConstPtr(), ros::TransportHints().tcpNoDelay());
  m.state_sub = m.nh.subscribe<crtk_msgs::operating_state>(
      ns + "/operating_state", 1, [this](const crtk_msgs::operating_state::ConstPtr& msg) {
        const control::OperatingState s = msg->state == "ENABLED"    ? control::OperatingState::kEnabled
                                          : msg->state == "DISABLED" ? control::OperatingState::kDisabled
                                                                     : control::OperatingState::kFault;  // PAUSED, FAULT
        std::lock_guard<control::PiMutex> lock(impl_->mu);
        impl_->state = s;
        impl_->homed = msg->is_homed;
        impl_->state_at = Clock::now();
        impl_->have_state = true;
      });
  m.spinner = std::make_unique<ros::AsyncSpinner>(1, &m.queue);
  m.spinner->start();
}

RosArmPort::~RosArmPort() {
  if (impl_ && impl_->spinner) impl_->spinner->stop();
}

control::OperatingState RosArmPort::operating_state() const noexcept {
  std::lock_guard<control::PiMutex> lock(impl_->mu);
  if (!impl_->have_state || Age(impl_->state_at) > params_.timeout_s) return control::OperatingState::kFault;
  if (!impl_->have_cp || Age(impl_->cp_at) > params_.timeout_s) return control::OperatingState::kFault;
  return impl_->state;
}

bool RosArmPort::homed() const noexcept {
  std::lock_guard<control::PiMutex> lock(impl_->mu);
  return impl_->have_state && impl_->homed;
}

bool RosArmPort::measured_cp(double now_s, control::CartesianState* out) noexcept {
  std::lock_guard<control::PiMutex> lock(impl_->mu);
  if (!impl_->have_cp || Age(impl_->cp_at) > params_.timeout_s) return false;
  *out = impl_->cp;
  out->stamp_s = now_s - Age(impl_->cp_at);  // on the caller's clock: when it arrived
  return true;
}

bool RosArmPort::measured_js(double now_s, control::JointState* out) noexcept {
  std::lock_guard<control::PiMutex> lock(impl_->mu);
  if (!impl_->have_js || Age(impl_->js_at) > params_.timeout_s) return false;
  *out = impl_->js;
  out->stamp_s = now_s - Age(impl_->js_at);
  return true;
}

bool RosArmPort::setpoint_cp(double now_s, control::CartesianState* out) noexcept {
  std::lock_guard<control::PiMutex> lock(impl_->mu);
  if (!impl_->have_setpoint) return false;
  out->T_W_tip = impl_->setpoint_W;
  out->stamp_s = now_s;
  return true;
}

bool RosArmPort::setpoint_js(double, control::JointState*) noexcept {
  return false;  // the dVRK's setpoint_js is not subscribed: trocar commands Cartesian goals only
}

Status RosArmPort::servo_cp(double now_s, const Pose3& T_W_tip_goal) noexcept {
  if (!params_.command || !T_W_tip_goal.matrix().allFinite()) return Status::kInvalidInput;
  if (!impl_->model->Reachable(T_W_tip_goal.translation()).ok) return Status::kNoSolution;
  try {
    geometry_msgs::PoseStamped msg;
    msg.header.stamp = ros::Time::now();
    msg.header.frame_id = params_.ns.substr(params_.ns.find_first_not_of('/')) + "_base";
    msg.pose = ToPose(impl_->T_base_W * T_W_tip_goal);
    impl_->servo.publish(msg);
  } catch (...) {
    return Status::kStale;  // roscpp threw (shut down): the link to the arm is gone
  }
  std::lock_guard<control::PiMutex> lock(impl_->mu);
  impl_->setpoint_W = T_W_tip_goal;
  impl_->have_setpoint = true;
  (void)now_s;
  return Status::kOk;
}

control::Reachability RosArmPort::Reachable(const Vec3& tip_W) const noexcept { return impl_->model->Reachable(tip_W); }

bool RosArmPort::WaitForArm(double timeout_s) const {
  const auto end = Clock::now() + std::chrono::duration<double>(timeout_s);
  while (Clock::now() < end) {
    {
      std::lock_guard<control::PiMutex> lock(impl_->mu);
      if (impl_->have_cp && impl_->have_state) return true;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return false;
}

}  // namespace trocar::roslink
