#include "trocar/mapping/instrument_tracks.hpp"

#include <algorithm>

#include "trocar/common/assert.hpp"

namespace trocar::mapping {

InstrumentTrack PredictLost(const InstrumentTrack& m, double lost_s, const InstrumentTracksParams& p) noexcept {
  InstrumentTrack t = m;
  t.lost_s = std::max(lost_s, 0.0);
  const Vec3 v = m.tip_velocity_W.allFinite() ? m.tip_velocity_W : Vec3::Zero();
  // The rod stays from rcm_W to the moved tip: it pivots about its trocar, and the insertion
  // follows the velocity's component along the shaft.
  t.tip_W = m.tip_W + v * std::min(t.lost_s, p.max_prediction_s);
  t.radius_m = m.radius_m + std::min(p.lost_speed_mps * t.lost_s, p.max_growth_m);
  return t;
}

InstrumentTracks::InstrumentTracks(const InstrumentTracksParams& params) : params_(params) {
  TROCAR_PARAM_UNLESS(params.timeout_s > 0.0 && std::isfinite(params.timeout_s), "InstrumentTracksParams.timeout_s",
                      params.timeout_s, "must be > 0");
  TROCAR_PARAM_UNLESS(params.max_tracks > 0, "InstrumentTracksParams.max_tracks", params.max_tracks, "must be > 0");
  TROCAR_PARAM_UNLESS(params.max_prediction_s >= 0.0 && std::isfinite(params.max_prediction_s),
                      "InstrumentTracksParams.max_prediction_s", params.max_prediction_s, "must be >= 0");
  TROCAR_PARAM_UNLESS(params.lost_speed_mps >= 0.0 && std::isfinite(params.lost_speed_mps),
                      "InstrumentTracksParams.lost_speed_mps", params.lost_speed_mps, "must be >= 0");
  TROCAR_PARAM_UNLESS(params.max_growth_m >= 0.0 && std::isfinite(params.max_growth_m),
                      "InstrumentTracksParams.max_growth_m", params.max_growth_m, "must be >= 0");
  TROCAR_PARAM_UNLESS(params.drop_after_s > 0.0, "InstrumentTracksParams.drop_after_s", params.drop_after_s,
                      "must be > 0");
  tracks_.reserve(params.max_tracks);
  measured_.reserve(params.max_tracks);
}

bool InstrumentTracks::Update(const InstrumentTrack& track) {
  for (std::size_t i = 0; i < measured_.size(); ++i) {
    if (measured_[i].id != track.id) continue;
    if (track.stamp_s < measured_[i].stamp_s) return false;
    measured_[i] = tracks_[i] = track;
    measured_[i].lost_s = tracks_[i].lost_s = 0.0;
    return true;
  }
  if (tracks_.size() >= params_.max_tracks) return false;
  tracks_.push_back(track);
  measured_.push_back(track);
  tracks_.back().lost_s = measured_.back().lost_s = 0.0;
  return true;
}

void InstrumentTracks::Coast(double now_s) {
  for (std::size_t i = 0; i < measured_.size(); ++i) {
    const double unseen = now_s - measured_[i].stamp_s;
    if (unseen > params_.timeout_s) tracks_[i] = PredictLost(measured_[i], unseen, params_);
  }
}

bool InstrumentTracks::Drop(int id) {
  for (std::size_t i = 0; i < measured_.size(); ++i) {
    if (measured_[i].id != id) continue;
    measured_.erase(measured_.begin() + static_cast<std::ptrdiff_t>(i));
    tracks_.erase(tracks_.begin() + static_cast<std::ptrdiff_t>(i));
    return true;
  }
  return false;
}

std::size_t InstrumentTracks::Expire(double now_s, std::vector<int>* expired) {
  std::size_t n = 0;
  for (std::size_t i = measured_.size(); i-- > 0;) {
    if (!(now_s - measured_[i].stamp_s > params_.timeout_s + params_.drop_after_s)) continue;
    if (expired != nullptr) expired->push_back(measured_[i].id);
    ++n;
    measured_.erase(measured_.begin() + static_cast<std::ptrdiff_t>(i));
    tracks_.erase(tracks_.begin() + static_cast<std::ptrdiff_t>(i));
  }
  if (expired != nullptr) std::reverse(expired->end() - static_cast<std::ptrdiff_t>(n), expired->end());
  return n;
}

void InstrumentTracks::Capsules(std::vector<Capsule>* out) const {
  out->clear();
  for (const InstrumentTrack& t : tracks_) out->push_back(t.capsule());
}

}  // namespace trocar::mapping
