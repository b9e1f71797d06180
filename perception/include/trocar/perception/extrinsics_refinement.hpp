#pragma once

#include <span>

#include "trocar/common/types.hpp"

namespace trocar::perception {

/// Settings of the stereo extrinsics refinement. The defaults and where they come from are in
/// docs/perception.md ("Correcting the calibration").
struct ExtrinsicsRefinementParams {
  /// RANSAC (OpenCV findEssentialMat, 5-point) inlier distance to the epipolar line, working
  /// pixels: twice the tracker's forward–backward bound of 0.3 px, plus the rectification maps'
  /// interpolation, rounded up.
  double ransac_threshold_px = 1.0;
  double ransac_confidence = 0.999;
  /// The matches' noise (working pixels) and the Huber loss's knee, in units of it.
  double match_noise_px = 0.3;
  double huber_k = 2.0;
  /// Gaussian prior on the calibration's error (one standard deviation): the refinement is a MAP
  /// estimate, so that what the matches cannot see (a yaw about the baseline's normal moves
  /// points along their epipolar lines) stays where the calibration put it.
  double prior_rotation_deg = 3.0;
  double prior_baseline_direction_deg = 3.0;
  /// The baseline's direction is estimated only when the matches constrain it to this (posterior
  /// standard deviation of both its angles); otherwise only the rotation is.
  double max_baseline_direction_std_deg = 0.5;
  /// ... and only when the best homography through the inliers leaves more than this median
  /// transfer distance (working pixels): matches on one plane are explained by a homography, and
  /// a homography by two baselines (the H-versus-F model choice of ORB-SLAM and Torr's GRIC, here
  /// as a parallax threshold). With 0.3 px of noise a plane's matches leave 0.5 px (at most
  /// 0.53 px over the test's 50 planes); the SCARED abdomen leaves 0.72–0.96 px.
  double min_homography_median_px = 0.7;
  int max_iterations = 50;
  int min_inliers = 30;
};

/// The refined extrinsics of a stereo pair, `x_right = R_right_left · x_left + t_right_left_m`,
/// the baseline's length kept from the calibration (matches in two views cannot measure scale).
struct ExtrinsicsRefinement {
  bool valid = false;           ///< Enough RANSAC inliers and the solve converged.
  Mat3 R_right_left = Mat3::Identity();
  Vec3 t_right_left_m = Vec3::Zero();
  int matches = 0;              ///< Correspondences given.
  int inliers = 0;              ///< RANSAC inliers the refinement used.
  bool baseline_direction_estimated = false;
  double baseline_direction_std_deg = 0.0;  ///< Posterior std of its less constrained angle.
  double homography_median_px = 0.0;  ///< Median transfer distance of the inliers' best homography.
  double rotation_change_deg = 0.0;         ///< Angle of R·R0ᵀ.
  double baseline_direction_change_deg = 0.0;
  /// Median |Sampson distance| of the inliers, working pixels, with the calibration and after.
  double median_epipolar_before_px = 0.0;
  double median_epipolar_after_px = 0.0;
};

/// Refines the rotation (and, where the matches constrain it, the baseline's direction) of a
/// stereo pair from point correspondences given as normalised image coordinates of the left and
/// right cameras (undistorted, K⁻¹ applied), intrinsics held fixed: RANSAC inliers of the
/// essential matrix, then Levenberg–Marquardt on their Sampson distance (Hartley & Zisserman,
/// eq. 11.9) with a Huber loss and the prior above, from the calibration (R0, t0). `focal_px`
/// converts normalised units to the working pixels the thresholds are in. Deterministic.
[[nodiscard]] ExtrinsicsRefinement RefineExtrinsics(std::span<const Vec2> left_normalised,
                                                    std::span<const Vec2> right_normalised, const Mat3& R0,
                                                    const Vec3& t0, double focal_px,
                                                    const ExtrinsicsRefinementParams& params = {});

}  // namespace trocar::perception
