// trocar_sim_endoscope_node: the built-in bladder-pushing scenario's stereo endoscope as a ROS
// node (the camera of the closed loop, cli::SimulatedEndoscope): at the scenario's frame rate it
// renders the bladder, the surgeon's scripted instrument and the commanded tool where its arm
// measures it (<ns>/measured_cp; its first scripted pose until the arm is heard), and publishes
//   /endoscope/{left,right}/image_raw    sensor_msgs/Image bgr8, one stamp per pair
//   /endoscope/{left,right}/camera_info  sensor_msgs/CameraInfo (roslink::ToCameraInfo)
// It is also the ground truth of a closed-loop test: per frame it takes the true clearances of the
// commanded tool (to the other instruments, and out of the cannula to the tissue mesh), split by
// the task state it hears on /trocar/fsm_state (std_msgs/String), and on shutdown (SIGINT,
// SIGTERM) writes their minima to ~out (JSON, through a temporary file).
// Private parameters: ~ns (/PSM2), ~width (px, 320: the working width of the closed loop),
// ~out (empty: no summary). Exit 2 naming the parameter on bad input.
#include <ros/ros.h>
#include <nlohmann/json.hpp>
#include <sensor_msgs/CameraInfo.h>
#include <sensor_msgs/Image.h>
#include <std_msgs/String.h>

#include <cmath>
#include <csignal>
#include <fstream>
#include <iostream>
#include <set>

#include "arm_bridge.hpp"
#include "convert.hpp"
#include "node_parts.hpp"
#include "node_params.hpp"
#include "trocar/common/status.hpp"
#include "trocar/control/scheduler.hpp"
#include "trocar/control/task_fsm.hpp"
#include "trocar/datasets/all_or_nothing.hpp"

int main(int argc, char** argv) {
  ros::init(argc, argv, "trocar_sim_endoscope");
  std::signal(SIGTERM, [](int) { ros::requestShutdown(); });
  ros::NodeHandle nh, pn("~");
  namespace rl = trocar::roslink;
  return trocar::roslink::RunNode("trocar_sim_endoscope", [&]() -> int {
    int width = 320;
    std::string out;
    rl::ArmBridgeParams ap;
    ap.command = false;
    pn.param<std::string>("ns", ap.ns, ap.ns);
    pn.param<std::string>("out", out, out);
    pn.param("width", width, width);
    if (width < 64) throw trocar::ConfigError("~width=" + std::to_string(width) + " must be >= 64 px");
    rl::SimEndoscopeModel camera(width);
    const trocar::Vec3 none = trocar::Vec3::Constant(NAN);
    ap.model = rl::MakePsm(rl::DefaultArmFile(), rl::DefaultToolFile(), none, none, none, 0.02, "trocar_sim_endoscope")
                   ->params();
    rl::RosArmPort arm(ap);
    sensor_msgs::CameraInfo li, ri;
    rl::ToCameraInfo(camera.calibration(), "endoscope_left", "endoscope_right", &li, &ri);
    auto lp = nh.advertise<sensor_msgs::Image>("/endoscope/left/image_raw", 1);
    auto rp = nh.advertise<sensor_msgs::Image>("/endoscope/right/image_raw", 1);
    auto lip = nh.advertise<sensor_msgs::CameraInfo>("/endoscope/left/camera_info", 1, true);
    auto rip = nh.advertise<sensor_msgs::CameraInfo>("/endoscope/right/camera_info", 1, true);
    std::set<std::string> states{std::string(trocar::control::ToString(trocar::control::TaskState::kIdle))};
    trocar::control::TaskState heard = trocar::control::TaskState::kIdle;  // the state heard last
    trocar::control::ContactEpisode episode;  // a retraction from contact still counts as contact
    auto ss = nh.subscribe<std_msgs::String>("/trocar/fsm_state", 10, [&](const std_msgs::String::ConstPtr& m) {
      states.insert(m->data);
      for (int k = 0; k < trocar::control::kNumTaskStates; ++k) {
        const auto s = static_cast<trocar::control::TaskState>(k);
        if (trocar::control::ToString(s) == m->data) heard = s;
      }
    });
    double min_instruments = INFINITY, min_tissue_free = INFINITY, min_tissue_contact = INFINITY;
    long index = 0;
    trocar::Vec3 tip = camera.first_tip_W();
    const ros::WallTime start = ros::WallTime::now();
    auto timer = nh.createWallTimer(ros::WallDuration(1.0 / camera.fps()), [&](const ros::WallTimerEvent&) {
      const double t = (ros::WallTime::now() - start).toSec();
      trocar::control::CartesianState m;
      if (arm.measured_cp(t, &m)) tip = m.T_W_tip.translation();  // a dead arm stays where it was seen
      const rl::SimEndoscopeModel::Shot shot = camera.Capture(index++, t, tip);
      const ros::Time stamp = ros::Time::now();
      li.header.stamp = ri.header.stamp = stamp;
      lp.publish(rl::ToImage(shot.left, "endoscope_left", stamp.toSec()));
      rp.publish(rl::ToImage(shot.right, "endoscope_right", stamp.toSec()));
      lip.publish(li);
      rip.publish(ri);
      min_instruments = std::min(min_instruments, shot.clearance_instruments_m);
      double& c = episode.Update(heard, shot.clearance_tissue_m) ? min_tissue_contact : min_tissue_free;
      c = std::min(c, shot.clearance_tissue_m);
    });
    // The simulator yields to the loop it feeds (the closed loop's camera is niced 15 too): it
    // shares the machine with perception and the planner, which a real endoscope does not.
    (void)trocar::control::SetThreadScheduling(0, 15);
    ros::spin();
    // A state never reached (no contact phase) leaves its minimum infinite: written as null.
    const auto finite = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
    const std::string json = nlohmann::json{{"frames", index},
                                            {"min_clearance_instruments_m", finite(min_instruments)},
                                            {"min_clearance_tissue_free_m", finite(min_tissue_free)},
                                            {"min_clearance_tissue_contact_m", finite(min_tissue_contact)},
                                            {"states_heard", states}}
                                 .dump() + "\n";
    if (!out.empty()) {
      trocar::datasets::WriteAllOrNothing({{out, [&](const std::filesystem::path& p) {
        std::ofstream f(p);
        f << json;
        if (!f) throw trocar::Error("cannot write " + p.string());
      }}});
    }
    std::cout << json;
    return 0;
  });
}
