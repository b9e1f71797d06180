#pragma once

#include <optional>
#include <vector>

#include <opencv2/core.hpp>

#include "trocar/common/camera.hpp"
#include "trocar/perception/depth_confidence.hpp"
#include "trocar/perception/extrinsics_refinement.hpp"
#include "trocar/perception/rectification_check.hpp"
#include "trocar/perception/stereo_matcher.hpp"
#include "trocar/perception/stereo_rectifier.hpp"

namespace trocar::perception {

/// The per-pixel confidence of the depth (docs/perception.md "Confidence").
struct DepthConfidenceParams {
  /// The matching window the predicted precision is computed over (SGBM's block with its
  /// aggregation: 5 × 5 pixels).
  int window_px = 5;
  /// The relative depth error at which the confidence is one half: the planner's tolerance
  /// (1 % of depth, 1 mm at 10 cm).
  double half_relative_error = 0.01;
  /// Pixels whose colour reaches this level in any channel, in either view, are specular
  /// highlights or saturated: they move with the viewpoint, so their match is not the surface's.
  int saturation_level = 250;
  int saturation_dilate_px = 1;  ///< Their rim (the highlight's blur) too.
  /// Their depth is unknown too (else only their confidence is 0). Off by default: on the
  /// rendered scenes it changed no figure, but it cut the highlight stripe out of instrument
  /// shafts and moved their fitted axes (the commanded tool was then not recognised by its trocar).
  bool exclude_saturated = false;
};

struct StereoDepthParams {
  RectifierParams rectifier;
  /// Matcher settings; its disparity range is derived from the depth range below.
  StereoMatcherParams matcher;
  /// Working range of a laparoscope (tissue 5–15 cm from the lens is typical; nearer than
  /// 3.5 cm is outside the depth of field); it sets the disparity search d = f·B/z (7–61 px on
  /// SCARED at 640 px: a 64-disparity search) and clips the output depth.
  double min_depth_m = 0.035;
  double max_depth_m = 0.30;
  DepthConfidenceParams confidence;
  RectificationCheckParams check;
  int check_every_n_frames = 30;        ///< The self-check runs on frame 0 and every N frames (0: never).
  /// Correct when the residual (overall, or in any third of the image) exceeds this (source pixels).
  double correction_threshold_px = 0.5;
  /// First correct the calibration: re-estimate the extrinsics from the check's matches and
  /// rebuild the rectification (up to `max_refinement_rounds` times, each kept only if it lowers
  /// the residual); the image-space vertical correction then removes what is left.
  bool refine_extrinsics = true;
  int max_refinement_rounds = 3;
  /// A refinement is kept only if it removes at least this fraction of the residual. A real
  /// calibration error goes down to the matching noise (SCARED's shipped calibration: 51 %, a
  /// corrupted one: > 95 %); matches biased by the scene (a photometric difference between the
  /// cameras, smoke, specular highlights) give a refinement that barely lowers the residual and
  /// may bend the depth — on rendered frames with every degradation and an exact rig, 15 %.
  double min_refinement_gain = 0.25;
  ExtrinsicsRefinementParams refinement;
};

/// Extrinsics that replace the calibration's (`x_right = R·x_left + t`, metres).
struct StereoExtrinsics {
  Mat3 R_right_left = Mat3::Identity();
  Vec3 t_right_left_m = Vec3::Zero();
};

/// What the rectification self-check did on a frame. Residuals are median |dy| of the tracked
/// features in source-image pixels (working pixels divided by the working scale).
struct SelfCheckReport {
  bool ran = false;             ///< The check ran on this frame.
  bool valid = false;           ///< Enough matches to measure.
  bool corrected = false;       ///< A correction (of either kind) was applied on this frame.
  bool recalibrated = false;    ///< The extrinsics were re-estimated and kept on this frame.
  int refinement_rounds = 0;    ///< Rounds of refinement kept on this frame.
  int matches = 0;
  double residual_before_px = 0.0;  ///< Before any correction on this frame.
  double residual_after_px = 0.0;   ///< After it (equal to before when none was applied).
  ResidualByThird thirds_before, thirds_after;  ///< Per image third, source pixels.
  ExtrinsicsRefinement refinement;  ///< The last kept round (its changes are against the round's start).
  VerticalCorrection total;     ///< The image-space correction in force (working pixels).
};

struct DepthTimings {
  double rectify_ms = 0.0;
  double check_ms = 0.0;
  double match_ms = 0.0;
  double confidence_ms = 0.0;
  double depth_ms = 0.0;
  double total_ms = 0.0;
};

/// One processed stereo frame. Images are on the unrectified left camera's pixel grid at the
/// working resolution (`camera` holds its intrinsics), except the rectified ones.
struct DepthFrame {
  cv::Mat colour;          ///< CV_8UC3 BGR, unrectified left at working resolution.
  cv::Mat depth_m;         ///< CV_32F, z in frame C, metres, NaN where unknown.
  /// CV_32F in [0, 1], 0 where the depth is unknown: 1 / (1 + (σ_z/z / e½)²) with σ_z/z the
  /// relative depth error predicted from the image's noise and texture (docs/perception.md).
  cv::Mat confidence;
  cv::Mat points_C;        ///< CV_32FC3, points in frame C, metres, NaN where unknown.
  cv::Mat left_rect;       ///< Rectified left image (working resolution).
  cv::Mat disparity_px;    ///< CV_32F rectified left disparity, NaN where unknown.
  CameraIntrinsics camera; ///< Intrinsics of the output grid (working-resolution left camera).
  SelfCheckReport check;
  DepthTimings timings;
};

/// What StereoDepth carries from frame to frame: the frames seen (the self-check's schedule) and
/// the corrections applied, in order (each resamples the tables, so they are replayed, not summed).
struct StereoDepthState {
  long frames = 0;
  std::optional<StereoExtrinsics> extrinsics;     ///< Refined extrinsics in force, if any.
  std::vector<VerticalCorrection> corrections;   ///< Applied after them.
};

/// The self-check off the frame path: one frame's working-resolution pair with the rectification
/// it was taken with, checked on any thread (StereoDepth::RunSelfCheck) and its result applied by
/// the thread that calls Process (StereoDepth::ApplySelfCheck).
struct SelfCheckJob {
  StereoRectifier rectifier;
  cv::Mat left_w, right_w;
  StereoDepthParams params;
};

struct SelfCheckResult {
  SelfCheckReport report;
  std::optional<StereoExtrinsics> extrinsics;    ///< Refined (they lowered the residual) ...
  std::optional<StereoRectifier> rectifier;      ///< ... and the rectification built from them.
  std::optional<VerticalCorrection> correction;  ///< To apply on top (it lowered the residual).
};

/// The stereo depth pipeline of one calibrated endoscope: resize to the working resolution,
/// rectify (tables built once), self-check the rectification every N frames and correct it,
/// match, and triangulate back into the unrectified left camera frame C.
class StereoDepth {
 public:
  /// Throws trocar::ConfigError for an invalid calibration or params.
  StereoDepth(const StereoCalibration& calib, const StereoDepthParams& params = {});

  /// Processes one full-resolution pair (8-bit BGR or grey). Throws trocar::ConfigError when an
  /// image's size differs from the calibration's.
  [[nodiscard]] DepthFrame Process(const cv::Mat& left, const cv::Mat& right);

  [[nodiscard]] const StereoRectifier& rectifier() const { return rectifier_; }
  [[nodiscard]] StereoRectifier& rectifier() { return rectifier_; }
  [[nodiscard]] const StereoMatcher& matcher() const { return matcher_; }
  [[nodiscard]] double min_disparity_px() const { return d_min_; }
  [[nodiscard]] double max_disparity_px() const { return d_max_; }
  /// The state carried between frames, and its restoration (a resumed offline run continues as if
  /// it had never stopped: the same corrections in the same order, the same self-check schedule).
  [[nodiscard]] StereoDepthState state() const { return {frame_index_, extrinsics_, corrections_}; }
  void Restore(const StereoDepthState& s);
  /// The self-check of a real-time loop, off its frame path (set check_every_n_frames = 0): the
  /// last processed frame's job; the check itself (any thread; what Process would have done with
  /// that frame, on a copy); applying its result before the next frame. The same corrections
  /// result as from the synchronous check on the same frame (tested).
  [[nodiscard]] SelfCheckJob MakeSelfCheckJob() const;
  [[nodiscard]] static SelfCheckResult RunSelfCheck(const SelfCheckJob& job);
  void ApplySelfCheck(const SelfCheckResult& result);
  /// Runs the self-check now on a working-resolution pair (used by Process; exposed for tests).
  SelfCheckReport CheckAndCorrect(const cv::Mat& left_w, const cv::Mat& right_w, cv::Mat* left_rect,
                                  cv::Mat* right_rect);

 private:
  /// The disparity range, matcher and per-pixel rays of the rectification in force.
  void RebuildGeometry();

  StereoDepthParams params_;
  StereoCalibration calib_;
  StereoRectifier rectifier_;
  StereoMatcher matcher_;
  double d_min_ = 0.0, d_max_ = 0.0;
  cv::Mat rays_C_;        // CV_32FC3: per output pixel, R_C_rect·((ur−cx)/f, (vr−cy)/f, 1)
  cv::Mat rect_index_;    // CV_32SC1: the nearest rectified pixel (row·cols + col), −1 outside
  long frame_index_ = 0;
  std::optional<StereoExtrinsics> extrinsics_;
  std::vector<VerticalCorrection> corrections_;
  cv::Mat last_left_w_, last_right_w_;  // the last frame's working pair (shared, never written)
  // Scratch of the confidence, per instance: a copy starts with empty buffers of its own (cv::Mat
  // copies would share theirs).
  struct Scratch {
    DepthConfidenceScratch buffers;
    Scratch() = default;
    Scratch(const Scratch&) {}
    Scratch& operator=(const Scratch&) { return *this; }
  };
  Scratch confidence_scratch_;
  SelfCheckReport last_check_;
};

}  // namespace trocar::perception
