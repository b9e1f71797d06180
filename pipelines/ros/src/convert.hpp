#pragma once

#include <geometry_msgs/Pose.h>
#include <octomap_msgs/Octomap.h>
#include <sensor_msgs/CameraInfo.h>
#include <sensor_msgs/CompressedImage.h>
#include <sensor_msgs/Image.h>
#include <sensor_msgs/JointState.h>
#include <sensor_msgs/PointCloud2.h>
#include <visualization_msgs/MarkerArray.h>

#include <opencv2/core.hpp>

#include <string>
#include <vector>

#include "trocar/common/camera.hpp"
#include "trocar/common/segment.hpp"
#include "trocar/common/types.hpp"
#include "trocar/control/arm.hpp"
#include "trocar/mapping/instrument_tracks.hpp"
#include "psm_model.hpp"

/// Conversions between trocar's vocabulary (SI units, T_A_B poses, OpenCV images) and ROS 1
/// messages. No node, no I/O: used by the bag reader and writer, the arm bridge and the nodes.
namespace trocar::roslink {

geometry_msgs::Pose ToPose(const Pose3& T);
Pose3 FromPose(const geometry_msgs::Pose& p);  ///< The quaternion is normalised.

/// Joint positions (and velocities) with their names.
sensor_msgs::JointState ToJointState(const control::JointState& q, const std::vector<std::string>& names);
/// False, with `problem` set, for more joints than control::JointState holds or non-finite values.
bool FromJointState(const sensor_msgs::JointState& m, control::JointState* q, std::string* problem);

/// An image message of a CV_8UC3 (bgr8), CV_8UC1 (mono8), CV_16UC1 (mono16) or CV_32FC1 (32FC1)
/// matrix. Throws trocar::ConfigError for another type.
sensor_msgs::Image ToImage(const cv::Mat& m, const std::string& frame_id, double stamp_s);
/// The image as 8-bit BGR (bgr8, rgb8, bgra8, rgba8, mono8; bayer is not decoded), or empty with
/// `problem` naming the encoding or the size mismatch.
cv::Mat ImageToBgr(const sensor_msgs::Image& m, std::string* problem);
/// A 32FC1 or 16UC1 (millimetres, the ROS depth convention) image as CV_32F metres.
cv::Mat ImageToDepth(const sensor_msgs::Image& m, std::string* problem);
/// A CompressedImage (JPEG, PNG) decoded to 8-bit BGR, or empty with `problem` set.
cv::Mat CompressedToBgr(const sensor_msgs::CompressedImage& m, std::string* problem);

/// The two CameraInfo messages of a calibrated stereo pair, as ROS' stereo_image_proc expects
/// them: K and D as calibrated (plumb_bob for 5 coefficients, rational_polynomial for 8), R the
/// rectifying rotation and P the rectified projection (cv::stereoRectify, alpha 0), the right P
/// carrying Tx = −fx'·B.
void ToCameraInfo(const StereoCalibration& c, const std::string& left_frame, const std::string& right_frame,
                  sensor_msgs::CameraInfo* left, sensor_msgs::CameraInfo* right);
/// The stereo calibration back from a CameraInfo pair: intrinsics from K and D, extrinsics from
/// the rectification (x_right = R_r^T R_l x_left + R_r^T T', T' = (P_r[0,3] / P_r[0,0],
/// P_r[1,3] / P_r[1,1], 0)). Throws trocar::ConfigError naming the field for an empty or
/// inconsistent pair (sizes differ, no baseline, a distortion count OpenCV does not take).
StereoCalibration FromCameraInfo(const sensor_msgs::CameraInfo& left, const sensor_msgs::CameraInfo& right);

/// Instrument capsules as RViz markers (a cylinder and two spheres each), in `frame_id`.
visualization_msgs::MarkerArray CapsuleMarkers(const std::vector<Capsule>& capsules, const std::string& frame_id,
                                               double stamp_s, const std::string& ns);

/// Tracked instruments as RViz markers, which are also what the planner node reads back (the
/// perception node's `/trocar/instruments`): a DELETEALL first (expired tracks vanish), then per
/// track `id`, in namespace `ns`: marker 4·id a cylinder (trocar to tip), 4·id + 1 a sphere at the
/// trocar (RCM), 4·id + 2 a sphere at the tip (diameter 2·radius), 4·id + 3 an arrow from the tip
/// along the tip velocity (its length: the distance covered in 1 s). Track ids must be ≥ 0.
visualization_msgs::MarkerArray TrackMarkers(const std::vector<mapping::InstrumentTrack>& tracks,
                                             const std::string& frame_id, double stamp_s, const std::string& ns);
/// The tracks back from TrackMarkers' markers of namespace `ns` (others ignored), stamped with the
/// markers' header stamp, in id order. False, with `problem` naming the marker, when one of a
/// track's four markers is missing or malformed (a non-finite point, a negative radius).
bool FromTrackMarkers(const visualization_msgs::MarkerArray& m, const std::string& ns,
                      std::vector<mapping::InstrumentTrack>* tracks, std::string* problem);

/// The commanded tool and its plan as RViz markers in `frame_id` (the planner node's
/// `/trocar/plan`), namespace "plan": a DELETEALL first, then kPlanTool (cylinder RCM → measured
/// tip, the shaft's diameter), kPlanTip (sphere), kPlanPath (line strip through the phase's plan,
/// when it has two points or more) and kPlanPathPoints (its points), kPlanGoals (sphere list:
/// approach pose, push point, safe pose), kPlanTrail (line strip of the measured tip, when it has
/// two points or more), kPlanReference (sphere at the reference tip), kPlanState (the FSM state as
/// text above the tip).
enum PlanMarker : int {
  kPlanTool = 0, kPlanTip, kPlanPath, kPlanPathPoints, kPlanGoals, kPlanTrail, kPlanReference, kPlanState
};
visualization_msgs::MarkerArray PlanMarkers(const PlanDisplay& plan, const std::string& frame_id, double stamp_s);

/// A tissue map as octomap_msgs/Octomap (the message of octomap_server and RViz's OctoMap plugin):
/// binary = true, id "OcTree", its resolution, and OctoMap's binary stream as data
/// (TissueMap::WriteBinaryData: the `.bt` body without its header).
/// Points as a sensor_msgs/PointCloud2 of float32 x, y, z (unorganised: height 1), e.g. the tissue
/// map's occupied voxel centres for RViz's stock PointCloud2 display (its OctoMap display is a
/// plugin Debian does not package).
sensor_msgs::PointCloud2 ToPointCloud2(const std::vector<Vec3>& points_W, const std::string& frame_id, double stamp_s);

octomap_msgs::Octomap ToOctomapMsg(const std::string& binary_data, double resolution_m, const std::string& frame_id,
                                   double stamp_s);
/// The map's binary stream and resolution back (TissueMap::ReadBinaryData reads them), from a
/// binary or a full (`binary` = false: log-odds, thresholded to occupancy here) OcTree message.
/// False, with `problem` naming the field, for another tree type, a non-positive resolution or
/// data OctoMap cannot read.
bool FromOctomapMsg(const octomap_msgs::Octomap& m, std::string* binary_data, double* resolution_m,
                    std::string* problem);

}  // namespace trocar::roslink
