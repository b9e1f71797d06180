#include "trocar/mapping/instrument_tracks.hpp"

#include <algorithm>

#include "trocar/common/assert.hpp"

namespace trocar::mapping {

InstrumentTracks::InstrumentTracks(const InstrumentTracksParams& params) : params_(params) {
  TROCAR_PARAM_UNLESS(params.timeout_s > 0.0 && std::isfinite(params.timeout_s), "InstrumentTracksParams.timeout_s",
                      params.timeout_s, "must be > 0");
  TROCAR_PARAM_UNLESS(params.max_tracks > 0, "InstrumentTracksParams.max_tracks", params.max_tracks, "must be > 0");
  tracks_.reserve(params.max_tracks);
}

bool InstrumentTracks::Update(const InstrumentTrack& track) {
  for (InstrumentTrack& t : tracks_) {
    if (t.id != track.id) continue;
    if (track.stamp_s < t.stamp_s) return false;
    t = track;
    return true;
  }
  if (tracks_.size() >= params_.max_tracks) return false;
  tracks_.push_back(track);
  return true;
}

std::size_t InstrumentTracks::Expire(double now_s, std::vector<int>* expired) {
  std::size_t n = 0;
  const auto stale = [&](const InstrumentTrack& t) { return now_s - t.stamp_s > params_.timeout_s; };
  for (const InstrumentTrack& t : tracks_) {
    if (stale(t)) {
      if (expired != nullptr) expired->push_back(t.id);
      ++n;
    }
  }
  tracks_.erase(std::remove_if(tracks_.begin(), tracks_.end(), stale), tracks_.end());
  return n;
}

void InstrumentTracks::Capsules(std::vector<Capsule>* out) const {
  out->clear();
  for (const InstrumentTrack& t : tracks_) out->push_back(t.capsule());
}

}  // namespace trocar::mapping
