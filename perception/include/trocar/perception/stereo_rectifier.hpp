#pragma once

#include <opencv2/core.hpp>

#include <vector>

#include "trocar/common/camera.hpp"
#include "trocar/common/types.hpp"

namespace trocar::perception {

struct RectifierParams {
  /// Width of the working (matching) resolution, pixels; 0 keeps the calibration's resolution.
  /// The height follows the aspect ratio. Images are area-averaged to it before rectification.
  int working_width_px = 640;
  /// OpenCV stereoRectify's free scaling: 0 crops to valid pixels only, 1 keeps every source pixel.
  double alpha = 0.0;
};

/// A vertical correction of the rectified right image (the rectification self-check):
/// the corrected right image at (x, y) samples the rectified one at (x, y + dy(x, y)) with
/// dy = shift_px + slope_x·(x − cx) + slope_y·(y − cy), working pixels about the principal point.
/// A small roll of the right camera about its optical axis is slope_x, a pitch is mostly
/// shift_px, a focal-length mismatch is slope_y.
struct VerticalCorrection {
  double shift_px = 0.0;
  double slope_x = 0.0;
  double slope_y = 0.0;
};

/// Rectification of a calibrated stereo pair at a working resolution, computed once per
/// calibration (OpenCV stereoRectify + initUndistortRectifyMap), with an adjustable vertical
/// correction of the right image. Geometry of the rectified pair: focal length f, principal point
/// (cx, cy) shared by both views, baseline B; a rectified left pixel (u, v) with disparity d is
/// the point (B/d)·(u − cx, v − cy, f) in the rectified left frame, R_C_rect() maps it to C.
class StereoRectifier {
 public:
  /// Throws trocar::ConfigError when the calibration has no image size or is degenerate.
  StereoRectifier(const StereoCalibration& calib, const RectifierParams& params = {});

  /// Area-averages each full-resolution image to the working resolution and rectifies it.
  /// Throws trocar::ConfigError when an image's size differs from the calibration's.
  void Rectify(const cv::Mat& left, const cv::Mat& right, cv::Mat* left_rect, cv::Mat* right_rect) const;
  /// A source image area-averaged to the working resolution (unrectified; the left one is the
  /// output's colour and pixel grid). `which` names it in the error when its size differs from
  /// the calibration's (trocar::ConfigError).
  void ToWorking(const cv::Mat& image, const char* which, cv::Mat* working) const;
  /// Rectifies working-resolution images (already resized).
  void RectifyWorking(const cv::Mat& left_w, const cv::Mat& right_w, cv::Mat* left_rect,
                      cv::Mat* right_rect) const;

  /// The same rectification built for other extrinsics (`x_right = R·x_left + t`, metres), the
  /// intrinsics, working resolution and alpha kept, no vertical correction: what the extrinsics
  /// refinement rebuilds the tables with.
  [[nodiscard]] StereoRectifier WithExtrinsics(const Mat3& R_right_left, const Vec3& t_right_left_m) const;
  /// The source calibration this rectification was built from (full resolution).
  [[nodiscard]] const StereoCalibration& calibration() const { return source_; }

  /// Normalised image coordinates (undistorted, K⁻¹ applied) of the camera's own frame for
  /// positions in the rectified images as they are now (the right one with its correction):
  /// the left through R_C_rect, the right through its remap tables (bilinear) and its distortion.
  [[nodiscard]] std::vector<Vec2> LeftNormalised(const std::vector<cv::Point2f>& rect_px) const;
  [[nodiscard]] std::vector<Vec2> RightNormalised(const std::vector<cv::Point2f>& rect_px) const;

  /// Composes `delta` with the current correction of the right image (exact composition of the
  /// remap tables); Reset restores the calibration's rectification.
  void ApplyCorrection(const VerticalCorrection& delta);
  void ResetCorrection();
  [[nodiscard]] const VerticalCorrection& correction() const { return total_; }

  [[nodiscard]] double scale() const { return scale_; }  ///< working / source pixels.
  [[nodiscard]] cv::Size source_size() const { return source_size_; }
  [[nodiscard]] cv::Size working_size() const { return working_size_; }
  [[nodiscard]] double focal_px() const { return f_; }
  [[nodiscard]] double cx_px() const { return cx_; }
  [[nodiscard]] double cy_px() const { return cy_; }
  [[nodiscard]] double baseline_m() const { return baseline_m_; }
  /// Rotation from the rectified left frame to the left camera frame C.
  [[nodiscard]] const Mat3& R_C_rect() const { return R_C_rect_; }
  /// The working-resolution calibration (intrinsics scaled).
  [[nodiscard]] const StereoCalibration& working_calibration() const { return working_; }
  /// For each working-resolution unrectified left pixel, its position in the rectified left
  /// image (CV_32FC2); the inverse of the left rectification map.
  [[nodiscard]] const cv::Mat& left_pixels_rectified() const { return left_to_rect_; }

 private:
  void RebuildRightFixed();

  StereoCalibration source_;
  RectifierParams params_;
  StereoCalibration working_;
  cv::Size source_size_, working_size_;
  double scale_ = 1.0;
  double f_ = 0.0, cx_ = 0.0, cy_ = 0.0, baseline_m_ = 0.0;
  Mat3 R_C_rect_ = Mat3::Identity();
  cv::Mat left_map1_, left_map2_;              // fixed-point tables
  cv::Mat right_base_x_, right_base_y_;        // float tables of the calibration
  cv::Mat right_x_, right_y_;                  // float tables with the correction
  cv::Mat right_map1_, right_map2_;            // fixed-point tables with the correction
  cv::Mat left_to_rect_;
  VerticalCorrection total_;
};

}  // namespace trocar::perception
