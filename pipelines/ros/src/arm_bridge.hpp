#pragma once

#include <atomic>
#include <chrono>
#include <memory>
#include <string>

#include "trocar/control/arm.hpp"

/// The dVRK arm over ROS 1, behind trocar's arm port. ROS types stay in arm_bridge.cpp (this
/// header is included by C++20 code; ROS 1's headers need C++17).
namespace trocar::roslink {

struct ArmBridgeParams {
  /// The arm's CRTK namespace: `<ns>/<verb>` (geometry_msgs/PoseStamped, published),
  /// `<ns>/measured_cp` (PoseStamped), `<ns>/measured_js` (sensor_msgs/JointState) and
  /// `<ns>/operating_state` (crtk_msgs/operating_state), all in the arm's base frame.
  std::string ns = "/PSM2";
  /// The arm's kinematic model: its base frame in W (the dVRK publishes in its base frame, at the
  /// RCM) and the chain, for Reachable() (the arm's own limits answer reachability before a task).
  control::SimulatedRcmArmParams model;
  /// A measurement (measured_cp, measured_js) or operating state older than this is stale: the
  /// port then reports no measurement and kFault, which the task FSM turns into Z-emergency.
  double timeout_s = 0.25;
  /// The CRTK verb of the 20 Hz set-point stream: interpolate_cp (CRTK: a stream at a regular
  /// rate below the arm's servo loop, which the arm's controller interpolates between; the
  /// default, docs/ros.md) or servo_cp (a direct set-point, for arms that take only that).
  std::string verb = "interpolate_cp";
  /// False: a listener only (the perception node and the simulated endoscope read where the arm
  /// is); servo_cp is not advertised and returns kInvalidInput.
  bool command = true;
};

/// `ArmPort` over the dVRK's CRTK topics. Subscriptions run on their own spinner thread; the verbs
/// read the latest messages under a priority-inheriting lock and never block on ROS. servo_cp
/// publishes (roscpp serialises into a fresh buffer: the one allocation of the arm loop that
/// roscpp does not let us avoid). Staleness is measured on the steady clock of receipt, not on
/// the message stamps (the arm's clock need not be ours). ros::init must have been called.
class RosArmPort final : public control::ArmPort {
 public:
  explicit RosArmPort(const ArmBridgeParams& params);
  ~RosArmPort() override;
  RosArmPort(const RosArmPort&) = delete;
  RosArmPort& operator=(const RosArmPort&) = delete;

  [[nodiscard]] control::OperatingState operating_state() const noexcept override;
  [[nodiscard]] bool homed() const noexcept override;
  bool measured_cp(double now_s, control::CartesianState* out) noexcept override;
  bool measured_js(double now_s, control::JointState* out) noexcept override;
  bool setpoint_cp(double now_s, control::CartesianState* out) noexcept override;
  bool setpoint_js(double now_s, control::JointState* out) noexcept override;
  Status servo_cp(double now_s, const Pose3& T_W_tip_goal) noexcept override;
  [[nodiscard]] control::Reachability Reachable(const Vec3& tip_W) const noexcept override;
  [[nodiscard]] Vec3 rcm_W() const noexcept override { return params_.model.T_W_base.translation(); }

  /// Blocks until a first measured_cp and operating_state arrived, at most `timeout_s`; false if not.
  bool WaitForArm(double timeout_s) const;

 private:
  struct Impl;
  ArmBridgeParams params_;
  std::unique_ptr<Impl> impl_;
};

}  // namespace trocar::roslink
