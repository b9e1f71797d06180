#pragma once

#include <optional>
#include <vector>

#include <opencv2/core.hpp>

#include "trocar/common/camera.hpp"
#include "trocar/perception/rectification_check.hpp"
#include "trocar/perception/stereo_matcher.hpp"
#include "trocar/perception/stereo_rectifier.hpp"

namespace trocar::perception {

struct StereoDepthParams {
  RectifierParams rectifier;
  /// Matcher settings; its disparity range is derived from the depth range below.
  StereoMatcherParams matcher;
  /// Working range of a laparoscope (tissue 5–15 cm from the lens is typical; nearer than
  /// 3.5 cm is outside the depth of field); it sets the disparity search d = f·B/z (7–61 px on
  /// SCARED at 640 px: a 64-disparity search) and clips the output depth.
  double min_depth_m = 0.035;
  double max_depth_m = 0.30;
  RectificationCheckParams check;
  int check_every_n_frames = 30;        ///< The self-check runs on frame 0 and every N frames (0: never).
  double correction_threshold_px = 0.5; ///< Correct when the residual exceeds this (source pixels).
};

/// What the rectification self-check did on a frame. Residuals are median |dy| of the tracked
/// features in source-image pixels (working pixels divided by the working scale).
struct SelfCheckReport {
  bool ran = false;             ///< The check ran on this frame.
  bool valid = false;           ///< Enough matches to measure.
  bool corrected = false;       ///< A correction was applied on this frame.
  int matches = 0;
  double residual_before_px = 0.0;  ///< Before any correction on this frame.
  double residual_after_px = 0.0;   ///< After it (equal to before when none was applied).
  VerticalCorrection total;     ///< The correction in force (working pixels).
};

struct DepthTimings {
  double rectify_ms = 0.0;
  double check_ms = 0.0;
  double match_ms = 0.0;
  double depth_ms = 0.0;
  double total_ms = 0.0;
};

/// One processed stereo frame. Images are on the unrectified left camera's pixel grid at the
/// working resolution (`camera` holds its intrinsics), except the rectified ones.
struct DepthFrame {
  cv::Mat colour;          ///< CV_8UC3 BGR, unrectified left at working resolution.
  cv::Mat depth_m;         ///< CV_32F, z in frame C, metres, NaN where unknown.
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
  std::vector<VerticalCorrection> corrections;
};

/// The self-check off the frame path: one frame's working-resolution pair with the rectification
/// it was taken with, checked on any thread (StereoDepth::RunSelfCheck) and its result applied by
/// the thread that calls Process (StereoDepth::ApplySelfCheck).
struct SelfCheckJob {
  StereoRectifier rectifier;
  cv::Mat left_w, right_w;
  double d_min_px = 0.0, d_max_px = 0.0;
  RectificationCheckParams check;
  double correction_threshold_px = 0.5;
};

struct SelfCheckResult {
  SelfCheckReport report;
  std::optional<VerticalCorrection> correction;  ///< To apply (it lowered the residual)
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
  [[nodiscard]] StereoDepthState state() const { return {frame_index_, corrections_}; }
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
  StereoDepthParams params_;
  StereoRectifier rectifier_;
  StereoMatcher matcher_;
  double d_min_ = 0.0, d_max_ = 0.0;
  cv::Mat rays_C_;        // CV_32FC3: per output pixel, R_C_rect·((ur−cx)/f, (vr−cy)/f, 1)
  cv::Mat rect_index_;    // CV_32SC1: the nearest rectified pixel (row·cols + col), −1 outside
  long frame_index_ = 0;
  std::vector<VerticalCorrection> corrections_;
  cv::Mat last_left_w_, last_right_w_;  // the last frame's working pair (shared, never written)
  SelfCheckReport last_check_;
};

}  // namespace trocar::perception
