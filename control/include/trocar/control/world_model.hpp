#pragma once

#include <memory>
#include <mutex>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "trocar/common/camera.hpp"
#include "trocar/common/segment.hpp"
#include "trocar/control/world.hpp"
#include "trocar/mapping/instrument_tracks.hpp"
#include "trocar/mapping/raycast_scene.hpp"
#include "trocar/mapping/tissue_map.hpp"
#include "trocar/perception/segmentation.hpp"
#include "trocar/perception/stereo_depth.hpp"

namespace trocar::control {

struct WorldModelParams {
  perception::StereoDepthParams depth;
  /// The commanded tool (known from its arm) is always passed to the segmenter as a known tool
  /// (Segmenter::Segment's `known_C`): its pixels are left out when the colour blobs are judged,
  /// so that an instrument crossing it in the image is not dropped with it by the blob filter (the
  /// union of the two is a cross), and then fitted like any shaft (`fit_known_tools`, on here,
  /// off in the segmenter's own defaults) and recognised as the tool (IsCommandedOrKnown). Off,
  /// its pixels stay out of the fits too. docs/perception.md, "Known tools", has the suite
  /// figures of the ways tried.
  perception::SegmentationParams segmentation{.fit_known_tools = true};
  perception::RcmTrackerParams rcm_tracker;
  mapping::TissueMapParams map;
  mapping::RaycastSceneParams scene;
  mapping::InstrumentTracksParams tracks;
  /// A detected shaft whose visible axis lies within this of the commanded tool's rod (both ends)
  /// and within commanded_angle_rad of its direction is the commanded tool itself, not an
  /// obstacle. > 0.
  double commanded_distance_m = 0.012;
  double commanded_angle_rad = 0.2;
  /// Whatever its fitted direction, a detected shaft whose visible axis (both ends) lies within
  /// the contact distance of the commanded rod — the two radii plus this depth tolerance — is the
  /// commanded tool: two solid shafts cannot overlap, and the axis fitted to a partly visible or
  /// tissue-merged shaft can be off by 0.25–0.3 rad (measured in the bladder scenario), which the
  /// angle test above would take for a second instrument touching the tool. 2 mm: the stereo depth
  /// error on a shaft at 3–8 cm (a quarter pixel of disparity at the fast profile). ≥ 0.
  double commanded_overlap_tolerance_m = 0.002;
  /// Until an instrument's trocar is estimated (RcmTracker), its capsule reaches this far behind
  /// the visible base along its axis (the shaft continues out of view towards its trocar). ≥ 0.
  double unseen_shaft_m = 0.12;
  /// The trocar tracker's estimate is taken for a track's rcm_W only where it lies at least this
  /// far beyond one visible end along the axis: a trocar is in the abdominal wall, behind what the
  /// camera sees of its shaft. That end is then the base (the segmenter's guess, the end nearer
  /// the image border, is wrong for a shaft that crosses the view: in scene 12 of `trocar sim
  /// scenarios --n 50 --seed 9090` the capsule ran from the true trocar to the near visible end and
  /// left the rest of the shaft uncovered). The least-squares intersection of a near-still
  /// shaft's axes (near-parallel lines) can fall anywhere along the line: in scene 5 it fell 4 mm
  /// from a visible end, and the track, a 4 mm capsule there, took over the lost track of the
  /// whole instrument; such an estimate is not used. 1 cm: the tracked axis' error. ≥ 0.
  double min_trocar_behind_base_m = 0.01;
  /// A track's tip velocity (the planners' obstacle velocity: the DS layer's relative velocity,
  /// eqs. (7)–(9), and the DTR's collision risk, §II-B) is the difference of consecutive measured
  /// tips low-passed with this time constant (three frames at 20 Hz), then clipped to
  /// track_max_speed_mps (TrackVelocity). The raw difference of two 20 Hz tips is noise: the
  /// labelled end of a shaft moves by millimetres from frame to frame (wrist and jaws in and out
  /// of the label), 0.37 m/s in the default demo for an instrument moving at 3 cm/s, and the DS
  /// barrier met it as an instrument closing in. ≥ 0 (0: the raw difference, clipped).
  double track_velocity_time_constant_s = 0.15;
  /// The instruments' speed bound, as tracks.lost_speed_mps (the scenario generator's 8 cm/s, a
  /// brisk surgeon's). > 0 (infinity: unbounded).
  double track_max_speed_mps = 0.08;
  /// A measured track's capsule is widened by this × the tip's innovation, its distance from the
  /// previous measurement's prediction, at most tracks.max_growth_m (InnovationMargin): the track's
  /// position is known no better than it jumps. Needed with the low-passed velocity: the raw
  /// difference's noise, through the DS barrier's headway (barrier_headway_s × the obstacle's
  /// speed: 0.05 s × the jump / 0.05 s, i.e. the jump itself), was what had covered the tracks'
  /// position error; without a margin in its place, the low-passed velocity alone had 3 true
  /// collisions in 25 generated scenes (−1.1, −4.3, −7.0 mm, instruments drifting into the tool in
  /// Release and Depart), with it none (docs/control.md). ≥ 0 (0: no widening).
  double track_innovation_gain = 1.0;
  /// The map's hits are weighted by the depth's per-pixel confidence (TissueMap::Integrate's
  /// weights, TissueMapParams::min_hit_weight): a depth the matcher is unsure of (across a depth
  /// edge, weak texture) needs more frames to become an obstacle (docs/mapping.md, "Sensor
  /// model"). The runtime's loops turn it off for now (runtime::FrontEndOptions::refined_depth).
  bool weigh_map_by_confidence = true;
  /// Tissue points must be at least this far from every instrument capsule (the commanded one
  /// included) to enter the map: the edges of a shaft's depth bleed into the background. ≥ 0.
  double instrument_clearance_m = 0.003;
  /// Pixels within this of an instrument pixel (working resolution) do not enter the map either:
  /// stereo depth bleeds across an instrument's silhouette (a pixel of disparity error is
  /// centimetres of depth at 10 cm), and such points would be tissue floating in free space. ≥ 0.
  int instrument_dilation_px = 3;
  /// Flying pixels: a point whose 3 × 3 neighbourhood spans more than this fraction of its depth
  /// lies on a depth discontinuity (stereo interpolates across it, so the point floats between
  /// the two surfaces) and does not enter the map. A surface 80° from facing the camera spans
  /// ~4.4 % at 320 px across, so 5 % keeps every real slope short of grazing. > 0.
  double max_depth_spread = 0.05;
  /// The commanded tool's trocar, when known: a detected shaft whose axis line passes within
  /// commanded_trocar_distance_m + L·tan(commanded_trocar_angle_rad) of it (L: the trocar's
  /// distance along the axis behind the visible base; the axis of a short visible segment is off by
  /// up to ~0.12 rad in the bladder scenario), is the commanded tool: what identifies it in a
  /// recorded sequence, where the arm that held it is not the arm being planned for. Two trocars
  /// must then be more than ~0.15 rad apart seen from the instruments (ports are 5–8 cm apart, the
  /// instruments 10–15 cm inside). Unset: only the rod test above.
  std::optional<Vec3> commanded_trocar_W;
  double commanded_trocar_distance_m = 0.01;
  double commanded_trocar_angle_rad = 0.15;
  /// A lost track (mapping::InstrumentTracksParams: predicted and grown while unseen) is dropped
  /// when the depth image sees through both its predicted and its last measured rod (SeeRod): at
  /// least `seen_through_min_samples` of the rod's points (every 4 mm) see only surfaces more than
  /// `seen_through_tolerance_m` behind the rod within its radius + `seen_through_lateral_m`
  /// around it, and they are at least `seen_through_fraction` of the points whose depth is known
  /// and not in front of the rod (a rod hidden behind the commanded tool or tissue stays). 3 mm:
  /// above the stereo depth error on a shaft at 3–8 cm; 6 mm: the tracked rod's lateral error
  /// (its fitted axis and trocar; the tip seen 9 mm from the true one in the bladder scenario,
  /// mostly along the shaft).
  double seen_through_tolerance_m = 0.003;
  double seen_through_lateral_m = 0.006;
  int seen_through_min_samples = 3;
  double seen_through_fraction = 0.8;
  /// Partial sightings. A shaft seen only up to an occluder (it passes behind the commanded tool
  /// or another instrument) or up to the image border is not a shorter instrument: where the
  /// depth image does not see through the shaft's continuation — `partial_probe_m` along its
  /// axis, starting `partial_probe_gap_m` past the visible end (past the end's own pixels: the
  /// shaft's radius plus a millimetre) — the sighting is partial (SightingEndHidden), and its
  /// track's tip (CarryHiddenTip; under the same id, or taken over from a lost track it sees
  /// again) is the deeper of the last whole sighting's tip and the visible end, plus how far the
  /// instrument could have moved since its end was last seen: tracks.lost_speed_mps × that time,
  /// at most `partial_max_extension_m`. 2 cm: the wrist and jaws beyond a shaft's fitted end plus
  /// their labelling error. 3 cm: an instrument at its 8 cm/s bound covers it in 0.375 s, about
  /// the time a crossing instrument needs to pass under the commanded tool (in scene 30 of
  /// `trocar sim scenarios --n 50 --seed 9090` the true tip was 3.5 cm past the visible end after
  /// 0.4 s, inserting while it crossed; carrying only the last whole tip, capped at 1 cm, left
  /// it uncovered and the two touched, −0.7 mm); longer, a tip that stays hidden blocks more of
  /// the tool's way than it can reach. Probe and gap > 0; the extension ≥ 0.
  double partial_probe_m = 0.02;
  double partial_probe_gap_m = 0.005;
  double partial_max_extension_m = 0.03;
};

/// What the world model carries from frame to frame, for a run that stops and resumes: the map
/// (OctoMap full `.ot` bytes, log-odds included), the stereo self-check's state, the trocar
/// estimator's axes and the instrument tracks.
struct WorldModelState {
  std::string map_ot;
  perception::StereoDepthState depth;
  std::vector<perception::RcmTracker::Track> rcm_tracks;
  int rcm_next_id = 0;
  std::vector<mapping::InstrumentTrack> tracks;
  std::uint64_t version = 0;
};

/// Timings of one perceived frame, ms.
struct WorldModelTimings {
  double depth_ms = 0.0, segment_ms = 0.0, integrate_ms = 0.0, scene_ms = 0.0, total_ms = 0.0;
};

struct WorldModelReport {
  WorldModelTimings timings;
  std::size_t tissue_points = 0;
  std::size_t voxels_flipped = 0;
  std::size_t chunks_rebuilt = 0;
  int instruments_detected = 0;
  int commanded_detected = 0;  ///< Detections recognised as the commanded tool (dropped).
  int tracks = 0;              ///< Instrument tracks published (measured and lost).
  int lost_tracks = 0;         ///< Tracks unseen this frame beyond the timeout: predicted and grown.
  std::vector<int> dropped_tracks;  ///< Lost tracks the camera saw through, or saw again under another id, this frame.
  std::vector<int> expired_tracks;  ///< Lost for longer than the tracks' drop_after_s.
};

/// How a depth image sees a rod (a capsule): each of its axis points every `step_m` in front of
/// the camera and inside the image, over the pixels within the rod's radius + `lateral_m` of it
/// (at its depth): consistent if one shows a surface within the radius + `tolerance_m` of the
/// axis point's depth (something is there), else hidden if one shows a surface in front of it
/// (nothing known), else seen through (every surface is more than that behind: the rod is not
/// there). Points whose window has no known depth are not in view. Pixels whose point lies within
/// `tolerance_m` of an `ignore_W` capsule (the commanded tool, whose surface says nothing of where
/// another instrument is) are skipped.
struct RodVisibility {
  int in_view = 0, seen_through = 0, consistent = 0, hidden = 0;
};
/// `points_C`: CV_32FC3 points in C (NaN unknown) on the grid of `camera` (its distortion applied).
[[nodiscard]] RodVisibility SeeRod(const Capsule& rod_W, const cv::Mat& points_C, const CameraIntrinsics& camera,
                                   const Pose3& T_W_C, double step_m, double tolerance_m, double lateral_m,
                                   std::span<const Capsule> ignore_W = {});

/// A detected shaft in W: its visible ends, axis direction and radius.
struct ShaftSighting {
  Vec3 tip_W = Vec3::Zero();
  Vec3 base_W = Vec3::Zero();
  Vec3 dir_W = Vec3::UnitZ();
  double radius_m = 0.0;
};

/// A measured track's tip velocity (WorldModelParams::track_velocity_time_constant_s): `previous`
/// is the track's last measurement (its tip, stamp and velocity), `tip_W` the new tip at
/// `stamp_s`. Not later than the previous one, or a non-finite tip: the previous velocity.
[[nodiscard]] Vec3 TrackVelocity(const mapping::InstrumentTrack& previous, const Vec3& tip_W, double stamp_s,
                                 const WorldModelParams& params) noexcept;

/// How much a measured track's capsule is widened (WorldModelParams::track_innovation_gain): the
/// gain × the distance of `tip_W` from `previous`'s prediction (its tip moved on by its velocity
/// to `stamp_s`), at most tracks.max_growth_m; 0 for a stamp not later or a non-finite tip.
[[nodiscard]] double InnovationMargin(const mapping::InstrumentTrack& previous, const Vec3& tip_W, double stamp_s,
                                      const WorldModelParams& params) noexcept;

/// Whether the continuation of a sighted shaft beyond its visible end (`end_W`, the axis `dir_W`
/// pointing to the tip) is hidden: fewer than seen_through_min_samples, or than
/// seen_through_fraction, of its points (every 4 mm along partial_probe_m, from partial_probe_gap_m
/// past the end) see the depth image's surface behind them; out of the image and unknown depth
/// count as not seen through (WorldModelParams, "partial sightings").
[[nodiscard]] bool SightingEndHidden(const Vec3& end_W, const Vec3& dir_W, const cv::Mat& points_C,
                                     const CameraIntrinsics& camera, const Pose3& T_W_C, const WorldModelParams& params);

/// A partial sighting `fresh` (its rcm_W and visible tip_W measured at `stamp_s`) of the
/// instrument `held`: fresh's tip goes along its measured axis to the deeper of its visible end
/// and where held's last whole tip lies along it (held's hidden_tip_W if it carried one, else its
/// tip_W), plus min(tracks.lost_speed_mps × the time since that tip was seen,
/// partial_max_extension_m); fresh records that last whole tip and its time (tip_hidden,
/// hidden_tip_W, hidden_since_s: a partial sighting that reaches further, as one bridging into
/// something else can, is not carried on). Nothing changes when fresh is not `partial`.
void CarryHiddenTip(const mapping::InstrumentTrack& held, bool partial, double stamp_s, const WorldModelParams& params,
                    mapping::InstrumentTrack* fresh) noexcept;

/// Whether a detected shaft is the commanded tool (or one of the `known_W` instruments, whose
/// poses come from their own arms) rather than another instrument to avoid: it overlaps the
/// commanded rod (WorldModelParams::commanded_overlap_tolerance_m) where no other instrument's
/// track (`tracks`: its last measured tip) lies within commanded_distance_m, or lies along it
/// (commanded_distance_m and commanded_angle_rad), or its axis passes through the commanded
/// trocar, or it lies along a known instrument.
[[nodiscard]] bool IsCommandedOrKnown(const ShaftSighting& seen, const Capsule& commanded_rod_W,
                                      std::span<const Capsule> known_W, const WorldModelParams& params,
                                      std::span<const mapping::InstrumentTrack> tracks = {}) noexcept;

/// The perception–mapping front end of the loop (DESIGN.md's data flow): a stereo pair → depth
/// (StereoDepth) → instruments and tissue (Segmenter) → the tissue map (TissueMap, instrument
/// pixels skipped) → the Embree scene (changed chunks rebuilt) with the tracked instruments'
/// capsules → one WorldSnapshot published for the planners. Instruments other than the commanded
/// one become tracks: their trocar is estimated from their axes over frames (RcmTracker), the
/// capsule runs from it (where it lies behind the visible base) to the visible tip, widened by the
/// tip's innovation (InnovationMargin), and the tip velocity is the low-passed, bounded difference
/// of consecutive tips (TrackVelocity). A shaft seen only up to an occluder or the image border
/// keeps the tip of its last whole sighting (SightingEndHidden, CarryHiddenTip). An instrument
/// perception loses (occluded by the commanded tool, merged with it in the segmentation, out of
/// view) keeps its track, predicted and grown (mapping::InstrumentTracks), until it is seen again
/// (under its id, or as a new track whose tip lies inside its grown capsule: a partial such
/// sighting takes over its tip) or the camera sees through where it would be (SeeRod). Runs in one
/// thread (the perception loop).
class WorldModel {
 public:
  /// `T_W_C`: the left camera's pose (the endoscope is held still).
  WorldModel(const StereoCalibration& calib, const Pose3& T_W_C, const WorldModelParams& params = {});

  /// Processes one pair taken at `stamp_s`, `commanded_rod_W` the commanded tool's rod (RCM →
  /// tip, from the arm's kinematics) and its radius; publishes a snapshot into `out`.
  /// `known_W`: instruments whose poses come from their own arms' kinematics (a recording's
  /// measured poses of the arm that held the commanded tool then): kept out of the map like the
  /// commanded rod, whether the segmentation finds them or not, and not tracked.
  WorldModelReport Process(const cv::Mat& left, const cv::Mat& right, double stamp_s,
                           const Capsule& commanded_rod_W, WorldMailbox* out,
                           std::span<const Capsule> known_W = {});

  /// The state after the last frame, and its restoration into a model built with the same
  /// calibration, pose and params: the next Process() then gives what the original model would
  /// have (the Embree scene is rebuilt from the map on that frame). ImportState throws
  /// trocar::Error for an unreadable map.
  /// The stereo self-check off the frame path, for a real-time loop (params.depth.
  /// check_every_n_frames = 0): called by a thread of its own, every other call runs the check on
  /// the pair of a frame Process() handed over (the first asks for it), and Process() applies the
  /// result before its next frame. Thread-safe against Process().
  void RunSelfCheck();

  [[nodiscard]] WorldModelState ExportState() const;
  void ImportState(const WorldModelState& state);

  [[nodiscard]] const mapping::TissueMap& tissue_map() const { return map_; }
  [[nodiscard]] const perception::DepthFrame& last_depth() const { return depth_frame_; }
  [[nodiscard]] const perception::SegmentationResult& last_segmentation() const { return seg_; }
  [[nodiscard]] const Pose3& T_W_C() const { return T_W_C_; }

 private:
  /// The track of one detection (its id from the trocar tracker) at `stamp_s`: its rcm (the
  /// trocar where estimated behind the base), velocity, innovation margin and hidden tip from
  /// its previous measurement.
  [[nodiscard]] mapping::InstrumentTrack MeasuredTrack(const perception::InstrumentDetection& d, int id,
                                                       double stamp_s) const;
  /// The lost tracks' fate after a frame (WorldModel's class comment), into `rep`.
  void DropLostTracksSeenThrough(const Capsule& commanded_rod_W, WorldModelReport* rep);

  WorldModelParams params_;
  Pose3 T_W_C_;
  perception::StereoDepth depth_;
  perception::Segmenter segmenter_;
  perception::RcmTracker rcm_tracker_;
  mapping::TissueMap map_;
  mapping::RaycastScene scene_;
  mapping::InstrumentTracks tracks_;
  bool scene_built_ = false;
  std::uint64_t version_ = 0;
  perception::DepthFrame depth_frame_;
  perception::SegmentationResult seg_;
  std::vector<Vec3> points_W_;
  std::vector<mapping::PointLabel> labels_;
  std::vector<float> weights_;  // the map's points' depth confidence (weigh_map_by_confidence)
  std::vector<mapping::VoxelChange> changes_;
  std::mutex check_mu_;  // the self-check hand-over
  bool want_check_job_ = false;
  std::optional<perception::SelfCheckJob> check_job_;
  std::optional<perception::SelfCheckResult> check_result_;
};

}  // namespace trocar::control
