#include "trocar/mapping/instrument_tracks.hpp"

#include <gtest/gtest.h>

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

TEST(InstrumentTracks, UpdatesExpiresAndReports) {
  InstrumentTracks tracks({.timeout_s = 0.2, .max_tracks = 2});
  EXPECT_TRUE(tracks.Update(Track(1, 0.0)));
  EXPECT_TRUE(tracks.Update(Track(2, 0.1)));
  EXPECT_FALSE(tracks.Update(Track(3, 0.1)));          // capacity
  EXPECT_TRUE(tracks.Update(Track(1, 0.15, 0.01)));    // refresh moves it
  EXPECT_FALSE(tracks.Update(Track(1, 0.05, 0.02)));   // late message ignored
  EXPECT_DOUBLE_EQ(tracks.tracks()[0].rcm_W.x(), 0.01);
  std::vector<int> expired;
  expired.reserve(8);
  EXPECT_EQ(tracks.Expire(0.32, &expired), 1u);  // track 2: 0.22 s old
  ASSERT_EQ(expired.size(), 1u);
  EXPECT_EQ(expired[0], 2);
  EXPECT_EQ(tracks.tracks().size(), 1u);
  std::vector<Capsule> caps;
  tracks.Capsules(&caps);
  ASSERT_EQ(caps.size(), 1u);
  EXPECT_TRUE(caps[0].axis.b.isApprox(Vec3(0.01, 0, 0.1)));
  EXPECT_EQ(tracks.Expire(10.0, &expired), 1u);
  EXPECT_TRUE(tracks.tracks().empty());
  EXPECT_THROW(InstrumentTracks({.timeout_s = 0.0}), Error);
}

}  // namespace
}  // namespace trocar::mapping
