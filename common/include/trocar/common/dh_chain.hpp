#pragma once

#include <string>
#include <vector>

#include "trocar/common/types.hpp"

/// Serial-arm forward kinematics in the modified (Craig) Denavit–Hartenberg convention, the one
/// the dVRK describes its arms in (../shared/data/dvrk/kinematic_PSM.json and the tool files):
/// the transform from frame i−1 to frame i is
///     ^{i−1}T_i = RotX(α_i) · TransX(a_i) · RotZ(θ_i) · TransZ(d_i),
/// with the joint value q_i (plus the joint's offset) added to θ_i (revolute) or d_i (prismatic).
/// For the PSM the first three joints (yaw, pitch, insertion) meet at the remote centre of motion,
/// the chain's base origin, so the shaft always passes through it.
namespace trocar {

struct DhJoint {
  std::string name;
  double alpha = 0.0, a = 0.0, theta = 0.0, d = 0.0;  ///< rad, m, rad, m
  bool prismatic = false;
  double offset = 0.0;                  ///< added to the joint value (rad or m)
  double q_min = -1e9, q_max = 1e9;     ///< joint limits (rad or m)
};

class DhChain {
 public:
  DhChain() = default;
  /// `T_last_tip`: a fixed transform after the last joint (the dVRK's `tooltip_offset`).
  DhChain(std::vector<DhJoint> joints, const Pose3& T_last_tip = Pose3::Identity());

  [[nodiscard]] const std::vector<DhJoint>& joints() const noexcept { return joints_; }
  [[nodiscard]] std::size_t size() const noexcept { return joints_.size(); }
  [[nodiscard]] const Pose3& T_last_tip() const noexcept { return T_last_tip_; }

  /// Pose of joint k's frame in the base frame (k = 1 … size(); frame 0 is the base), for the
  /// joint values q (q.size() == size()).
  [[nodiscard]] Pose3 T_base_frame(const std::vector<double>& q, std::size_t k) const;
  /// Pose of the tip (the last frame, then T_last_tip) in the base frame.
  [[nodiscard]] Pose3 T_base_tip(const std::vector<double>& q) const;
  /// The index of the first joint whose value is outside its limits, or size() when none.
  [[nodiscard]] std::size_t FirstOutOfLimits(const std::vector<double>& q) const;

  /// One joint's transform ^{i−1}T_i for the joint value q.
  [[nodiscard]] static Pose3 JointTransform(const DhJoint& j, double q);

 private:
  std::vector<DhJoint> joints_;
  Pose3 T_last_tip_ = Pose3::Identity();
};

}  // namespace trocar
