#pragma once

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "trocar/datasets/sequence.hpp"

/// Stereo endoscope recordings in ROS 1 bags as trocar sequences, and the reverse.
namespace trocar::roslink {

struct RosbagTopics {
  /// sensor_msgs/Image or sensor_msgs/CompressedImage topics of the two cameras, and their
  /// sensor_msgs/CameraInfo. Empty: detected (see OpenRosbagSequence).
  std::string left_image, right_image, left_info, right_info;
};

struct RosbagOptions {
  RosbagTopics topics;
  /// A calibration file (datasets::ReadStereoCalibration) instead of the bag's CameraInfo.
  std::filesystem::path calibration;
  /// Left and right images pair when their header stamps differ by at most this [s] (hardware-
  /// synchronised endoscopes stamp both alike; 5 ms is a quarter of a 50 Hz frame).
  double pair_tolerance_s = 0.005;
};

/// Opens a bag as a stereo sequence. Topic detection: the image topics (Image or CompressedImage)
/// whose names contain "left" and "right" (case-insensitive), preferring names with "raw" where
/// several do (trocar rectifies itself); the CameraInfo topics beside them (same namespace). Each
/// left image is one frame: kFrame when a right image pairs with it (stamps within the
/// tolerance), kSkipped naming its stamp otherwise. Stamps are seconds from the first left image's
/// header stamp (the bag time where headers carry none). Throws trocar::ConfigError naming the bag
/// and the topic for an unreadable bag, missing or ambiguous topics, or no calibration.
std::unique_ptr<datasets::StereoSequence> OpenRosbagSequence(const std::filesystem::path& bag,
                                                             const RosbagOptions& options = {});

/// Writes `seq` as a bag of raw stereo images and their CameraInfo (stereo_image_proc's layout:
/// /stereo/left/image_raw, /stereo/left/camera_info, and the same for right), stamped at
/// `t0_s` + the frame stamps. Written to a temporary file and renamed; returns the frames written.
/// `compressed`: sensor_msgs/CompressedImage (PNG) on .../image_raw/compressed instead.
/// `chunks`: the bag's chunk compression ("none", "bz2" or "lz4", rosbag's three).
long WriteStereoBag(datasets::StereoSequence* seq, const std::filesystem::path& bag, bool compressed,
                    double t0_s = 1.0, const std::string& chunks = "none");

}  // namespace trocar::roslink
