#pragma once

#include <opencv2/core.hpp>

namespace trocar::perception {

/// How matches are validated after semi-global matching.
enum class ConsistencyCheck {
  kNone,
  /// Left view only: when several left pixels land on one right pixel, all but the nearest
  /// (largest disparity) are occluded. Costs a pass over the image (the real-time default).
  kOcclusion,
  /// Full left–right check: match right-to-left too and keep pixels whose two disparities agree
  /// (doubles the matching time; required by the WLS filter).
  kLeftRight,
};

/// Semi-global matching (OpenCV StereoSGBM) with the classical refinements that measurably help
/// (see docs/perception.md for the Middlebury figures): matching of the left border band, a
/// consistency check, speckle removal, short occlusion filling and, in the accurate profile, an
/// edge-aware weighted-least-squares filter (opencv_contrib ximgproc) whose confidence decides
/// which pixels are reported. The defaults are the real-time profile; Accurate() the offline one.
struct StereoMatcherParams {
  int min_disparity_px = 0;         ///< Smallest disparity searched.
  int num_disparities = 64;         ///< Search range; rounded up to a multiple of 16.
  int block_size = 3;               ///< Matching window (odd).
  double p1_per_pixel = 8.0;        ///< P1 = p1_per_pixel · channels · block_size² (OpenCV's sample rule).
  double p2_per_pixel = 32.0;       ///< P2 = p2_per_pixel · channels · block_size².
  int uniqueness_ratio = 10;        ///< Percent margin of the best cost over the second best.
  int speckle_window_px = 100;      ///< Connected blobs smaller than this are removed (0: off).
  int speckle_range_px = 2;         ///< Disparity variation inside one blob.
  ConsistencyCheck consistency = ConsistencyCheck::kOcclusion;
  double left_right_tolerance_px = 1.0;  ///< Disagreement allowed by the consistency checks.
  bool wls = false;                 ///< Edge-aware WLS filtering (needs kLeftRight).
  double wls_lambda = 8000.0;       ///< WLS smoothness (ximgproc's recommended default).
  double wls_sigma_colour = 1.5;    ///< WLS edge sensitivity.
  /// With WLS: pixels whose filter confidence (0–255) is below this are unknown. The confidence
  /// is low at left–right inconsistencies and near disparity edges.
  double min_wls_confidence = 16.0;
  /// Pad both images on the left by the search range before matching, so that the left band
  /// of the image (x < min + num disparities, where SGBM reports nothing) is matched too.
  bool pad_left_border = true;
  /// After the consistency check, fill rejected runs of at most this many pixels on a row with
  /// the smaller (farther) of the two valid disparities that bound them: rejected runs are mostly
  /// occlusions, which belong to the background (0: no filling).
  int max_fill_px = 0;
  bool three_way = true;            ///< StereoSGBM::MODE_SGBM_3WAY (parallel, 3 directions) vs MODE_SGBM.
  /// Edge fattening: block matching near a depth edge spreads the nearer surface's disparity over
  /// the farther one, by up to about the aggregation's reach. A pixel whose disparity exceeds the
  /// smallest within `discontinuity_band_px` of it by more than `discontinuity_jump` of itself
  /// (and at least 1 px) is on the near side of an edge and unknown: such a pixel, if fattened, is
  /// off by more than that fraction of its depth (0: off). Off by default: a band of 2 px halves
  /// the tissue outliers of the rendered scene but also trims the rim of every instrument shaft
  /// in front of tissue, and the closed loop then met the other instrument more often
  /// (docs/perception.md).
  int discontinuity_band_px = 0;
  double discontinuity_jump = 0.05;
  /// Pixel-locking correction (EqualizeSubpixel): SGBM's parabola fit on its aggregated costs
  /// pulls sub-pixel disparities towards integers (on the rendered scene a quarter of the pixels
  /// within 1/32 px of an integer, a seventh of that around the half-integers), a bias of up to
  /// ~0.2 px that no averaging over pixels or frames removes; the frame's own histogram of
  /// sub-pixel parts undoes it.
  bool equalize_subpixel = true;

  /// The offline profile: full left–right check and WLS filtering (about 4× the time).
  static StereoMatcherParams Accurate() {
    StereoMatcherParams p;
    p.consistency = ConsistencyCheck::kLeftRight;
    p.wls = true;
    return p;
  }
};

/// Computes the left disparity of a rectified pair (8-bit grey or BGR, same size) as CV_32F in
/// pixels, NaN where unknown. Pixels outside the left image's content (black rectification
/// borders) are unknown. Throws trocar::ConfigError for mismatched images or invalid params.
class StereoMatcher {
 public:
  explicit StereoMatcher(const StereoMatcherParams& params = {});
  [[nodiscard]] cv::Mat Compute(const cv::Mat& left_rect, const cv::Mat& right_rect) const;
  [[nodiscard]] const StereoMatcherParams& params() const { return params_; }

 private:
  StereoMatcherParams params_;
};

/// Pixel-locking correction by histogram equalisation of the sub-pixel parts (the CDF remapping
/// used against peak-locking in particle image velocimetry). Where a frame's true disparities
/// spread over several pixels their sub-pixel parts φ = d − round(d) are uniform on [−½, ½); the
/// matcher reports f = g(φ), g increasing and the same over the image, so F(f) − ½ = g⁻¹(f)
/// with F the CDF of the reported parts. `disparity` (CV_32F, NaN unknown) is in 1/16 px steps
/// (SGBM's fixed point): each of the 16 sub-pixel values moves to the middle of its quantile
/// interval. Applied only when at least `min_pixels` are known and the middle 90 % of them span
/// at least `min_span_px` (else the sub-pixel parts need not be uniform); returns whether it was.
bool EqualizeSubpixel(cv::Mat* disparity, int min_pixels = 2000, double min_span_px = 4.0);

/// OpenCV's StereoSGBM with its documented defaults except the search range (the baseline of the
/// Middlebury benchmark): CV_32F disparity, NaN where OpenCV reports none.
[[nodiscard]] cv::Mat OpenCvDefaultSgbm(const cv::Mat& left_rect, const cv::Mat& right_rect, int min_disparity_px,
                                        int num_disparities);

}  // namespace trocar::perception
