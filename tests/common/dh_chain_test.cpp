// Forward kinematics in the modified DH convention against the textbook matrix (Craig, eq. 3.6),
// written out element by element here, over seeded random chains and joint values.
#include <gtest/gtest.h>

#include <random>

#include "trocar/common/dh_chain.hpp"

namespace trocar {
namespace {

Eigen::Matrix4d Craig(double alpha, double a, double theta, double d) {
  const double ca = std::cos(alpha), sa = std::sin(alpha), ct = std::cos(theta), st = std::sin(theta);
  Eigen::Matrix4d T;
  T << ct, -st, 0, a,
       st * ca, ct * ca, -sa, -sa * d,
       st * sa, ct * sa, ca, ca * d,
       0, 0, 0, 1;
  return T;
}

TEST(DhChain, MatchesTheTextbookMatrixOnRandomChains) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> ang(-3.1, 3.1), len(-0.3, 0.3);
  for (int trial = 0; trial < 200; ++trial) {
    std::vector<DhJoint> joints(1 + trial % 7);
    std::vector<double> q;
    for (auto& j : joints) {
      j = {"j", ang(rng), len(rng), ang(rng), len(rng), rng() % 2 == 0, len(rng), -1e9, 1e9};
      q.push_back(j.prismatic ? len(rng) : ang(rng));
    }
    Pose3 tip = Pose3::Identity();
    tip.linear() = Eigen::AngleAxisd(ang(rng), Vec3(len(rng), len(rng), 1).normalized()).toRotationMatrix();
    tip.translation() = Vec3(len(rng), len(rng), len(rng));
    const DhChain chain(joints, tip);
    Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
    for (std::size_t i = 0; i < joints.size(); ++i) {
      const DhJoint& j = joints[i];
      T = T * Craig(j.alpha, j.a, j.theta + (j.prismatic ? 0 : q[i] + j.offset), j.d + (j.prismatic ? q[i] + j.offset : 0));
      EXPECT_LT((chain.T_base_frame(q, i + 1).matrix() - T).cwiseAbs().maxCoeff(), 1e-12) << trial << " frame " << i + 1;
    }
    EXPECT_LT((chain.T_base_tip(q).matrix() - T * tip.matrix()).cwiseAbs().maxCoeff(), 1e-12) << trial;
  }
}

TEST(DhChain, ReportsTheFirstJointOutOfItsLimits) {
  DhJoint a{"a", 0, 0, 0, 0, false, 0, -1.0, 1.0}, b{"b", 0, 0, 0, 0, true, 0, 0.0, 0.2};
  const DhChain chain({a, b});
  EXPECT_EQ(chain.FirstOutOfLimits({0.5, 0.1}), 2u);
  EXPECT_EQ(chain.FirstOutOfLimits({0.5, 0.3}), 1u);
  EXPECT_EQ(chain.FirstOutOfLimits({-1.5, 0.3}), 0u);
  EXPECT_EQ(chain.FirstOutOfLimits({std::nan(""), 0.1}), 0u);
}

}  // namespace
}  // namespace trocar
