#include "trocar/perception/stereo_depth.hpp"

#include <chrono>
#include <cmath>
#include <limits>
#include <string>
#include <tuple>
#include <utility>

#include "trocar/common/assert.hpp"
#include "trocar/common/status.hpp"
#include "trocar/perception/depth_confidence.hpp"
#include "internal/util.hpp"

namespace trocar::perception {
using internal::Clock;
using internal::Ms;

namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

StereoMatcherParams WithRange(StereoMatcherParams m, double d_min, double d_max) {
  m.min_disparity_px = std::max(0, static_cast<int>(std::floor(d_min)));
  m.num_disparities = static_cast<int>(std::ceil(d_max)) - m.min_disparity_px + 1;
  return m;
}

/// The disparity search of a rectification for the depth range, d = f·B/z, the nearest end
/// clamped to the working image's width (a refined f may be a little longer than the one the
/// constructor checked).
std::pair<double, double> DisparityRange(const StereoRectifier& r, const StereoDepthParams& p) {
  const double fb = r.focal_px() * r.baseline_m();
  return {fb / p.max_depth_m, std::min(fb / p.min_depth_m, double(r.working_size().width))};
}

StereoDepthParams Validated(const StereoDepthParams& p) {
  TROCAR_PARAM_UNLESS(p.min_depth_m > 0.0 && std::isfinite(p.min_depth_m), "StereoDepthParams.min_depth_m",
                      p.min_depth_m, "must be > 0");
  TROCAR_PARAM_UNLESS(p.max_depth_m > p.min_depth_m && std::isfinite(p.max_depth_m), "StereoDepthParams.max_depth_m",
                      p.max_depth_m, "must be finite and > min_depth_m");
  TROCAR_PARAM_UNLESS(p.min_refinement_gain >= 0.0 && p.min_refinement_gain < 1.0, "StereoDepthParams.min_refinement_gain",
                      p.min_refinement_gain, "must be in [0, 1)");
  const ExtrinsicsRefinementParams& r = p.refinement;
  TROCAR_PARAM_UNLESS(r.ransac_threshold_px > 0.0 && std::isfinite(r.ransac_threshold_px),
                      "StereoDepthParams.refinement.ransac_threshold_px", r.ransac_threshold_px, "must be > 0");
  TROCAR_PARAM_UNLESS(r.ransac_confidence > 0.0 && r.ransac_confidence < 1.0, "StereoDepthParams.refinement.ransac_confidence",
                      r.ransac_confidence, "must be in (0, 1)");
  TROCAR_PARAM_UNLESS(r.match_noise_px > 0.0 && r.huber_k > 0.0 && r.prior_rotation_deg > 0.0 &&
                          r.prior_baseline_direction_deg > 0.0 && r.max_baseline_direction_std_deg >= 0.0 &&
                          r.min_homography_median_px >= 0.0,
                      "StereoDepthParams.refinement", r.match_noise_px,
                      "match_noise_px, huber_k and the priors must be > 0, the baseline-direction bounds >= 0");
  TROCAR_PARAM_UNLESS(r.max_iterations >= 1 && r.min_inliers >= 5, "StereoDepthParams.refinement.min_inliers",
                      r.min_inliers, "must be >= 5 (and max_iterations >= 1)");
  TROCAR_PARAM_UNLESS(p.max_refinement_rounds >= 0, "StereoDepthParams.max_refinement_rounds", p.max_refinement_rounds,
                      "must be >= 0");
  TROCAR_PARAM_UNLESS(p.confidence.window_px >= 1 && p.confidence.window_px % 2 == 1,
                      "StereoDepthParams.confidence.window_px", p.confidence.window_px, "must be odd and >= 1");
  TROCAR_PARAM_UNLESS(p.confidence.half_relative_error > 0.0 && std::isfinite(p.confidence.half_relative_error),
                      "StereoDepthParams.confidence.half_relative_error", p.confidence.half_relative_error, "must be > 0");
  TROCAR_PARAM_UNLESS(p.confidence.saturation_level >= 1 && p.confidence.saturation_level <= 256,
                      "StereoDepthParams.confidence.saturation_level", p.confidence.saturation_level,
                      "must be in [1, 256] (256: off)");
  TROCAR_PARAM_UNLESS(p.confidence.saturation_dilate_px >= 0, "StereoDepthParams.confidence.saturation_dilate_px",
                      p.confidence.saturation_dilate_px, "must be >= 0");
  TROCAR_PARAM_UNLESS(p.check_every_n_frames >= 0, "StereoDepthParams.check_every_n_frames", p.check_every_n_frames,
                      "must be >= 0");
  return p;
}

}  // namespace

StereoDepth::StereoDepth(const StereoCalibration& calib, const StereoDepthParams& params)
    : params_(Validated(params)), calib_(calib), rectifier_(calib, params.rectifier) {
  // The nearest depth sets the disparity search: beyond the image's width there is nothing to
  // match (and SGBM's cost volume, width × height × disparities, grows without bound).
  const int width = rectifier_.working_size().width;
  const double d_max = rectifier_.focal_px() * rectifier_.baseline_m() / params.min_depth_m;
  TROCAR_PARAM_UNLESS(d_max <= width, "StereoDepthParams.min_depth_m", params.min_depth_m,
                      "gives disparities up to " + std::to_string(static_cast<long long>(std::min(d_max, 1e15))) +
                          " px, beyond the working image's " + std::to_string(width) + " px: must be >= " +
                          std::to_string(rectifier_.focal_px() * rectifier_.baseline_m() / width) + " m");
  RebuildGeometry();
}

void StereoDepth::RebuildGeometry() {
  const cv::Size ws = rectifier_.working_size();
  std::tie(d_min_, d_max_) = DisparityRange(rectifier_, params_);
  matcher_ = StereoMatcher(WithRange(params_.matcher, d_min_, d_max_));
  rays_C_.create(ws, CV_32FC3);
  rect_index_.create(ws, CV_32SC1);
  const cv::Mat& to_rect = rectifier_.left_pixels_rectified();
  const double f = rectifier_.focal_px(), cx = rectifier_.cx_px(), cy = rectifier_.cy_px();
  const Mat3& R = rectifier_.R_C_rect();
  for (int v = 0; v < ws.height; ++v) {
    for (int u = 0; u < ws.width; ++u) {
      const cv::Vec2f q = to_rect.at<cv::Vec2f>(v, u);
      const Vec3 ray = R * Vec3((q[0] - cx) / f, (q[1] - cy) / f, 1.0);
      rays_C_.at<cv::Vec3f>(v, u) = cv::Vec3f(float(ray.x()), float(ray.y()), float(ray.z()));
      const int c = static_cast<int>(std::lround(q[0])), r = static_cast<int>(std::lround(q[1]));
      rect_index_.at<int>(v, u) = (c >= 0 && r >= 0 && c < ws.width && r < ws.height) ? r * ws.width + c : -1;
    }
  }
}

namespace {

/// The residual of the pair rectified by `r`, with its disparity range for the depth range.
VerticalResidual Measure(const StereoRectifier& r, const cv::Mat& left_rect, const cv::Mat& right_rect,
                         const StereoDepthParams& p) {
  const auto [d_min, d_max] = DisparityRange(r, p);
  return MeasureVerticalResidual(left_rect, right_rect, r.cx_px(), r.cy_px(), d_min, d_max, p.check);
}

/// Over the threshold overall or in any third (source pixels)?
bool NeedsCorrection(const VerticalResidual& m, double scale, double threshold_px) {
  const double worst = m.thirds.worst();
  return m.median_abs_dy_px / scale > threshold_px || (std::isfinite(worst) && worst / scale > threshold_px);
}

// The self-check on `r` (the rectification `left_rect`/`right_rect` were made with): measure the
// vertical residual; above the threshold, first refine the extrinsics from the matches and
// rebuild the rectification (kept in *r, *extrinsics set, only while it lowers the residual),
// then try the fitted image-space correction on what is left (*kept set, likewise). The pair is
// re-rectified with whatever was kept.
SelfCheckReport CheckOn(StereoRectifier* r, const cv::Mat& left_w, const cv::Mat& right_w, cv::Mat* left_rect,
                        cv::Mat* right_rect, const StereoDepthParams& p,
                        std::optional<StereoExtrinsics>* extrinsics, std::optional<VerticalCorrection>* kept) {
  SelfCheckReport rep;
  rep.ran = true;
  const double s = r->scale();
  VerticalResidual cur = Measure(*r, *left_rect, *right_rect, p);
  rep.valid = cur.valid;
  rep.matches = cur.matches;
  rep.residual_before_px = cur.median_abs_dy_px / s;
  rep.thirds_before = cur.thirds.Scaled(1.0 / s);
  for (int round = 0; p.refine_extrinsics && round < p.max_refinement_rounds && cur.valid &&
                      NeedsCorrection(cur, s, p.correction_threshold_px);
       ++round) {
    const StereoCalibration& c = r->calibration();
    const ExtrinsicsRefinement ref =
        RefineExtrinsics(r->LeftNormalised(cur.left_px), r->RightNormalised(cur.right_px), c.R_right_left,
                         c.t_right_left_m, r->focal_px(), p.refinement);
    if (!ref.valid) break;
    StereoRectifier candidate = r->WithExtrinsics(ref.R_right_left, ref.t_right_left_m);
    cv::Mat l2, r2;
    candidate.RectifyWorking(left_w, right_w, &l2, &r2);
    const VerticalResidual after = Measure(candidate, l2, r2, p);
    if (!(after.valid && after.median_abs_dy_px < (1.0 - p.min_refinement_gain) * cur.median_abs_dy_px)) break;
    *r = std::move(candidate);
    *left_rect = l2;
    *right_rect = r2;
    *extrinsics = StereoExtrinsics{ref.R_right_left, ref.t_right_left_m};
    cur = after;
    rep.recalibrated = true;
    rep.refinement = ref;
    ++rep.refinement_rounds;
  }
  if (cur.valid && NeedsCorrection(cur, s, p.correction_threshold_px)) {
    StereoRectifier trial = *r;
    trial.ApplyCorrection(cur.fit);
    cv::Mat l2, r2;
    trial.RectifyWorking(left_w, right_w, &l2, &r2);
    const VerticalResidual after = Measure(trial, l2, r2, p);
    if (after.valid && after.median_abs_dy_px < cur.median_abs_dy_px) {
      *r = std::move(trial);
      *left_rect = l2;
      *right_rect = r2;
      *kept = cur.fit;
      cur = after;
    }  // else: the correction did not help, keep the rectification as it was
  }
  rep.corrected = rep.recalibrated || kept->has_value();
  rep.residual_after_px = cur.median_abs_dy_px / s;
  rep.thirds_after = cur.thirds.Scaled(1.0 / s);
  rep.total = r->correction();
  return rep;
}

}  // namespace

SelfCheckReport StereoDepth::CheckAndCorrect(const cv::Mat& left_w, const cv::Mat& right_w, cv::Mat* left_rect,
                                             cv::Mat* right_rect) {
  std::optional<StereoExtrinsics> extrinsics;
  std::optional<VerticalCorrection> kept;
  const SelfCheckReport rep = CheckOn(&rectifier_, left_w, right_w, left_rect, right_rect, params_, &extrinsics, &kept);
  if (extrinsics) {
    extrinsics_ = extrinsics;
    corrections_.clear();  // the rectification was rebuilt from the new extrinsics
    RebuildGeometry();     // (an image-space correction moves only the right tables)
  }
  if (kept) corrections_.push_back(*kept);
  return rep;
}

SelfCheckJob StereoDepth::MakeSelfCheckJob() const {
  return SelfCheckJob{rectifier_, last_left_w_, last_right_w_, params_};
}

SelfCheckResult StereoDepth::RunSelfCheck(const SelfCheckJob& job) {
  SelfCheckResult out;
  if (job.left_w.empty() || job.right_w.empty()) return out;  // no frame yet
  StereoRectifier r = job.rectifier;
  cv::Mat left_rect, right_rect;
  r.RectifyWorking(job.left_w, job.right_w, &left_rect, &right_rect);
  out.report = CheckOn(&r, job.left_w, job.right_w, &left_rect, &right_rect, job.params, &out.extrinsics,
                       &out.correction);
  if (out.extrinsics) out.rectifier.emplace(std::move(r));  // built here, off the frame path
  return out;
}

void StereoDepth::ApplySelfCheck(const SelfCheckResult& result) {
  if (result.extrinsics && result.rectifier) {
    rectifier_ = *result.rectifier;  // the correction, if any, is already in it
    extrinsics_ = result.extrinsics;
    corrections_.clear();
    if (result.correction) corrections_.push_back(*result.correction);
    RebuildGeometry();
  } else if (result.correction) {
    rectifier_.ApplyCorrection(*result.correction);  // the right tables only: the geometry stands
    corrections_.push_back(*result.correction);
  }
  if (result.report.ran) {
    last_check_ = result.report;
    last_check_.total = rectifier_.correction();
  }
}

void StereoDepth::Restore(const StereoDepthState& s) {
  StereoCalibration c = calib_;
  if (s.extrinsics) {
    c.R_right_left = s.extrinsics->R_right_left;
    c.t_right_left_m = s.extrinsics->t_right_left_m;
  }
  rectifier_ = StereoRectifier(c, params_.rectifier);
  for (const VerticalCorrection& v : s.corrections) rectifier_.ApplyCorrection(v);
  extrinsics_ = s.extrinsics;
  corrections_ = s.corrections;
  frame_index_ = s.frames;
  RebuildGeometry();
}

DepthFrame StereoDepth::Process(const cv::Mat& left, const cv::Mat& right) {
  DepthFrame out;
  const auto t0 = Clock::now();
  cv::Mat right_w;
  rectifier_.ToWorking(left, "left", &out.colour);
  rectifier_.ToWorking(right, "right", &right_w);
  cv::Mat right_rect;
  rectifier_.RectifyWorking(out.colour, right_w, &out.left_rect, &right_rect);
  const auto t1 = Clock::now();

  const int n = params_.check_every_n_frames;
  if (n > 0 && frame_index_ % n == 0) {
    last_check_ = CheckAndCorrect(out.colour, right_w, &out.left_rect, &right_rect);
    out.check = last_check_;
  } else {
    out.check = last_check_;
    out.check.ran = false;
    out.check.corrected = false;
  }
  ++frame_index_;
  last_left_w_ = out.colour;
  last_right_w_ = right_w;
  const auto t2 = Clock::now();

  out.disparity_px = matcher_.Compute(out.left_rect, right_rect);
  const auto t3 = Clock::now();
  const cv::Mat conf_rect =
      DepthConfidence(out.left_rect, right_rect, &out.disparity_px, params_.confidence, &confidence_scratch_.buffers);
  const auto t3c = Clock::now();

  // Triangulate in the rectified frame, rotate into C (Q of stereoRectify, per pixel):
  // X_C = (f·B/d) · R_C_rect · ((u − cx)/f, (v − cy)/f, 1).
  const cv::Size ws = rectifier_.working_size();
  out.depth_m.create(ws, CV_32F);
  out.points_C.create(ws, CV_32FC3);
  out.confidence.create(ws, CV_32F);
  const auto* conf = conf_rect.ptr<float>(0);
  const float fb = static_cast<float>(rectifier_.focal_px() * rectifier_.baseline_m());
  const float zmin = static_cast<float>(params_.min_depth_m), zmax = static_cast<float>(params_.max_depth_m);
  const auto* disp = out.disparity_px.ptr<float>(0);
  for (int v = 0; v < ws.height; ++v) {
    const auto* ray = rays_C_.ptr<cv::Vec3f>(v);
    const auto* idx = rect_index_.ptr<int>(v);
    auto* z = out.depth_m.ptr<float>(v);
    auto* p = out.points_C.ptr<cv::Vec3f>(v);
    auto* cf = out.confidence.ptr<float>(v);
    for (int u = 0; u < ws.width; ++u) {
      const float d = idx[u] >= 0 ? disp[idx[u]] : kNaN;
      const float range = d > 0.f ? fb / d : kNaN;  // NaN stays NaN
      const cv::Vec3f x = ray[u] * range;
      if (std::isfinite(range) && x[2] >= zmin && x[2] <= zmax) {
        p[u] = x;
        z[u] = x[2];
        cf[u] = conf[idx[u]];
      } else {
        p[u] = cv::Vec3f(kNaN, kNaN, kNaN);
        z[u] = kNaN;
        cf[u] = 0.0f;
      }
    }
  }
  out.camera = rectifier_.working_calibration().left;
  const auto t4 = Clock::now();
  out.timings.rectify_ms = Ms(t0, t1);
  out.timings.check_ms = Ms(t1, t2);
  out.timings.match_ms = Ms(t2, t3);
  out.timings.confidence_ms = Ms(t3, t3c);
  out.timings.depth_ms = Ms(t3c, t4);
  out.timings.total_ms = Ms(t0, t4);
  return out;
}

}  // namespace trocar::perception
