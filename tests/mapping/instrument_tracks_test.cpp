#include "trocar/mapping/instrument_tracks.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <random>

#include "trocar/common/status.hpp"

namespace trocar::mapping {
namespace {

InstrumentTrack Track(int id, double stamp, double x = 0.0) {
  InstrumentTrack t;
  t.id = id;
  t.rcm_W = Vec3(x, 0, 0);
  t.tip_W = Vec3(x, 0, 0.1);
  t.stamp_s = stamp;
  return t;
}

TEST(InstrumentTracks, UpdatesLosesDropsAndExpires) {
  InstrumentTracks tracks({.timeout_s = 0.2, .max_tracks = 2, .drop_after_s = 1.0});
  EXPECT_TRUE(tracks.Update(Track(1, 0.0)));
  EXPECT_TRUE(tracks.Update(Track(2, 0.1)));
  EXPECT_FALSE(tracks.Update(Track(3, 0.1)));          // capacity
  EXPECT_TRUE(tracks.Update(Track(1, 0.15, 0.01)));    // refresh moves it
  EXPECT_FALSE(tracks.Update(Track(1, 0.05, 0.02)));   // late message ignored
  EXPECT_DOUBLE_EQ(tracks.tracks()[0].rcm_W.x(), 0.01);
  // 0.32 s: track 2 (measured at 0.1) is lost, track 1 (0.15) is not yet.
  tracks.Coast(0.32);
  EXPECT_EQ(tracks.tracks().size(), 2u);
  EXPECT_DOUBLE_EQ(tracks.tracks()[0].lost_s, 0.0);
  EXPECT_NEAR(tracks.tracks()[1].lost_s, 0.22, 1e-15);
  EXPECT_NEAR(tracks.tracks()[1].radius_m, 0.0025 + std::min(0.08 * 0.22, 0.01), 1e-15);  // grown at lost_speed, capped
  EXPECT_DOUBLE_EQ(tracks.measured()[1].radius_m, 0.0025);                  // the measurement kept
  std::vector<int> expired;
  expired.reserve(8);
  EXPECT_EQ(tracks.Expire(0.32, &expired), 0u);  // lost, not forgotten
  // Seen again: measured, not lost.
  EXPECT_TRUE(tracks.Update(Track(2, 0.4, 0.03)));
  tracks.Coast(0.4);
  EXPECT_DOUBLE_EQ(tracks.tracks()[1].lost_s, 0.0);
  EXPECT_DOUBLE_EQ(tracks.tracks()[1].radius_m, 0.0025);
  std::vector<Capsule> caps;
  tracks.Capsules(&caps);
  ASSERT_EQ(caps.size(), 2u);
  EXPECT_TRUE(caps[0].axis.b.isApprox(Vec3(0.01, 0, 0.1)));
  // Dropped by id (seen through); expired only after timeout + drop_after_s unseen.
  EXPECT_TRUE(tracks.Drop(1));
  EXPECT_FALSE(tracks.Drop(1));
  EXPECT_EQ(tracks.Expire(1.59, &expired), 0u);
  EXPECT_EQ(tracks.Expire(1.61, &expired), 1u);
  ASSERT_EQ(expired.size(), 1u);
  EXPECT_EQ(expired[0], 2);
  EXPECT_TRUE(tracks.tracks().empty());
  EXPECT_TRUE(tracks.measured().empty());
  EXPECT_THROW(InstrumentTracks({.timeout_s = 0.0}), Error);
  EXPECT_THROW(InstrumentTracks({.lost_speed_mps = -1.0}), Error);
  EXPECT_THROW(InstrumentTracks({.drop_after_s = 0.0}), Error);
}

// Property over 2,000 seeded cases: an instrument that, after it was last seen, moves with its
// last velocity plus any deviation of at most lost_speed_mps (piecewise random, 10 ms steps)
// stays inside its predicted, grown capsule while the prediction and the growth run (t ≤
// max_prediction_s, growth below its cap); the rod keeps its trocar; after max_prediction_s the
// tip stops and the growth is capped.
TEST(InstrumentTracks, ALostInstrumentStaysInsideItsPredictedCapsule) {
  std::mt19937 rng(20261217);
  std::uniform_real_distribution<double> x(-0.05, 0.05), v(-0.06, 0.06), unit(-1.0, 1.0), when(0.0, 1.0);
  const InstrumentTracksParams p{.timeout_s = 0.25, .max_prediction_s = 0.5, .lost_speed_mps = 0.08, .max_growth_m = 0.04};
  int inside = 0, cases = 0;
  for (int k = 0; k < 2000; ++k) {
    InstrumentTrack m;
    m.rcm_W = Vec3(x(rng), x(rng), 0.12);
    m.tip_W = Vec3(x(rng), x(rng), 0.02);
    m.tip_velocity_W = Vec3(v(rng), v(rng), v(rng));
    m.radius_m = 0.003;
    const double horizon = 0.5 * when(rng);  // lost_speed × 0.5 s = 4 cm: within the cap
    Vec3 truth = m.tip_W;
    Vec3 deviation = Vec3::Zero();
    for (double t = 0.0; t < horizon; t += 0.01) {
      Vec3 d(unit(rng), unit(rng), unit(rng));
      if (d.norm() > 1.0) d.normalize();
      deviation = d * p.lost_speed_mps;
      truth += (m.tip_velocity_W + deviation) * std::min(0.01, horizon - t);
    }
    const InstrumentTrack pred = PredictLost(m, horizon, p);
    ASSERT_TRUE(pred.rcm_W.isApprox(m.rcm_W));
    ASSERT_NEAR((pred.tip_W - (m.tip_W + m.tip_velocity_W * horizon)).norm(), 0.0, 1e-15);
    ASSERT_NEAR(pred.radius_m, m.radius_m + p.lost_speed_mps * horizon, 1e-15);
    ++cases;
    // The true tip's centre is within the growth of the predicted tip: inside the grown capsule.
    inside += (truth - pred.tip_W).norm() <= pred.radius_m - m.radius_m + 1e-12;
  }
  EXPECT_EQ(inside, cases);
  InstrumentTrack m;
  m.tip_velocity_W = Vec3(0.1, 0.0, 0.0);
  const InstrumentTrack late = PredictLost(m, 3.0, p);
  EXPECT_NEAR(late.tip_W.x(), 0.05, 1e-15);                // 0.5 s of prediction, then it stays
  EXPECT_NEAR(late.radius_m, m.radius_m + 0.04, 1e-15);    // the growth capped
  m.tip_velocity_W = Vec3::Constant(NAN);                  // no velocity yet: it stays where seen
  EXPECT_TRUE(PredictLost(m, 0.3, p).tip_W.isApprox(m.tip_W));
}

}  // namespace
}  // namespace trocar::mapping
