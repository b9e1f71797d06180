#include "closed_loop.hpp"

#include <opencv2/imgproc.hpp>

#include <chrono>
#include <mutex>
#include <cmath>
#include <sstream>

#include "trocar/common/labels.hpp"
#include "trocar/common/segment.hpp"
#include "trocar/datasets/dvrk_io.hpp"

namespace trocar::cli {
namespace {

using control::TaskState;

// True surface gap between the commanded tool's capsules and the tissue triangles (exact
// segment–triangle distances; a triangle whose first vertex is farther than the best gap plus
// its longest edge cannot be nearer).
double TissueGap(const std::vector<Capsule>& tool, const std::vector<datasets::SyntheticRenderer::LabelledTriangle>& tris) {
  double best = INFINITY;
  for (const Capsule& c : tool) {
    double best_axis = INFINITY;
    for (const auto& t : tris) {
      const double edge = std::max({(t.b - t.a).norm(), (t.c - t.b).norm(), (t.a - t.c).norm()});
      if ((ClosestPointOnSegment(c.axis, t.a) - t.a).norm() - edge > best_axis) continue;
      best_axis = std::min(best_axis, SegmentTriangleDistance(c.axis, t.a, t.b, t.c));
    }
    best = std::min(best, best_axis - c.radius_m);
  }
  return best;
}

}  // namespace

cv::Mat OverlayFrame(const cv::Mat& left, const cv::Mat& labels_w, TaskState s, double t) {
  cv::Mat out = left.clone();
  cv::Mat labels;
  cv::resize(labels_w, labels, left.size(), 0, 0, cv::INTER_NEAREST);
  for (int r = 0; r < out.rows; ++r) {
    auto* px = out.ptr<cv::Vec3b>(r);
    const auto* l = labels.ptr<std::uint16_t>(r);
    for (int c = 0; c < out.cols; ++c) {
      if (l[c] >= kLabelFirstInstrument && l[c] < kLabelTissue) {
        px[c] = cv::Vec3b(static_cast<uchar>(px[c][0] / 2 + 127), static_cast<uchar>(px[c][1] / 2),
                          static_cast<uchar>(px[c][2] / 2));
      }
    }
  }
  char buf[96];
  std::snprintf(buf, sizeof buf, "t = %.2f s  %s", t, std::string(control::ToString(s)).c_str());
  cv::putText(out, buf, cv::Point(12, 28), cv::FONT_HERSHEY_SIMPLEX, 0.7, cv::Scalar(255, 255, 255), 2);
  return out;
}

std::optional<Capsule> ClipFromRcm(const Capsule& c, const Vec3& rcm, double clip) {
  Capsule out = c;
  const Vec3 u = c.axis.b - c.axis.a;
  const double len = u.norm();
  if (len <= 0.0) return (c.axis.a - rcm).norm() > clip ? std::optional<Capsule>(c) : std::nullopt;
  const Vec3 d = u / len;
  const double sa = (c.axis.a - rcm).dot(d), sb = (c.axis.b - rcm).dot(d);
  if (sb <= clip) return std::nullopt;
  if (sa < clip) out.axis.a = c.axis.a + (clip - sa) * d;
  return out;
}

std::unique_ptr<control::SimulatedRcmArm> MakeSimulatedPsm(const std::filesystem::path& arm_file,
                                                           const std::filesystem::path& tool_file,
                                                           const Vec3& trocar, const Vec3& goal_W,
                                                           const Vec3& tip0, double latency_s,
                                                           const std::string& who) {
  const DhChain chain = datasets::ReadDvrkArmWithTool(arm_file, tool_file);
  std::vector<double> qz(chain.size(), 0.0);
  qz[2] = std::clamp(0.1, chain.joints()[2].q_min, chain.joints()[2].q_max);
  control::SimulatedRcmArmParams ap;
  ap.chain = chain;
  ap.T_W_base.setIdentity();
  ap.T_W_base.translation() = trocar;
  ap.T_W_base.linear() = Eigen::Quaterniond::FromTwoVectors(chain.T_base_tip(qz).translation().normalized(),
                                                            (goal_W - trocar).normalized())
                             .toRotationMatrix();
  ap.latency_s = latency_s;
  control::JointState hint, q0js;
  hint.size = chain.size();
  for (std::size_t i = 0; i < chain.size(); ++i) hint.position[i] = qz[i];
  control::Reachability why;
  if (control::SimulatedRcmArm(ap, qz, 0.0).InverseKinematics(tip0, hint, &q0js, &why) != Status::kOk) {
    throw InputError(who + ": its first tip is outside the PSM's workspace: " + why.reason.data());
  }
  std::vector<double> q0(q0js.position.begin(), q0js.position.begin() + static_cast<long>(chain.size()));
  return std::make_unique<control::SimulatedRcmArm>(ap, q0, 0.0);
}

void AddPlannerLoops(control::Scheduler* sched, control::TaskController* controller, double start_delay_s,
                     bool wall) {
  // On the wall clock the planner threads run SCHED_FIFO where allowed (the 200 Hz one highest) and
  // perception niced: a busy perception frame never delays the modulation.
  sched->AddLoop("maps", 0.05, [controller](double t) { controller->StepMaps(t); },
                 {.realtime_priority = wall ? 10 : 0});
  sched->AddLoop("dtr", 0.01, [controller, start_delay_s](double t) {
    if (t >= start_delay_s) controller->Start();
    controller->StepGlobal(t);
  }, {.realtime_priority = wall ? 20 : 0});
  sched->AddLoop("ds", 0.005, [controller](double t) { controller->StepLocal(t); },
                 {.realtime_priority = wall ? 30 : 0});
  sched->AddLoop("arm", 0.05, [controller](double t) { controller->StepArm(t); },
                 {.realtime_priority = wall ? 25 : 0});
}

void CollectRunResult(const control::Scheduler& sched, const control::TaskController& controller,
                      const control::WorldModel& world, std::chrono::steady_clock::time_point wall0,
                      ClosedLoopResult* res) {
  std::ostringstream bt;
  world.tissue_map().WriteBinary(bt);
  CollectRunResult(sched, controller, bt.str(), wall0, res);
}

void CollectRunResult(const control::Scheduler& sched, const control::TaskController& controller,
                      std::string tissue_map_bt, std::chrono::steady_clock::time_point wall0,
                      ClosedLoopResult* res) {
  res->loops = sched.stats();
  res->planned = controller.planned();
  res->executed = controller.executed();
  const control::TaskFsm& fsm = controller.fsm();
  for (std::size_t i = 0; i < fsm.num_logged(); ++i) res->transitions.push_back(fsm.transition(i));
  res->states_visited = fsm.visited();
  res->final_state = fsm.state();
  res->completed = fsm.completed();
  res->goal_error_m = -INFINITY;
  for (TaskState s : {TaskState::kAppro, TaskState::kPush, TaskState::kRelease, TaskState::kDepart}) {
    const double e = controller.phase_goal_error_m(s);
    if (std::isnan(e)) continue;
    res->phase_errors.emplace_back(std::string(control::ToString(s)), e);
    res->goal_error_m = std::max(res->goal_error_m, e);
  }
  if (res->phase_errors.empty()) res->goal_error_m = NAN;
  for (const FrameRecord& f : res->frames) {
    res->min_clearance_instruments_m = std::min(res->min_clearance_instruments_m, f.clearance_instruments_m);
    double& c = control::IsContactState(f.state) ? res->min_clearance_tissue_contact_m : res->min_clearance_tissue_free_m;
    c = std::min(c, f.clearance_tissue_m);
  }
  res->last_depth_map = controller.depth_map();
  controller.ControlPoints(&res->cps, &res->original_cps);
  res->tissue_map_bt = std::move(tissue_map_bt);
  res->wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
}

control::TaskControllerParams TaskParamsFor(const datasets::TaskSpec& t, double shaft_radius_m,
                                            double map_resolution_m) {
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
  p.local.ds.tool_radius_m = shaft_radius_m;
  p.dtr.tool_radius_m = shaft_radius_m;
  // The map's cubes enclose the measured surface, so its faces lie up to one voxel in front of it:
  // the approach pose keeps the safety margin, 6 mm of slack (breathing, stereo noise) and a voxel.
  p.approach_standoff_m = shaft_radius_m + p.local.ds.safety_margin_m + 0.006 + map_resolution_m;
  // The 20 Hz map of the tool's RCM: 60° about the direction to the goal at 2° × 3° (3,600 rays
  // with the swept cylinder of the shaft radius: well inside the 50 ms of its thread).
  p.map.theta_max_rad = 60.0 * M_PI / 180.0;
  p.map.n_theta = 30;
  p.map.n_phi = 120;
  p.map.r_max_m = 0.25;
  p.rcm_exclusion_m = kCannulaM;
  return p;
}

std::size_t CommandedIndex(const datasets::Scenario& sc, const std::string& who) {
  for (std::size_t i = 0; i < sc.instruments.size(); ++i) {
    if (sc.instruments[i].name == sc.task.commanded_instrument) return i;
  }
  throw InputError(who + ": task.commanded_instrument names no instrument");
}

SimulatedEndoscope::SimulatedEndoscope(const datasets::Scenario& sc)
    : sc_(sc), ci_(CommandedIndex(sc, "scenario")), renderer_(sc) {}

Vec3 SimulatedEndoscope::first_tip_W() const { return renderer_.ScriptedStates(0.0)[ci_].tip_W; }

SimulatedEndoscope::Shot SimulatedEndoscope::Capture(long index, double t, const Vec3& tip, std::size_t ji,
                                                     const std::optional<Vec3>& jump_tip_W) {
  std::vector<datasets::InstrumentState> states = renderer_.ScriptedStates(t);
  states[ci_].tip_W = tip;
  states[ci_].wrist.reset();  // the arm keeps the wrist straight
  if (jump_tip_W && ji < states.size()) {
    states[ji].tip_W = *jump_tip_W;
    states[ji].wrist.reset();
  }
  Shot shot;
  shot.frame = renderer_.Render(index, t, &states);
  FrameRecord& rec = shot.rec;
  rec.t_s = t;
  rec.tip_W = tip;
  std::vector<Capsule> mine, others;
  for (const auto& cap : renderer_.Capsules()) {
    (cap.label == kLabelFirstInstrument + ci_ ? mine : others).push_back(cap.capsule);
  }
  for (std::size_t i = 0; i < states.size(); ++i) {
    if (i != ci_) rec.other_tips_W.push_back(states[i].tip_W);
  }
  for (const Capsule& a : mine) {
    for (const Capsule& b : others) rec.clearance_instruments_m = std::min(rec.clearance_instruments_m, Distance(a, b).distance_m);
  }
  std::vector<Capsule> inside;
  for (const Capsule& a : mine) {
    if (const auto clipped = ClipFromRcm(a, tool().trocar_W, kCannulaM)) inside.push_back(*clipped);
  }
  rec.clearance_tissue_m = TissueGap(inside, renderer_.Triangles());
  return shot;
}

datasets::Scenario RenderedScenario(datasets::Scenario sc, int w, const std::optional<Vec3>& goal_W) {
  if (goal_W) sc.task.goal_W = *goal_W;
  if (w != sc.endoscope.width) {
    sc.endoscope.height = static_cast<int>(std::lround(double(sc.endoscope.height) * w / sc.endoscope.width));
    sc.endoscope.width = w;
  }
  sc.Validate();
  return sc;
}

control::WorldModelParams ClosedLoopWorldParams(int working_width, double map_resolution_m, const Vec3& trocar_W) {
  control::WorldModelParams wp;
  wp.depth.rectifier.working_width_px = working_width;
  wp.scene.view_origin_W = trocar_W;
  wp.map.occupancy_threshold = 0.75;  // two hits: single stereo outliers are not obstacles
  wp.map.resolution_m = map_resolution_m;
  wp.depth.check_every_n_frames = 0;  // the self-check runs in its own loop, off the frame path
  return wp;
}

double RunDuration(const ClosedLoopOptions& o, const datasets::TaskSpec& t) {
  const double full = o.start_delay_s + t.appro_s + t.push_s + t.hold_s + t.release_s + t.depart_s + o.slack_s;
  return o.max_duration_s >= 0.0 ? std::min(o.max_duration_s, full) : full;
}

ClosedLoopResult StartResult(const control::TaskController& controller, const datasets::TaskSpec& task) {
  ClosedLoopResult res;
  res.goal_W = task.goal_W;
  res.approach_W = controller.approach_W();
  res.push_W = controller.push_W();
  res.safe_W = task.safe_W;
  return res;
}

ClosedLoopResult RunClosedLoop(const ClosedLoopOptions& o, const std::function<void(double, double)>& progress) {
  const auto wall0 = std::chrono::steady_clock::now();
  const datasets::Scenario sc = RenderedScenario(o.scenario, o.render_width > 0 ? o.render_width : o.working_width, o.goal_W);
  SimulatedEndoscope camera(sc);
  const std::size_t ci = camera.commanded();
  std::size_t ji = sc.instruments.size();
  for (std::size_t i = 0; i < sc.instruments.size(); ++i) {
    if (sc.instruments[i].name == o.jump_instrument) ji = i;
  }
  const datasets::InstrumentSpec& tool = sc.instruments[ci];
  const Vec3 trocar = tool.trocar_W;
  const datasets::SyntheticRenderer& renderer = camera.renderer();

  const std::unique_ptr<control::SimulatedRcmArm> psm =
      MakeSimulatedPsm(o.arm_file, o.tool_file, trocar, sc.task.goal_W, camera.first_tip_W(),
                       o.latency_s, "scenario: instrument '" + tool.name + "'");
  control::ArmPort& arm = o.external_arm != nullptr ? *o.external_arm : static_cast<control::ArmPort&>(*psm);

  control::WorldMailbox mailbox;
  control::WorldModel world(renderer.calibration(), renderer.T_W_C(),
                            ClosedLoopWorldParams(o.working_width, o.map_resolution_m, trocar));
  control::TaskControllerParams tp = TaskParamsFor(sc.task, tool.shaft_radius_m, o.map_resolution_m);
  control::TaskController controller(tp, &arm, &mailbox);
  ClosedLoopResult res = StartResult(controller, sc.task);
  const double duration = RunDuration(o, sc.task);
  res.frames.reserve(static_cast<std::size_t>(duration * sc.fps) + 2);
  long frame_index = 0;
  control::Scheduler sched;
  const bool wall = o.clock == control::ClockMode::kWall;
  if (wall && o.realtime_memory) res.realtime_memory = control::PrepareRealtimeMemory();
  // The camera (the simulator: render the scene with the arm's measured tool, and take the true
  // clearances at that instant) and perception are separate loops: on the wall clock the camera is
  // its own thread, as an endoscope is its own device, and perception takes its newest frame.
  struct Captured {
    long index = 0;
    datasets::StereoFrame frame;
    FrameRecord rec;
  };
  Vec3 camera_tip = camera.first_tip_W();
  std::mutex camera_mu;
  std::shared_ptr<const Captured> captured;
  long perceived_index = -1;
  sched.AddLoop("camera", 1.0 / sc.fps, [&](double t) {
    if (o.perception_stops_at_s >= 0.0 && t >= o.perception_stops_at_s) return;  // the camera went dark
    control::CartesianState m;
    if (arm.measured_cp(t, &m)) camera_tip = m.T_W_tip.translation();  // a dead arm stays where it was seen
    const TaskState state = controller.state();
    auto c = std::make_shared<Captured>();
    c->index = frame_index++;
    const bool jumped = o.jump_at_s >= 0.0 && t >= o.jump_at_s;
    SimulatedEndoscope::Shot shot = camera.Capture(c->index, t, camera_tip, ji, jumped ? std::optional<Vec3>(o.jump_tip_W) : std::nullopt);
    c->frame = std::move(shot.frame);
    c->rec = std::move(shot.rec);
    c->rec.state = state;
    std::lock_guard<std::mutex> lock(camera_mu);
    captured = std::move(c);
  }, {.nice = wall ? 15 : 0, .best_effort = true});
  int perception_loop = -1;
  perception_loop = sched.AddLoop("perception", 1.0 / sc.fps, [&](double t) {
    std::shared_ptr<const Captured> c;
    {
      std::lock_guard<std::mutex> lock(camera_mu);
      c = captured;
    }
    if (!c || c->index == perceived_index) return;  // no new frame
    // Its deadline is the next frame: frames the camera delivered and perception never took.
    if (c->index > perceived_index + 1) sched.AddMisses(perception_loop, c->index - perceived_index - 1);
    perceived_index = c->index;
    FrameRecord rec = c->rec;
    const double stamp = rec.t_s;  // the frame's capture time
    rec.perception = world.Process(c->frame.left, c->frame.right, stamp,
                                   Capsule{{trocar, rec.tip_W}, tool.shaft_radius_m}, &mailbox);
    if (o.keep_frame_every > 0 && c->index % o.keep_frame_every == 0) {
      res.kept_frames.emplace_back(stamp, OverlayFrame(c->frame.left, world.last_segmentation().labels, rec.state, stamp));
    }
    res.frames.push_back(std::move(rec));
    if (progress) progress(t, duration);
  }, {.realtime_priority = wall ? 5 : 0, .source_driven = true});
  // The stereo self-check every 1.5 s (every other run checks a frame the previous one asked for).
  sched.AddLoop("self-check", 0.75, [&](double) { world.RunSelfCheck(); }, {.nice = wall ? 10 : 0, .best_effort = true});
  AddPlannerLoops(&sched, &controller, o.start_delay_s, wall);
  sched.Run(o.clock, duration, [&] { return controller.finished(); });
  CollectRunResult(sched, controller, world, wall0, &res);
  return res;
}

}  // namespace trocar::cli
