// Motion figures (runtime/motion_quality.hpp) against analytic trajectories.
#include "trocar/runtime/motion_quality.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

namespace trocar::runtime {
namespace {

using control::TaskState;
using control::TrajectorySample;

// p(t) = j t³ / 6 along x for t in [0, T] at `rate` Hz: speed j T² / 2, acceleration j T, jerk j.
std::vector<TrajectorySample> ConstantJerk(double j, double T, double rate, TaskState s = TaskState::kAppro) {
  std::vector<TrajectorySample> v;
  for (int k = 0; k <= static_cast<int>(std::lround(T * rate)); ++k) {
    const double t = k / rate;
    v.push_back({t, Vec3(j * t * t * t / 6.0, 0, 0), s, Status::kOk});
  }
  return v;
}

TEST(MotionQuality, DerivativesOfAConstantJerkTrajectory) {
  for (double rate : {200.0, 20.0}) {
    const DerivativePeaks d = MeasureDerivatives(ConstantJerk(2.0, 1.5, rate));
    const double h = 1.0 / rate;
    // Differences at spacing h: speed at the last midpoint j (T − h/2)² / 2 + j h² / 24, acceleration
    // at T − h: j (T − h), jerk exactly j.
    EXPECT_NEAR(d.path_m, 2.0 * std::pow(1.5, 3) / 6.0, 1e-12);
    EXPECT_NEAR(d.speed_mps, 2.0 * std::pow(1.5 - h / 2, 2) / 2 + 2.0 * h * h / 24, 1e-9) << rate;
    EXPECT_NEAR(d.acceleration_mps2, 2.0 * (1.5 - h), 1e-7) << rate;
    EXPECT_NEAR(d.jerk_mps3, 2.0, 1e-4) << rate;
  }
}

TEST(MotionQuality, PathRatioChatterAndContactSpeed) {
  // Start → approach → push → approach → safe, each a straight line at 5 cm/s: ratio 1, no chatter.
  const Vec3 start(0, 0, 0.1), approach(0.05, 0, 0.1), push(0.05, 0, 0.09), safe(0, 0, 0.1);
  std::vector<TrajectorySample> s;
  double t = 0.0;
  const auto leg = [&](const Vec3& a, const Vec3& b, TaskState state) {
    const double T = (b - a).norm() / 0.05;
    for (int k = 0; k < static_cast<int>(std::lround(T * 200)); ++k) {
      s.push_back({t, a + (b - a) * (k / (T * 200)), state, Status::kOk});
      t += 0.005;
    }
  };
  s.push_back({t, start, TaskState::kIdle, Status::kOk});
  t += 0.005;
  leg(start, approach, TaskState::kAppro);
  leg(approach, push, TaskState::kPush);
  leg(push, approach, TaskState::kRelease);
  leg(approach, safe, TaskState::kDepart);
  s.push_back({t, safe, TaskState::kDepart, Status::kOk});
  const MotionQuality q = MeasureMotion(s, s, start, approach, push, safe);
  EXPECT_NEAR(q.nominal_path_m, 0.12, 1e-12);
  EXPECT_NEAR(q.reference_path_ratio, 1.0, 1e-9);
  EXPECT_NEAR(q.contact_peak_speed_mps, 0.05, 1e-9);
  // One reversal (push → release turns back; the other corners are 90° turns): 1 over 2.4 s of motion.
  EXPECT_NEAR(q.chatter_per_s, 1.0 / 2.4, 0.02);
  EXPECT_NEAR(q.time_in_state_s[static_cast<std::size_t>(TaskState::kAppro)], 1.0, 0.01);
  // A reference that oscillates ±1 mm at 5 Hz around a point: 10 reversals per second.
  std::vector<TrajectorySample> osc;
  for (int k = 0; k < 400; ++k) {
    const double tk = 0.005 * k;
    osc.push_back({tk, Vec3(0.001 * std::sin(2 * std::numbers::pi * 5 * tk), 0, 0), TaskState::kAppro, Status::kOk});
  }
  EXPECT_NEAR(MeasureMotion(osc, osc, Vec3::Zero(), Vec3::Zero(), Vec3::Zero(), Vec3::Zero()).chatter_per_s, 10.0, 1.0);
}

}  // namespace
}  // namespace trocar::runtime
