#include "trocar/common/dh_chain.hpp"

#include <utility>

#include "trocar/common/assert.hpp"

namespace trocar {

DhChain::DhChain(std::vector<DhJoint> joints, const Pose3& T_last_tip)
    : joints_(std::move(joints)), T_last_tip_(T_last_tip) {}

Pose3 DhChain::JointTransform(const DhJoint& j, double q) {
  const double theta = j.theta + (j.prismatic ? 0.0 : q + j.offset);
  const double d = j.d + (j.prismatic ? q + j.offset : 0.0);
  Pose3 T = Pose3::Identity();
  T.rotate(Eigen::AngleAxisd(j.alpha, Vec3::UnitX()));
  T.translate(Vec3(j.a, 0.0, 0.0));
  T.rotate(Eigen::AngleAxisd(theta, Vec3::UnitZ()));
  T.translate(Vec3(0.0, 0.0, d));
  return T;
}

Pose3 DhChain::T_base_frame(const std::vector<double>& q, std::size_t k) const {
  TROCAR_DEMAND(q.size() == joints_.size() && k <= joints_.size());
  Pose3 T = Pose3::Identity();
  for (std::size_t i = 0; i < k; ++i) T = T * JointTransform(joints_[i], q[i]);
  return T;
}

Pose3 DhChain::T_base_tip(const std::vector<double>& q) const {
  return T_base_frame(q, joints_.size()) * T_last_tip_;
}

std::size_t DhChain::FirstOutOfLimits(const std::vector<double>& q) const {
  TROCAR_DEMAND(q.size() == joints_.size());
  for (std::size_t i = 0; i < q.size(); ++i) {
    if (!(q[i] >= joints_[i].q_min && q[i] <= joints_[i].q_max)) return i;
  }
  return joints_.size();
}

}  // namespace trocar
