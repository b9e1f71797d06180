// The stereo extrinsics refinement against exactly known synthetic rigs: random scenes seen by a
// rig with a known R, t, matched with Gaussian noise and gross outliers, refined from a
// calibration corrupted by up to 3 degrees of rotation and 2 degrees of baseline direction.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "test_config.hpp"
#include "trocar/common/status.hpp"
#include "trocar/perception/extrinsics_refinement.hpp"

namespace trocar::perception {
namespace {

constexpr double kF = 520.0;  // working-resolution focal length of the SCARED pair, pixels

double AngleDeg(const Mat3& a, const Mat3& b) { return Eigen::AngleAxisd(a * b.transpose()).angle() * 180 / M_PI; }
double AngleDeg(const Vec3& a, const Vec3& b) { return std::atan2(a.cross(b).norm(), a.dot(b)) * 180 / M_PI; }

Mat3 RandomRotation(std::mt19937& rng, double max_deg) {
  std::normal_distribution<double> n(0.0, 1.0);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const Vec3 axis = Vec3(n(rng), n(rng), n(rng)).normalized();
  return Eigen::AngleAxisd(u(rng) * max_deg * M_PI / 180, axis).toRotationMatrix();
}

struct Scene {
  std::vector<Vec2> l, r;
};

/// `n` points over a ±30° field of view at depths in [z_near, z_far] (equal: a fronto-parallel
/// plane), seen through (R, t); noise σ px; a fraction of the right points replaced at random.
Scene Make(std::mt19937& rng, const Mat3& R, const Vec3& t, int n, double z_near, double z_far, double sigma_px,
           double outliers) {
  std::uniform_real_distribution<double> fov(-0.55, 0.55), z(z_near, z_far), u(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, sigma_px / kF);
  Scene s;
  while (static_cast<int>(s.l.size()) < n) {
    const Vec3 X = z(rng) * Vec3(fov(rng), 0.8 * fov(rng), 1.0);
    const Vec3 Y = R * X + t;
    Vec2 pl(X.x() / X.z(), X.y() / X.z()), pr(Y.x() / Y.z(), Y.y() / Y.z());
    if (std::abs(pr.x()) > 0.6) continue;  // outside the right image
    pl += Vec2(noise(rng), noise(rng));
    pr += Vec2(noise(rng), noise(rng));
    if (u(rng) < outliers) pr = Vec2(fov(rng), 0.8 * fov(rng));
    s.l.push_back(pl);
    s.r.push_back(pr);
  }
  return s;
}

// 200 seeded rigs: 4 mm baseline along −x turned by up to 5°, R up to 3° from identity; the
// calibration off by up to 3° (R) and 2° (baseline direction); 400 matches at 4–20 cm with
// 0.3 px noise and 10 % outliers. Tolerances: R within 0.15°, the baseline's direction within
// 1.5° whenever it was estimated (three times the 0.5° posterior std it must have to be
// estimated; the worst of the 200 is 0.88° with gcc, 1.09° with clang's arithmetic), and it
// is estimated in at least 90 % of these deep scenes; the
// median Sampson distance back to the noise (≤ 0.4 px; 0.3 px Gaussian noise in two views).
TEST(ExtrinsicsRefinement, RecoversTheRigFromACorruptedCalibration) {
  std::mt19937 rng(test::Seed());
  int estimated_t = 0;
  double worst_r = 0.0, worst_t = 0.0;
  const int kCases = 200;
  for (int i = 0; i < kCases; ++i) {
    SCOPED_TRACE(::testing::Message() << "case " << i);
    const Mat3 R = RandomRotation(rng, 3.0);
    const Vec3 t = RandomRotation(rng, 5.0) * Vec3(-0.004, 0, 0);
    const Scene s = Make(rng, R, t, 400, 0.04, 0.20, 0.3, 0.10);
    const Mat3 R0 = RandomRotation(rng, 3.0) * R;
    const Vec3 t0 = RandomRotation(rng, 2.0) * t;
    const ExtrinsicsRefinement e = RefineExtrinsics(s.l, s.r, R0, t0, kF);
    ASSERT_TRUE(e.valid);
    EXPECT_GE(e.inliers, 340);
    EXPECT_NEAR(e.t_right_left_m.norm(), 0.004, 1e-12);  // the length is the calibration's
    EXPECT_LT(AngleDeg(e.R_right_left, R), 0.15);
    worst_r = std::max(worst_r, AngleDeg(e.R_right_left, R));
    if (e.baseline_direction_estimated) {
      ++estimated_t;
      EXPECT_LT(AngleDeg(e.t_right_left_m, t), 1.5) << "posterior std " << e.baseline_direction_std_deg;
      worst_t = std::max(worst_t, AngleDeg(e.t_right_left_m, t));
    }
    EXPECT_LE(e.median_epipolar_after_px, 0.4);
    EXPECT_LT(e.median_epipolar_after_px, e.median_epipolar_before_px);
  }
  std::printf("%d rigs: R within %.3f deg; baseline direction estimated in %d, within %.3f deg\n", kCases, worst_r,
              estimated_t, worst_t);
  EXPECT_GE(estimated_t, 0.9 * kCases);
}

// A fronto-parallel plane cannot tell a pitch of the right camera from a baseline turned up or
// down (both shift every point by the same dy): the baseline's direction is then left as the
// calibration has it, and the rotation absorbs the difference so that the residual still vanishes.
TEST(ExtrinsicsRefinement, APlaneLeavesTheBaselineDirectionAlone) {
  std::mt19937 rng(test::Seed() + 1);
  for (int i = 0; i < 50; ++i) {
    SCOPED_TRACE(::testing::Message() << "case " << i);
    const Mat3 R = RandomRotation(rng, 3.0);
    const Vec3 t(-0.004, 0, 0);
    const Scene s = Make(rng, R, t, 400, 0.08, 0.08, 0.3, 0.05);
    const Mat3 R0 = RandomRotation(rng, 3.0) * R;
    const ExtrinsicsRefinement e = RefineExtrinsics(s.l, s.r, R0, RandomRotation(rng, 2.0) * t, kF);
    ASSERT_TRUE(e.valid);
    EXPECT_FALSE(e.baseline_direction_estimated) << "std " << e.baseline_direction_std_deg << " deg, H explains "
                                                 << e.homography_median_px;
    EXPECT_LT(e.baseline_direction_change_deg, 1e-9);
    EXPECT_LE(e.median_epipolar_after_px, 0.4);
  }
}

TEST(ExtrinsicsRefinement, TooFewMatchesOrMismatchedInputs) {
  std::mt19937 rng(test::Seed() + 2);
  const Scene s = Make(rng, Mat3::Identity(), Vec3(-0.004, 0, 0), 20, 0.05, 0.2, 0.3, 0.0);
  const ExtrinsicsRefinement e = RefineExtrinsics(s.l, s.r, Mat3::Identity(), Vec3(-0.004, 0, 0), kF);
  EXPECT_FALSE(e.valid);  // 20 < min_inliers
  EXPECT_EQ(e.R_right_left, Mat3::Identity());
  EXPECT_THROW((void)RefineExtrinsics(s.l, std::span(s.r).first(10), Mat3::Identity(), Vec3(-0.004, 0, 0), kF),
               ConfigError);
  EXPECT_THROW((void)RefineExtrinsics(s.l, s.r, Mat3::Identity(), Vec3::Zero(), kF), ConfigError);
}

}  // namespace
}  // namespace trocar::perception
