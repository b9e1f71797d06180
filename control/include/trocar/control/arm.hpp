#pragma once

#include <array>
#include <cstddef>
#include <mutex>
#include <vector>

#include "trocar/common/dh_chain.hpp"
#include "trocar/common/status.hpp"
#include "trocar/common/types.hpp"
#include "trocar/control/pi_mutex.hpp"
#include "trocar/control/task_fsm.hpp"

/// The arm interface: a port with CRTK-style verbs (Collaborative Robotics Toolkit naming, as the
/// dVRK uses), and a simulated RCM arm behind it.
namespace trocar::control {

inline constexpr std::size_t kMaxArmJoints = 8;

/// Joint positions (rad, m) and velocities, in the arm's joint order.
struct JointState {
  std::size_t size = 0;
  std::array<double, kMaxArmJoints> position{}, velocity{};
  double stamp_s = 0.0;
};

/// A Cartesian pose of the tool tip in the world frame W with its time stamp.
struct CartesianState {
  Pose3 T_W_tip = Pose3::Identity();
  double stamp_s = 0.0;
};

enum class OperatingState : std::uint8_t { kDisabled, kEnabled, kFault };

/// The arm port. Every verb is noexcept and allocation-free (the control path calls it); a verb
/// that has nothing to say returns false. A real arm (a dVRK PSM over ROS, a SARAS EGS) plugs in
/// behind the same port.
class ArmPort {
 public:
  virtual ~ArmPort() = default;
  [[nodiscard]] virtual OperatingState operating_state() const noexcept = 0;
  /// CRTK operating_state.is_homed: the arm knows where its joints are. Nothing is commanded
  /// before the arm is enabled and homed.
  [[nodiscard]] virtual bool homed() const noexcept = 0;
  /// CRTK measured_cp / measured_js: what the arm's sensors say, at `now_s`.
  virtual bool measured_cp(double now_s, CartesianState* out) noexcept = 0;
  virtual bool measured_js(double now_s, JointState* out) noexcept = 0;
  /// CRTK setpoint_cp / setpoint_js: what the arm's controller is tracking now.
  virtual bool setpoint_cp(double now_s, CartesianState* out) noexcept = 0;
  virtual bool setpoint_js(double now_s, JointState* out) noexcept = 0;
  /// The streamed tip set-point (a full CRTK pose: z along the shaft, RCM → tip; trocar's task
  /// controller streams it at 20 Hz). A dVRK over ROS receives it as `interpolate_cp` (CRTK: a
  /// stream the arm's controller interpolates between; docs/ros.md), the simulated arm tracks it
  /// in joint space at its speed limits. kNoSolution when the goal is outside the workspace,
  /// kInvalidInput when the arm is not enabled or the pose is not one the rod can take (not a
  /// rotation, or its z axis more than kMaxShaftMisalignmentRad off the shaft); the set-point is
  /// then unchanged.
  virtual Status servo_cp(double now_s, const Pose3& T_W_tip_goal) noexcept = 0;
  /// Whether a tip position can be reached (joint limits of the RCM), and why not.
  [[nodiscard]] virtual Reachability Reachable(const Vec3& tip_W) const noexcept = 0;
  /// The remote centre of motion in W.
  [[nodiscard]] virtual Vec3 rcm_W() const noexcept = 0;
};

/// A commanded tip pose whose z axis is farther than this from the shaft direction (RCM → tip)
/// is refused: a real PSM's inverse kinematics would bend its wrist to reach it and end elsewhere.
inline constexpr double kMaxShaftMisalignmentRad = 1.0 * 3.14159265358979323846 / 180.0;

struct SimulatedRcmArmParams {
  DhChain chain;                     ///< Joints from the RCM base (dVRK PSM + tool files).
  Pose3 T_W_base = Pose3::Identity(); ///< Its base frame, origin at the RCM.
  /// Joint speed limits (dVRK PSM-like): revolute rad/s, prismatic m/s. > 0.
  double max_revolute_speed = 1.5;
  double max_prismatic_speed = 0.2;
  /// Time from servo_cp to the controller using the goal (communication + controller). ≥ 0.
  double latency_s = 0.02;
  /// Number of leading joints that place the tip (yaw, pitch, insertion for a PSM).
  std::size_t positioning_joints = 3;
};

/// A simulated RCM arm: the tip placed by the chain's first three joints (the others held at
/// their values), joint-space tracking of the last delivered goal at the speed limits (each joint
/// moves straight to its goal at up to its speed limit; exact between deliveries, no servo step),
/// goals delivered after the latency.
/// Inverse kinematics: Newton's method on the tip position over the positioning joints, from the
/// current joints (a damped step where the Jacobian is near-singular). Thread-safe (one mutex;
/// every verb takes it briefly); allocation-free after construction.
class SimulatedRcmArm final : public ArmPort {
 public:
  /// Throws trocar::ConfigError for a chain with fewer joints than the positioning ones, more than
  /// kMaxArmJoints, or non-positive limits.
  SimulatedRcmArm(const SimulatedRcmArmParams& params, const std::vector<double>& q0, double t0_s);

  /// Joints placing the tip at `tip_W` (the others at `q_hint`'s values), starting from q_hint.
  /// kNoSolution when Newton does not converge to 1e-7 m or the solution is outside the limits.
  Status InverseKinematics(const Vec3& tip_W, const JointState& q_hint, JointState* q,
                           Reachability* why = nullptr) const noexcept;
  [[nodiscard]] Vec3 ForwardTip(const JointState& q) const noexcept;

  /// Advances the simulation to `now_s` (called by the arm's own servo loop; the verbs advance it
  /// too, so readers always see the state at their time).
  void Advance(double now_s) noexcept;
  /// Simulates a fault (the arm stops, operating_state() = kFault).
  void InjectFault() noexcept;
  /// Sets what operating_state() and homed() report (a console that has not enabled or homed the
  /// arm yet); a disabled arm takes no set-point.
  void SetOperatingState(OperatingState state, bool homed) noexcept;

  [[nodiscard]] OperatingState operating_state() const noexcept override;
  [[nodiscard]] bool homed() const noexcept override;
  bool measured_cp(double now_s, CartesianState* out) noexcept override;
  bool measured_js(double now_s, JointState* out) noexcept override;
  bool setpoint_cp(double now_s, CartesianState* out) noexcept override;
  bool setpoint_js(double now_s, JointState* out) noexcept override;
  Status servo_cp(double now_s, const Pose3& T_W_tip_goal) noexcept override;
  [[nodiscard]] Reachability Reachable(const Vec3& tip_W) const noexcept override;
  [[nodiscard]] Vec3 rcm_W() const noexcept override { return params_.T_W_base.translation(); }
  [[nodiscard]] const SimulatedRcmArmParams& params() const noexcept { return params_; }

 private:
  struct Pending {
    double deliver_s = 0.0;
    JointState goal;
  };
  void AdvanceLocked(double now_s) noexcept;
  double Solve(const Vec3& tip_W, JointState* x) const noexcept;
  int Violated(const JointState& x) const noexcept;
  Pose3 Fk(const JointState& q) const noexcept;

  SimulatedRcmArmParams params_;
  mutable PiMutex mu_;
  JointState q_, setpoint_;
  std::array<Pending, 64> pending_{};  // ring of goals in flight
  std::size_t head_ = 0, count_ = 0;
  double t_ = 0.0;
  OperatingState state_ = OperatingState::kEnabled;
  bool homed_ = true;
};

}  // namespace trocar::control
