#include "trocar/runtime/task.hpp"

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>
#include <vector>

#include "trocar/common/labels.hpp"
#include "trocar/common/segment.hpp"
#include "trocar/common/status.hpp"
#include "trocar/datasets/simulated_endoscope.hpp"
#include "trocar/perception/stereo_depth.hpp"
#include "trocar/planning/jerk_limited_filter.hpp"
#include "trocar/runtime/scenario_yaml.hpp"

namespace trocar::runtime {
namespace {

namespace fs = std::filesystem;

// Derived task (a sequence without a scenario): the assistant's port sits beside the endoscope's,
// 5 cm to the camera's right and 3 cm behind its tip (laparoscopic ports are placed 5–8 cm apart
// for triangulation, the endoscope's tip a few centimetres inside the wall); the tool starts 4 cm
// inside its port and departs to 5 cm.
const Vec3 kDerivedTrocarC(0.05, 0.0, -0.03);
constexpr double kStartInsideM = 0.04, kSafeInsideM = 0.05;
// The goal is the tissue seen at the image centre: the median point of the central 20 % × 20 %
// window, its normal that of the plane fitted to the window; at least this many valid points.
constexpr int kMinGoalPoints = 30;

CommandedTask DeriveTask(const fs::path& sequence, int working_width, const StereoCalibration& calib,
                         const datasets::StereoFrame& f0) {
  perception::StereoDepthParams dp;
  dp.rectifier.working_width_px = working_width;
  perception::StereoDepth depth(calib, dp);
  const perception::DepthFrame d = depth.Process(f0.left, f0.right);
  std::vector<Vec3> pts;
  const cv::Mat& P = d.points_C;
  for (int r = P.rows * 2 / 5; r < P.rows * 3 / 5; ++r) {
    for (int c = P.cols * 2 / 5; c < P.cols * 3 / 5; ++c) {
      const cv::Vec3f q = P.at<cv::Vec3f>(r, c);
      if (std::isfinite(q[0]) && std::isfinite(q[2])) pts.emplace_back(q[0], q[1], q[2]);
    }
  }
  if (static_cast<int>(pts.size()) < kMinGoalPoints) {
    throw ConfigError(f0.source + ": " + std::to_string(pts.size()) +
                     " depth points in the central 20 % of the first frame, too few to place the default goal; "
                     "give the task with --task");
  }
  Vec3 goal;
  for (int a = 0; a < 3; ++a) {
    std::vector<double> v;
    for (const Vec3& p : pts) v.push_back(p[a]);
    std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
    goal[a] = v[v.size() / 2];
  }
  Vec3 mean = Vec3::Zero();
  for (const Vec3& p : pts) mean += p;
  mean /= static_cast<double>(pts.size());
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (const Vec3& p : pts) cov += (p - mean) * (p - mean).transpose();
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
  Vec3 n = eig.eigenvectors().col(0);
  if (n.dot(-goal) < 0.0) n = -n;  // outward: towards the camera
  CommandedTask t;
  t.name = "derived task on " + sequence.filename().string();
  t.source = "derived from frame " + std::to_string(f0.index) + " (docs/control.md)";
  t.T_W_C = Pose3::Identity();  // W is the left camera's frame
  t.trocar_W = kDerivedTrocarC;
  const Vec3 u = (goal - t.trocar_W).normalized();
  t.tip0_W = t.trocar_W + kStartInsideM * u;
  t.task.goal_W = goal;
  t.task.goal_normal_W = n.normalized();
  t.task.safe_W = t.trocar_W + kSafeInsideM * u;
  return t;
}

}  // namespace

CommandedTask TaskFromScenario(const datasets::Scenario& sc, const std::string& source, const datasets::StereoFrame* f0) {
  const std::size_t ci = datasets::CommandedIndex(sc, source);
  const datasets::InstrumentSpec& tool = sc.instruments[ci];
  CommandedTask t;
  t.name = sc.name;
  t.source = source;
  t.T_W_C = datasets::EndoscopePose(sc.endoscope);
  t.trocar_W = tool.trocar_W;
  t.shaft_radius_m = tool.shaft_radius_m;
  t.task = sc.task;
  t.commanded_label = kLabelFirstInstrument + static_cast<int>(ci);
  // The planned tool starts where the recorded one was in the first frame (else 4 cm inside).
  t.tip0_W = t.trocar_W + kStartInsideM * (sc.task.goal_W - t.trocar_W).normalized();
  if (f0 == nullptr) return t;
  for (const datasets::InstrumentPose& p : f0->instruments) {
    if (p.label == t.commanded_label) t.tip0_W = t.T_W_C * p.tip_C;
  }
  return t;
}

CommandedTask TaskForSequence(const fs::path& task_file, const fs::path& sequence, int working_width,
                              const StereoCalibration& calib, const datasets::StereoFrame& f0) {
  // A task file gives the task alone: the set-up (endoscope pose, trocar, shaft) is the
  // recording's scenario where it has one, else derived from the first frame.
  const bool task_only = !task_file.empty() && IsTaskFile(task_file);
  fs::path file = task_only ? fs::path() : task_file;
  if (file.empty() && !sequence.empty() && fs::is_regular_file(sequence / "scenario.yaml")) file = sequence / "scenario.yaml";
  CommandedTask t = file.empty() ? DeriveTask(sequence, working_width, calib, f0)
                                 : TaskFromScenario(LoadScenario(file), file.string(), &f0);
  if (task_only) {
    t.task = LoadTask(task_file);
    t.source = task_file.string() + " (set-up: " + t.source + ")";
    // The start is 4 cm inside the trocar towards the file's goal unless the recording shows the tool.
    if (t.commanded_label == 0) t.tip0_W = t.trocar_W + kStartInsideM * (t.task.goal_W - t.trocar_W).normalized();
  }
  return t;
}

control::TaskControllerParams TaskParamsFor(const CommandedTask& task, double map_resolution_m) {
  const datasets::TaskSpec& t = task.task;
  control::TaskControllerParams p;
  p.goal_W = t.goal_W;
  p.goal_normal_W = t.goal_normal_W;
  p.push_depth_m = t.push_depth_m;
  p.safe_W = t.safe_W;
  p.appro_s = t.appro_s;
  p.push_s = t.push_s;
  p.release_s = t.release_s;
  p.depart_s = t.depart_s;
  p.fsm.hold_s = t.hold_s;
  p.roll_rad = t.roll_rad;
  p.free_speed_mps = t.free_speed_mps;
  p.contact_speed_mps = t.contact_speed_mps;
  p.local.jerk_limits.reset();
  if (t.max_acceleration_mps2 && t.max_jerk_mps3) p.local.jerk_limits = planning::JerkLimits{*t.max_acceleration_mps2, *t.max_jerk_mps3};
  p.local.ds.tool_radius_m = task.shaft_radius_m;
  p.dtr.tool_radius_m = task.shaft_radius_m;
  // The map's cubes enclose the measured surface, so its faces lie up to one voxel in front of it:
  // the approach pose keeps the safety margin, 6 mm of slack (breathing, stereo noise) and a voxel.
  p.approach_standoff_m = task.shaft_radius_m + p.local.ds.safety_margin_m + 0.006 + map_resolution_m;
  // The whole rod at the approach pose keeps the same gap from the tissue as the tip does (a slanted
  // rod over a convex organ passes closer to it than the tip): else the pose backs off, up to 3 cm.
  p.approach_rod_gap_m = p.approach_standoff_m - task.shaft_radius_m;
  p.max_approach_standoff_m = 0.03;
  // The 20 Hz map of the tool's RCM: 60° about the direction to the goal at 2° × 3° (3,600 rays
  // with the swept cylinder of the shaft radius: well inside the 50 ms of its thread).
  p.map.theta_max_rad = 60.0 * M_PI / 180.0;
  p.map.n_theta = 30;
  p.map.n_phi = 120;
  p.map.r_max_m = 0.25;
  p.rcm_exclusion_m = kCannulaM;
  return p;
}

mapping::DepthMapSpec CommandedDepthMapSpec(const control::TaskControllerParams& tp, const CommandedTask& task) {
  mapping::DepthMapSpec spec = tp.map;
  spec.rcm_W = task.trocar_W;
  spec.axis_W = (task.task.goal_W - task.trocar_W).normalized();
  spec.r_tool_m = task.shaft_radius_m;
  return spec;
}

control::WorldModelParams FrontEndParams(const FrontEndOptions& o, const CommandedTask& task) {
  control::WorldModelParams wp;
  wp.depth.rectifier.working_width_px = o.working_width;
  wp.scene.view_origin_W = task.trocar_W;
  // Two hits make a voxel occupied (single stereo outliers are not obstacles); a sequence of one
  // frame (a SCARED keyframe) has no second view to confirm anything, so there one hit does.
  wp.map.occupancy_threshold = o.single_frame ? 0.5 : 0.75;
  wp.map.resolution_m = o.map_resolution_m;
  wp.depth.matcher.equalize_subpixel = o.refined_depth;
  wp.weigh_map_by_confidence = o.refined_depth;
  if (o.self_check_loop) wp.depth.check_every_n_frames = 0;  // its own loop, off the frame path
  // A recorded commanded instrument is not an obstacle of its replan.
  if (o.commanded_by_trocar) wp.commanded_trocar_W = task.trocar_W;
  return wp;
}

}  // namespace trocar::runtime
