#include "trocar/mapping/depth_map.hpp"

#include <gtest/gtest.h>

#include <numbers>

#include "trocar/common/status.hpp"

namespace trocar::mapping {
namespace {

constexpr double kPi = std::numbers::pi;

TEST(DepthMapSpec, RejectsBadGrids) {
  DepthMapSpec s;
  s.n_theta = 0;
  EXPECT_THROW(DepthMap{s}, Error);
  s = {};
  s.n_phi = -3;
  EXPECT_THROW(DepthMap{s}, Error);
  s = {};
  s.axis_W = Vec3::Zero();
  try {
    DepthMap{s};
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("axis"), std::string::npos);
  }
  s = {};
  s.theta_max_rad = 4.0;
  EXPECT_THROW(DepthMap{s}, Error);
  s = {};
  s.r_max_m = 0.0;
  EXPECT_THROW(DepthMap{s}, Error);
}

// Case: DESIGN.md's cell centres and directions.
TEST(DepthMap, CellCentresFollowTheDesign) {
  DepthMapSpec s;
  s.rcm_W = Vec3(0.1, 0.2, 0.3);
  s.axis_W = Vec3(0, 0, -1);
  s.theta_max_rad = kPi / 3;
  s.n_theta = 10;
  s.n_phi = 8;
  const DepthMap m(s);
  EXPECT_DOUBLE_EQ(m.ThetaCentre(0), 0.5 * (kPi / 3) / 10);
  EXPECT_DOUBLE_EQ(m.PhiCentre(7), 7.5 * 2 * kPi / 8);
  const RcmFrame f(s.rcm_W, s.axis_W);
  EXPECT_TRUE(m.Direction_W(3, 5).isApprox(f.Direction_W(m.ThetaCentre(3), m.PhiCentre(5)), 1e-15));
  EXPECT_EQ(m.at(9, 7), static_cast<float>(s.r_max_m));
}

// Case: conservative lookup is the minimum of the surrounding cells; collision test and window.
TEST(DepthMap, ConservativeLookupAndWindow) {
  DepthMapSpec s;
  s.n_theta = 9;
  s.n_phi = 12;
  s.theta_max_rad = kPi / 2;
  s.r_max_m = 0.2;
  DepthMap m(s);
  m.at(4, 3) = 0.05f;  // one shallow cell
  const double th = m.ThetaCentre(4) + 0.3 * (m.ThetaCentre(5) - m.ThetaCentre(4));
  const double ph = m.PhiCentre(3) + 0.6 * (m.PhiCentre(4) - m.PhiCentre(3));
  EXPECT_FLOAT_EQ(*m.ConservativeDepth(th, ph), 0.05f);          // in its stencil
  EXPECT_FLOAT_EQ(*m.ConservativeDepth(m.ThetaCentre(6), ph), 0.2f);  // outside it
  EXPECT_FALSE(m.ConservativeDepth(kPi / 2 + 0.01, 0.0).has_value());
  // Near the pole every cell of the first ring counts.
  m.at(0, 11) = 0.07f;
  EXPECT_FLOAT_EQ(*m.ConservativeDepth(0.1 * m.ThetaCentre(0), 1.0), 0.07f);
  // Collision test of control points.
  const RcmFrame f(s.rcm_W, s.axis_W);
  EXPECT_FALSE(m.IsCollisionFree(f.ConfigToTip_W({th, ph, 0.06})));
  EXPECT_TRUE(m.IsCollisionFree(f.ConfigToTip_W({th, ph, 0.04})));
  EXPECT_FALSE(m.IsCollisionFree(s.rcm_W));                          // at the RCM
  EXPECT_FALSE(m.IsCollisionFree(f.ConfigToTip_W({2.0, 0.0, 0.01})));  // outside the cone
  // The window DM^k around a control point wraps in φ.
  std::vector<float> w;
  ASSERT_TRUE(m.Window(f.ConfigToTip_W({m.ThetaCentre(4), m.PhiCentre(0), 0.1}), 1, 1, &w));
  ASSERT_EQ(w.size(), 9u);
  m.at(4, 11) = 0.01f;
  ASSERT_TRUE(m.Window(f.ConfigToTip_W({m.ThetaCentre(4), m.PhiCentre(0), 0.1}), 1, 1, &w));
  EXPECT_FLOAT_EQ(w[3], 0.01f);  // row 4, column 11 (left of column 0)
}

}  // namespace
}  // namespace trocar::mapping
