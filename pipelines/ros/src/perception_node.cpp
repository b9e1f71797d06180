// trocar_perception_node: the perception-and-mapping half of the paper's layout. Takes a stereo
// endoscope's image pairs (sensor_msgs/Image, paired by header stamp within 5 ms) and their
// CameraInfo, and where the commanded arm was when each pair was taken (<ns>/measured_cp by
// stamp, so that its own tool is not an obstacle); runs trocar's world model (stereo depth → segmentation → OctoMap tissue map →
// Embree scene → tracked instruments) on each pair and publishes
//   /trocar/depth          sensor_msgs/Image 32FC1 (m, the left camera's rectified view)
//   /trocar/rcm_depth_map  sensor_msgs/Image 32FC1 (m, the commanded tool's RCM depth map, DESIGN.md)
//   /trocar/instruments    visualization_msgs/MarkerArray (roslink::TrackMarkers: what the planner reads)
//   /trocar/tissue_map     octomap_msgs/Octomap, binary, latched, whenever voxels flipped
//   /trocar/tissue_cloud   sensor_msgs/PointCloud2, its occupied voxels' centres, latched, with it
// Private parameters: ~left, ~right (image topics; /endoscope/{left,right}/image_raw), ~ns (/PSM2),
// ~working_width (px, 320), ~T_W_C ([x, y, z, qx, qy, qz, qw] of the left camera in W; default:
// the built-in scenario's endoscope), ~trocar, ~goal ([x, y, z]; default: the scenario's), ~record
// (a bag path: the pairs as received, with their CameraInfo, written on shutdown through a
// temporary file; empty: none). Exit 2 naming the parameter on bad input.
#include <geometry_msgs/PoseStamped.h>
#include <octomap_msgs/Octomap.h>
#include <ros/callback_queue.h>
#include <ros/ros.h>
#include <nlohmann/json.hpp>
#include <rosbag/bag.h>
#include <sensor_msgs/CameraInfo.h>
#include <sensor_msgs/Image.h>
#include <visualization_msgs/MarkerArray.h>

#include <atomic>
#include <cmath>
#include <csignal>
#include <deque>
#include <mutex>
#include <filesystem>
#include <iostream>
#include <optional>
#include <thread>

#include "arm_bridge.hpp"
#include "bag_io.hpp"
#include "convert.hpp"
#include "node_parts.hpp"
#include "rosbag_sequence.hpp"
#include "node_params.hpp"
#include "trocar/common/status.hpp"
#include "trocar/control/scheduler.hpp"
#include "trocar/datasets/all_or_nothing.hpp"

namespace {

using trocar::Vec3;
namespace rl = trocar::roslink;

}  // namespace

int main(int argc, char** argv) {
  ros::init(argc, argv, "trocar_perception");
  std::signal(SIGTERM, [](int) { ros::requestShutdown(); });
  ros::NodeHandle nh, pn("~");
  return trocar::roslink::RunNode("trocar_perception", [&]() -> int {
    std::string left_topic = "/endoscope/left/image_raw", right_topic = "/endoscope/right/image_raw", record;
    int width = 320;
    rl::ArmBridgeParams ap;  // its ns and timeout
    pn.param<std::string>("left", left_topic, left_topic);
    pn.param<std::string>("right", right_topic, right_topic);
    pn.param<std::string>("ns", ap.ns, ap.ns);
    pn.param<std::string>("record", record, record);
    pn.param("working_width", width, width);
    if (width < 64) throw trocar::ConfigError("~working_width=" + std::to_string(width) + " must be >= 64 px");
    const Vec3 none = Vec3::Constant(NAN);
    const Vec3 trocar_W = rl::VecParam(pn, "trocar", rl::ScenarioTrocar());
    const Vec3 goal_W = rl::VecParam(pn, "goal", rl::ScenarioGoal());
    const trocar::Pose3 T_W_C = rl::PoseParam(pn, "T_W_C", rl::ScenarioCameraPose());
    const trocar::Pose3 T_W_base =
        rl::MakePsm(rl::DefaultArmFile(), rl::DefaultToolFile(), trocar_W, goal_W, none, 0.02, "trocar_perception")
            ->params()
            .T_W_base;
    // Where the commanded tool was when each image was taken: the arm's measured tips of the last
    // 2 s by stamp, interpolated at the image's stamp. (The tip at processing time is up to a
    // frame later: at 2 cm/s a 2 mm offset of the rod, whose silhouette's edges would then enter
    // the map as tissue hugging the tool.) Measurements older than ~timeout before the image: no
    // arm, the frame is skipped.
    std::deque<std::pair<ros::Time, Vec3>> tips;
    std::mutex tips_mu;
    ros::NodeHandle arm_nh;
    ros::CallbackQueue arm_queue;
    arm_nh.setCallbackQueue(&arm_queue);
    auto cp_sub = arm_nh.subscribe<geometry_msgs::PoseStamped>(ap.ns + "/measured_cp", 10,
        [&](const geometry_msgs::PoseStamped::ConstPtr& msg) {
          const Vec3 tip = (T_W_base * rl::FromPose(msg->pose)).translation();
          std::lock_guard<std::mutex> lock(tips_mu);
          if (!tips.empty() && msg->header.stamp <= tips.back().first) return;
          tips.emplace_back(msg->header.stamp, tip);
          while (tips.size() > 2 && (tips.back().first - tips.front().first).toSec() > 2.0) tips.pop_front();
        }, ros::VoidConstPtr(), ros::TransportHints().tcpNoDelay());
    ros::AsyncSpinner arm_spinner(1, &arm_queue);
    arm_spinner.start();
    const auto tip_at = [&](const ros::Time& t, Vec3* tip) {
      std::lock_guard<std::mutex> lock(tips_mu);
      if (tips.empty() || (t - tips.back().first).toSec() > ap.timeout_s) return false;
      if (t >= tips.back().first) {
        *tip = tips.back().second;
        return true;
      }
      for (std::size_t i = tips.size() - 1; i > 0; --i) {
        const auto& [t0, p0] = tips[i - 1];
        const auto& [t1, p1] = tips[i];
        if (t >= t0) {
          const double a = (t - t0).toSec() / (t1 - t0).toSec();
          *tip = p0 + a * (p1 - p0);
          return true;
        }
      }
      return false;  // older than the history
    };

    auto depth_pub = nh.advertise<sensor_msgs::Image>("/trocar/depth", 2);
    auto dm_pub = nh.advertise<sensor_msgs::Image>("/trocar/rcm_depth_map", 2);
    auto inst_pub = nh.advertise<visualization_msgs::MarkerArray>("/trocar/instruments", 2);
    auto map_pub = nh.advertise<octomap_msgs::Octomap>("/trocar/tissue_map", 1, true);
    auto cloud_pub = nh.advertise<sensor_msgs::PointCloud2>("/trocar/tissue_cloud", 1, true);

    std::unique_ptr<rl::PerceptionModel> model;
    std::mutex model_mu;  // model creation against the self-check thread
    sensor_msgs::CameraInfo::ConstPtr li, ri;
    sensor_msgs::Image::ConstPtr left, right;
    ros::Time first, last_processed;
    long frames = 0, skipped = 0;
    std::optional<rosbag::Bag> bag;
    std::filesystem::path bag_tmp;
    if (!record.empty()) {
      const std::filesystem::path p(record);
      if (p.has_parent_path() && !std::filesystem::is_directory(p.parent_path())) {
        throw trocar::ConfigError("~record: " + record + ": its folder does not exist");
      }
      bag_tmp = trocar::datasets::TemporaryPathFor(p);
      bag.emplace();
      rl::OpenBagForWriting(&*bag, bag_tmp, p);
    }
    const double pair_tolerance_s = rl::RosbagOptions{}.pair_tolerance_s;  // a bag's pairing, 5 ms
    const std::string left_info = left_topic.substr(0, left_topic.rfind('/')) + "/camera_info";
    const std::string right_info = right_topic.substr(0, right_topic.rfind('/')) + "/camera_info";

    const auto process = [&] {
      if (!left || !right || !li || !ri) return;
      if (std::abs((left->header.stamp - right->header.stamp).toSec()) > pair_tolerance_s) return;  // not a pair (yet)
      if (left->header.stamp <= last_processed) return;
      last_processed = left->header.stamp;
      {
        std::lock_guard<std::mutex> lock(model_mu);
        if (!model) {
          model = std::make_unique<rl::PerceptionModel>(rl::FromCameraInfo(*li, *ri), T_W_C, width, trocar_W, goal_W);
          first = left->header.stamp;
        }
      }
      std::string problem;
      const cv::Mat l = rl::ImageToBgr(*left, &problem), r = l.empty() ? cv::Mat() : rl::ImageToBgr(*right, &problem);
      if (l.empty() || r.empty()) {
        ROS_ERROR_THROTTLE(5.0, "trocar_perception: %s: %s", left_topic.c_str(), problem.c_str());
        ++skipped;
        return;
      }
      const ros::Time stamp = left->header.stamp;
      Vec3 tip;
      if (!tip_at(stamp, &tip)) {
        ROS_WARN_THROTTLE(5.0, "trocar_perception: no %s/measured_cp near the image's stamp: frame skipped", ap.ns.c_str());
        ++skipped;
        return;
      }
      // The images for displays only when one listens (the planner needs the map and the tracks).
      const rl::PerceptionOutput out =
          model->Process(l, r, (stamp - first).toSec(), tip, dm_pub.getNumSubscribers() > 0);
      ++frames;
      if (!out.map_data.empty()) {
        map_pub.publish(rl::ToOctomapMsg(out.map_data, out.map_resolution_m, "world", stamp.toSec()));
        cloud_pub.publish(rl::ToPointCloud2(out.occupied_centres_W, "world", stamp.toSec()));
      }
      inst_pub.publish(rl::TrackMarkers(out.tracks, "world", stamp.toSec(), "instruments"));
      if (depth_pub.getNumSubscribers() > 0) depth_pub.publish(rl::ToImage(out.depth_m, left->header.frame_id, stamp.toSec()));
      if (!out.rcm_depth_m.empty()) dm_pub.publish(rl::ToImage(out.rcm_depth_m, "rcm", stamp.toSec()));
      if (bag) {
        if (frames == 1) {
          bag->write("/stereo/left/camera_info", stamp, *li);
          bag->write("/stereo/right/camera_info", stamp, *ri);
        }
        bag->write("/stereo/left/image_raw", stamp, *left);
        bag->write("/stereo/right/image_raw", stamp, *right);
      }
    };
    const auto hints = ros::TransportHints().tcpNoDelay();
    auto ls = nh.subscribe<sensor_msgs::Image>(left_topic, 1, [&](const sensor_msgs::Image::ConstPtr& msg) {
      left = msg;
      process();
    }, ros::VoidConstPtr(), hints);
    auto rs = nh.subscribe<sensor_msgs::Image>(right_topic, 1, [&](const sensor_msgs::Image::ConstPtr& msg) {
      right = msg;
      process();
    }, ros::VoidConstPtr(), hints);
    auto lis = nh.subscribe<sensor_msgs::CameraInfo>(left_info, 1, [&](const sensor_msgs::CameraInfo::ConstPtr& msg) { li = msg; });
    auto ris = nh.subscribe<sensor_msgs::CameraInfo>(right_info, 1, [&](const sensor_msgs::CameraInfo::ConstPtr& msg) { ri = msg; });
    // The stereo self-check off the frame path, every 0.75 s (every other run checks a frame).
    std::atomic<bool> stop{false};
    std::thread check([&] {
      (void)trocar::control::SetThreadScheduling(0, 10);
      while (!stop.load()) {
        std::this_thread::sleep_for(std::chrono::milliseconds(750));
        std::lock_guard<std::mutex> lock(model_mu);
        if (model) model->RunSelfCheck();
      }
    });
    // The image callbacks (and the perception work) on this one thread, SCHED_FIFO 5 where allowed
    // (below the planner's loops, above the simulators: as the closed loop's perception loop).
    (void)trocar::control::SetThreadScheduling(5, 0);
    ros::spin();
    stop.store(true);
    check.join();
    if (bag) {
      bag->close();
      std::filesystem::rename(bag_tmp, record);
    }
    nlohmann::json summary{{"frames", frames}, {"skipped", skipped}};
    if (!record.empty()) summary["record"] = record;
    std::cout << summary.dump() << std::endl;
    return 0;
  });
}
