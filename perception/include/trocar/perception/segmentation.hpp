#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <span>
#include <vector>

#include "trocar/common/labels.hpp"
#include "trocar/common/segment.hpp"
#include "trocar/common/types.hpp"

namespace trocar::perception {

// Label values: trocar/common/labels.hpp (shared with the synthetic scene's ground truth).
using trocar::kLabelFirstInstrument;
using trocar::kLabelFirstOrgan;
using trocar::kLabelTissue;
using trocar::kLabelUnknown;

struct SegmentationParams {
  // Colour prior: instruments are grey or black metal (HSV, OpenCV's 8-bit scales).
  /// S (0–255) below this is metal-grey (steel is nearly neutral, S < 0.1; pale tissue such as
  /// the bladder reaches S ≈ 0.2 after the camera's gamma, so the bound stays below that)...
  int max_instrument_saturation = 32;
  int min_instrument_value = 25;       ///< ...with at least this value (V, 0–255)...
  /// ...and at most this one: specular stripes along a shaft are part of it (highlights on
  /// tissue are small, round blobs that the blob filters below remove).
  int max_instrument_value = 255;
  int max_black_value = 45;            ///< Any pixel darker than this (V) is black shaft coating.
  /// Connected candidate blobs smaller than this fraction of the image are dropped before the fit
  /// (specular highlights, dark crevices): a 5 mm shaft 10 cm away at 640×512 is ~26 px wide, so
  /// 0.4 % of the image (1,300 px) is 50 px of visible shaft.
  double min_blob_fraction = 0.004;
  /// ...and blobs less elongated than this (major/minor axis of their second moments) too: a
  /// shaft in view is a long band; pale tissue and highlights are roundish.
  double min_blob_elongation = 2.0;
  // Geometry: RANSAC cylinder fits of the shafts (PCL SACMODEL_CYLINDER with normals).
  int candidate_stride_px = 3;         ///< Candidate pixels subsampled on this grid for the fit.
  int normal_neighbours = 24;          ///< k of the k-nearest-neighbour normals.
  double cylinder_distance_m = 0.0015; ///< RANSAC inlier distance from the cylinder surface.
  /// PCL adds weight·angle (radians) to (1 − weight)·distance (metres): 0.005 makes a 0.1 rad
  /// normal error count as 0.5 mm, comparable with the depth noise of a 5 mm shaft.
  double normal_distance_weight = 0.005;
  double min_radius_m = 0.0015;        ///< Laparoscopic instruments: 3–12 mm diameter.
  double max_radius_m = 0.0065;
  int ransac_iterations = 100;         ///< RANSAC stops earlier once a shaft explains its points.
  int max_candidates = 3000;           ///< The stride grows until at most this many candidates remain.
  int min_instrument_points = 60;      ///< Inliers (on the subsampled grid) to accept a shaft.
  int max_instruments = 3;
  /// A fit is one shaft only where its inliers are contiguous along the axis: the inliers split
  /// at every gap longer than this, and only the run with the most of them is the shaft (the
  /// others stay candidates for the next fit). An infinite cylinder also takes in whatever lies on
  /// its line's continuation: in the generated closed-loop scenes the commanded tool's fit took in
  /// the jaws of an instrument 3.5 cm beyond its tip, or a piece of a shaft crossing its line
  /// 5 cm on, and became one "instrument" along the commanded rod (an emergency with the true
  /// instrument 2–4 cm away: 7 of the 50 scenes of seed 9090). 1.5 cm: more than a crossing 8 mm
  /// shaft hides of another at 35° or steeper (and a shaft hidden over a longer stretch is two
  /// sightings, the partial one handled by the tracks), far less than the 3.5 cm bridges seen. > 0.
  double max_inlier_gap_m = 0.015;
  /// Known tools (Segment's `known_C`) are always left out when the colour blobs are judged, so
  /// that an instrument touching one in the image is a band of its own. With this they are then
  /// fitted and labelled like any tool (a caller that knows the tool recognises its detection);
  /// without, they are left out of the fits too, and unlabelled.
  bool fit_known_tools = false;
  double label_margin_m = 0.002;       ///< Pixels within radius + margin of a fitted axis are the tool.
  /// Metal-coloured pixels on the axis up to this far beyond the fitted shaft's end are the tool
  /// too (wrist and jaws: about 2 cm on laparoscopic instruments).
  double tip_extension_m = 0.02;
  // Organs: Euclidean clustering of the tissue on the organised grid.
  double organ_cluster_distance_m = 0.004;  ///< Neighbouring pixels closer than this join a cluster.
  int min_organ_pixels = 400;          ///< Smaller clusters stay plain tissue.
  int organ_stride_px = 4;             ///< Clustering grid (labels are copied to the full grid).
};

/// One instrument shaft seen by the camera, as a capsule in frame C.
struct InstrumentDetection {
  Vec3 axis_point_C = Vec3::Zero();  ///< A point of the axis.
  Vec3 axis_dir_C = Vec3::UnitZ();   ///< Unit axis direction, pointing from the shaft to the tip.
  double radius_m = 0.0;
  Vec3 tip_C = Vec3::Zero();         ///< The visible end of the shaft inside the image.
  Vec3 base_C = Vec3::Zero();        ///< The visible end towards the image border (the trocar side).
  /// The farthest labelled point along the axis beyond the base: the fitted shaft's tip, or the
  /// end of the metal-coloured wrist and jaws in line with it (up to tip_extension_m past the
  /// tip), which the cylinder fit leaves out (the jaws are thinner than the shaft).
  Vec3 end_C = Vec3::Zero();
  int inliers = 0;                   ///< RANSAC inliers (subsampled grid).
  int pixels = 0;                    ///< Labelled pixels.
};

struct SegmentationTimings {
  double colour_ms = 0.0, fit_ms = 0.0, label_ms = 0.0, organs_ms = 0.0, total_ms = 0.0;
};

struct SegmentationResult {
  cv::Mat labels;  ///< CV_16UC1 on the input grid (see the kLabel* values).
  std::vector<InstrumentDetection> instruments;
  int organs = 0;
  SegmentationTimings timings;
};

/// Instruments versus tissue, and organs as clusters, on an organised cloud: `points_C` CV_32FC3
/// (NaN where unknown) and its `colour` CV_8UC3 BGR on the same grid. Deterministic (PCL's RANSAC
/// with its fixed seed).
class Segmenter {
 public:
  explicit Segmenter(const SegmentationParams& params = {});
  /// `known_C`: instruments whose pose is known (the commanded tool, from its arm) as capsules in
  /// C. Their candidate points (within radius + 2 label margins, as a fitted shaft removes its own)
  /// are left out of the cylinder fits, so that no fit bridges a known tool and an instrument
  /// beside it; they are not reported as detections and their pixels are labelled by the fits
  /// only (the caller knows where they are).
  [[nodiscard]] SegmentationResult Segment(const cv::Mat& points_C, const cv::Mat& colour,
                                           std::span<const Capsule> known_C = {}) const;
  [[nodiscard]] const SegmentationParams& params() const { return params_; }

 private:
  SegmentationParams params_;
};

/// The least-squares intersection of 3-D lines (instrument axes over several frames meet at the
/// trocar): the point minimising the sum of squared distances to the lines.
struct RcmEstimate {
  bool valid = false;        ///< At least two lines, not all parallel (conditioning below).
  Vec3 point = Vec3::Zero();
  double rms_distance_m = 0.0;  ///< RMS distance of the point to the lines.
  double min_eigenvalue = 0.0;  ///< Of Σ(I − d dᵀ)/n: 0 when the lines are parallel.
  int lines = 0;
};

/// `points[i]`, `dirs[i]`: a point and a direction of line i (any frame, directions any length).
[[nodiscard]] RcmEstimate EstimateRcm(const std::vector<Vec3>& points, const std::vector<Vec3>& dirs);

struct RcmTrackerParams {
  int history = 60;                    ///< Axes kept per instrument (the newest).
  double max_angle_change_rad = 0.35;  ///< A detection joins a track whose last axis is within
  double max_line_distance_m = 0.01;   ///< this angle and whose line passes this close to its tip
                                       ///< (a tip at 0.3 m/s moves 1 cm between frames at 30 Hz).
  int min_frames = 5;                  ///< Axes needed before an estimate is reported.
  int max_missed_frames = 30;          ///< A track unseen this long is dropped.
};

/// Follows instrument shafts over frames (nearest axis line, gated) and estimates each one's
/// trocar as the least-squares intersection of its recent axes. The camera is assumed still
/// between the frames used (an endoscope held by its own arm); pass axes in a fixed frame otherwise.
/// The same sighting pointing the other way: base and tip swapped, the axis reversed; the labelled
/// end (`end_C`) becomes the new tip (what lay beyond the old tip is the shaft's side now).
void TurnRound(InstrumentDetection* d) noexcept;

class RcmTracker {
 public:
  struct Track {
    int id = 0;
    std::vector<Vec3> points, dirs;  ///< Recent axes (a point on each and its direction).
    int missed = 0;
    RcmEstimate rcm;
  };

  explicit RcmTracker(const RcmTrackerParams& params = {}) : params_(params) {}
  /// Adds one frame's detections; returns, per detection, the id of the track it joined. A
  /// detection joins a track along its line whichever way it points (the gate is on the angle
  /// between the lines), and one that points against the track's last axis is turned round in
  /// place (`TurnRound`): a shaft does not turn over in one frame, while the segmenter's base —
  /// the visible end nearer the image border — is a guess wherever both ends are inside the image
  /// (a piece of a shaft seen between the commanded tool and its tip).
  std::vector<int> Add(std::vector<InstrumentDetection>* detections);
  [[nodiscard]] const std::vector<Track>& tracks() const { return tracks_; }
  [[nodiscard]] int next_id() const { return next_id_; }
  /// Replaces the tracks (a resumed run restores what it saved).
  void Restore(std::vector<Track> tracks, int next_id) {
    tracks_ = std::move(tracks);
    next_id_ = next_id;
  }

 private:
  RcmTrackerParams params_;
  std::vector<Track> tracks_;
  int next_id_ = 0;
};

}  // namespace trocar::perception
