#pragma once

#include <opencv2/core.hpp>

// PCL types are only declared here: include <pcl/point_cloud.h> and <pcl/point_types.h> (and link
// PCL's common library) where the cloud is used.
namespace pcl {
template <typename PointT>
class PointCloud;
struct PointXYZRGB;
}  // namespace pcl

namespace trocar::perception {

/// The organised PCL cloud (XYZRGB, frame C, metres, NaN where unknown) of a depth frame's
/// `points_C` (CV_32FC3) and `colour` (CV_8UC3 BGR): width × height as the images. Throws
/// trocar::ConfigError for mismatched inputs.
void ToPclCloud(const cv::Mat& points_C, const cv::Mat& colour, pcl::PointCloud<pcl::PointXYZRGB>* cloud);

}  // namespace trocar::perception
