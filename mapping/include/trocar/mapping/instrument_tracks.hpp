#pragma once

#include <cmath>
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
  double stamp_s = 0.0;  ///< Time of the measurement (of a lost track: of its last one).
  /// How long the track has gone unseen (0: measured). A lost track's tip and radius are its
  /// prediction (InstrumentTracks::Coast), not a measurement.
  double lost_s = 0.0;
  /// A partial sighting (the shaft's continuation beyond its visible end hidden behind something
  /// nearer, or out of the image) keeps the tip of the last whole one, `hidden_tip_W`, seen at
  /// `hidden_since_s`: tip_W is then placed along the measured axis at the deeper of that tip and
  /// the visible end, plus how far the instrument could have moved since (control::WorldModel,
  /// "partial sightings"). `tip_hidden` false: the whole instrument was seen.
  bool tip_hidden = false;
  Vec3 hidden_tip_W = Vec3::Zero();
  double hidden_since_s = 0.0;
  /// The visible end of the last sighting (tip_W before any carried tip): the tip velocity and
  /// the innovation are of it, not of a hidden tip's growth.
  Vec3 seen_tip_W = Vec3::Zero();

  /// The part inside the body: the capsule from the RCM to the tip.
  [[nodiscard]] Capsule capsule() const { return {{rcm_W, tip_W}, radius_m}; }
};

struct InstrumentTracksParams {
  /// A track not refreshed for this long is lost: from then on it is predicted and grown (Coast),
  /// not forgotten. > 0.
  double timeout_s = 0.25;
  std::size_t max_tracks = 8;  ///< Capacity reserved at construction.
  /// A lost track's tip follows its last velocity for at most this long (then it stays), pivoting
  /// about its trocar (the insertion depth follows the velocity too). ≥ 0.
  double max_prediction_s = 0.5;
  /// How far a lost instrument may have strayed from its prediction, per second lost: its capsule
  /// grows by this × the time since it was last seen (the speed bound of the instruments the
  /// scenario generator draws, and a brisk surgeon's: 8 cm/s). ≥ 0.
  double lost_speed_mps = 0.08;
  /// The growth stops at this: a lost track is not allowed to swallow the workspace (it is dropped
  /// when the camera sees through where it is predicted, InstrumentTracks::Drop); 2 cm left a
  /// ghost beside the default demo's bladder whose barrier kicked the tool in contact. ≥ 0.
  double max_growth_m = 0.01;
  /// A track lost this long is dropped (Expire); infinity (the default): only when seen through. > 0.
  double drop_after_s = INFINITY;
};

/// The predicted track of `measured` (its last measurement) `lost_s` after it: the tip moved on
/// by its last velocity for min(lost_s, max_prediction_s) about the trocar (the rod keeps passing
/// through rcm_W), the radius grown by min(lost_speed_mps · lost_s, max_growth_m).
[[nodiscard]] InstrumentTrack PredictLost(const InstrumentTrack& measured, double lost_s,
                                          const InstrumentTracksParams& params) noexcept;

/// The tracked instruments of the world model, updated at any rate (perception, a robot's
/// kinematics). A track not refreshed within the timeout is lost, not forgotten: Coast() predicts
/// it and grows its capsule until it is seen again (Update), shown to have left (Drop), or lost
/// for drop_after_s (Expire). No allocation after construction while at most max_tracks are
/// tracked. Not thread-safe.
class InstrumentTracks {
 public:
  explicit InstrumentTracks(const InstrumentTracksParams& params = {});

  /// Inserts or refreshes the track with `track.id` (a measurement: lost_s is set to 0). An update
  /// older than the one held is ignored (returns false), so late messages cannot move an
  /// instrument back in time; false also when the capacity is full.
  bool Update(const InstrumentTrack& track);

  /// At `now_s`: every track not refreshed within the timeout becomes its prediction
  /// (PredictLost from its last measurement).
  void Coast(double now_s);

  /// Drops the track `id` (the camera shows it is not where it is predicted); false if unknown.
  bool Drop(int id);

  /// Removes the tracks lost for longer than drop_after_s (a measurement older than now −
  /// timeout − drop_after_s); appends their ids to *expired (which the caller reserves). Returns
  /// how many expired.
  std::size_t Expire(double now_s, std::vector<int>* expired);

  /// The tracks as the planners see them: measured, or predicted while lost.
  [[nodiscard]] const std::vector<InstrumentTrack>& tracks() const { return tracks_; }
  /// Their last measurements, in the same order (what a resumed run restores, and what velocities
  /// are estimated from).
  [[nodiscard]] const std::vector<InstrumentTrack>& measured() const { return measured_; }
  /// The capsules of all live tracks, into *out (cleared first).
  void Capsules(std::vector<Capsule>* out) const;

 private:
  InstrumentTracksParams params_;
  std::vector<InstrumentTrack> tracks_, measured_;
};

}  // namespace trocar::mapping
