#pragma once

#include <cstddef>
#include <vector>

#include "trocar/common/segment.hpp"
#include "trocar/common/types.hpp"

namespace trocar::mapping {

/// A tracked laparoscopic instrument: a rod from its trocar (RCM) to its tip.
struct InstrumentTrack {
  int id = 0;
  Vec3 rcm_W = Vec3::Zero();
  Vec3 tip_W = Vec3::Zero();
  double radius_m = 0.0025;
  Vec3 tip_velocity_W = Vec3::Zero();
  double stamp_s = 0.0;  ///< Time of the measurement.

  /// The part inside the body: the capsule from the RCM to the tip.
  [[nodiscard]] Capsule capsule() const { return {{rcm_W, tip_W}, radius_m}; }
};

struct InstrumentTracksParams {
  double timeout_s = 0.25;     ///< A track not refreshed for this long expires. > 0.
  std::size_t max_tracks = 8;  ///< Capacity reserved at construction.
};

/// The tracked instruments of the world model, updated at any rate (perception, a robot's
/// kinematics). Expire() drops and reports the tracks not refreshed within the timeout. No
/// allocation after construction while at most max_tracks are tracked. Not thread-safe.
class InstrumentTracks {
 public:
  explicit InstrumentTracks(const InstrumentTracksParams& params = {});

  /// Inserts or refreshes the track with `track.id`. An update older than the one held is ignored
  /// (returns false), so late messages cannot move an instrument back in time; false also when
  /// the capacity is full.
  bool Update(const InstrumentTrack& track);

  /// Removes the tracks whose stamp is older than now − timeout; appends their ids to *expired
  /// (which the caller reserves). Returns how many expired.
  std::size_t Expire(double now_s, std::vector<int>* expired);

  [[nodiscard]] const std::vector<InstrumentTrack>& tracks() const { return tracks_; }
  /// The capsules of all live tracks, into *out (cleared first).
  void Capsules(std::vector<Capsule>* out) const;

 private:
  InstrumentTracksParams params_;
  std::vector<InstrumentTrack> tracks_;
};

}  // namespace trocar::mapping
