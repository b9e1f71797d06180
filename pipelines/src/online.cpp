#include "online.hpp"

#include <chrono>
#include <cmath>
#include <mutex>
#include <sstream>

#include "offline.hpp"
#include "yaml_node.hpp"

namespace trocar::cli {
namespace {

namespace fs = std::filesystem;

fs::path Relative(const fs::path& base, const std::string& p) {
  if (p.empty()) return {};
  const fs::path q(p);
  return q.is_absolute() ? q : base / q;
}

}  // namespace

OnlineConfig LoadOnlineConfig(const fs::path& file) {
  const YamlNode top(LoadYamlFile(file.string()), file.string(), "");
  top.OnlyKeys({"source", "task", "arm", "working_width", "map_resolution_m", "duration_s", "out"});
  OnlineConfig c;
  c.file = file;
  const fs::path base = file.parent_path();
  if (!top.Has("source")) top.Child("source").Fail("missing (kind: simulated, replay or live)");
  const YamlNode src = top.Child("source");
  src.OnlyKeys({"kind", "scenario", "sequence", "device", "layout", "calibration", "speed", "repeat", "fps"});
  std::string kind, s;
  src.Get("kind", &kind);
  if (kind == "simulated") c.source = SourceKind::kSimulated;
  else if (kind == "replay") c.source = SourceKind::kReplay;
  else if (kind == "live") c.source = SourceKind::kLive;
  else src.Child("kind").Fail("'" + kind + "' is not simulated, replay or live");
  if (src.Has("scenario")) c.scenario = Relative(base, src.Child("scenario").String());
  if (src.Has("sequence")) c.sequence = Relative(base, src.Child("sequence").String());
  if (src.Has("calibration")) c.calibration = Relative(base, src.Child("calibration").String());
  src.Get("device", &c.device);
  std::string layout = "side_by_side";
  src.Get("layout", &layout);
  if (layout == "stacked") c.layout = datasets::StereoLayout::kStacked;
  else if (layout != "side_by_side") src.Child("layout").Fail("'" + layout + "' is not stacked or side_by_side");
  src.Get("speed", &c.speed);
  if (!(c.speed > 0.0)) src.Child("speed").Fail("must be > 0");
  src.Get("repeat", &c.repeat);
  src.Get("fps", &c.fps);
  if (!(c.fps > 0.0)) src.Child("fps").Fail("must be > 0");
  if (c.source == SourceKind::kReplay && c.sequence.empty()) src.Child("sequence").Fail("missing (a replay needs it)");
  if (c.source == SourceKind::kLive && c.device.empty()) src.Child("device").Fail("missing (a live source needs it)");
  if (c.source == SourceKind::kLive && c.calibration.empty()) src.Child("calibration").Fail("missing (a live camera needs it)");
  if (top.Has("task")) c.task = Relative(base, top.Child("task").String());
  c.arm = fs::path(TROCAR_DATA_DIR) / "dvrk" / "kinematic_PSM.json";
  c.tool = fs::path(TROCAR_DATA_DIR) / "dvrk" / "tool_LARGE_NEEDLE_DRIVER_400006.json";
  if (top.Has("arm")) {
    const YamlNode arm = top.Child("arm");
    arm.OnlyKeys({"kind", "kinematics", "tool", "latency_s"});
    std::string ak = "simulated";
    arm.Get("kind", &ak);
    if (ak != "simulated") arm.Child("kind").Fail("'" + ak + "': only the simulated PSM is built in (the ROS bridge is issue 9)");
    if (arm.Has("kinematics")) c.arm = Relative(base, arm.Child("kinematics").String());
    if (arm.Has("tool")) c.tool = Relative(base, arm.Child("tool").String());
    arm.Get("latency_s", &c.latency_s);
    if (!(c.latency_s >= 0.0)) arm.Child("latency_s").Fail("must be >= 0");
  }
  top.Get("working_width", &c.working_width);
  if (c.working_width <= 0) top.Child("working_width").Fail("must be > 0");
  top.Get("map_resolution_m", &c.map_resolution_m);
  if (!(c.map_resolution_m > 0.0)) top.Child("map_resolution_m").Fail("must be > 0");
  top.Get("duration_s", &c.duration_s);
  if (top.Has("out")) c.out = Relative(base, top.Child("out").String());
  (void)s;
  return c;
}

ClosedLoopResult RunSequenceLoop(const OnlineConfig& cfg, const std::function<void(double, double)>& progress) {
  const auto wall0 = std::chrono::steady_clock::now();
  datasets::OpenOptions oo;
  oo.calibration = cfg.calibration;
  oo.layout = cfg.layout;
  const auto open = [&] {
    return cfg.source == SourceKind::kLive ? datasets::OpenStereoCamera(cfg.device, oo) : datasets::OpenSequence(cfg.sequence, oo);
  };
  std::unique_ptr<datasets::StereoSequence> seq = open();
  const std::string what = cfg.source == SourceKind::kLive ? "camera " + cfg.device : cfg.sequence.string();
  // The first frame sets up the task (derived from it when no task file is given).
  datasets::StereoFrame first;
  for (int tries = 0;; ++tries) {
    std::string problem;
    const datasets::ReadResult r = seq->Next(&first, &problem);
    if (r == datasets::ReadResult::kFrame) break;
    if (r == datasets::ReadResult::kEnd || tries > 16) throw InputError(what + ": no readable frame");
  }
  const StereoCalibration calib = seq->calibration();
  const OfflineTask task = TaskForSequence(cfg.task, cfg.source == SourceKind::kLive ? fs::path() : cfg.sequence,
                                           cfg.working_width, calib, first);
  control::WorldModelParams wp = SequenceFrontEndParams(cfg.working_width, task, false);
  wp.map.resolution_m = cfg.map_resolution_m;
  wp.depth.check_every_n_frames = 0;  // the self-check runs in its own loop, off the frame path
  control::WorldModel world(calib, task.T_W_C, wp);
  control::WorldMailbox mailbox;
  const std::unique_ptr<control::SimulatedRcmArm> psm = MakeSimulatedPsm(
      cfg.arm, cfg.tool, task.trocar_W, task.task.goal_W, task.tip0_W, cfg.latency_s, "task '" + task.name + "' (" + task.source + ")");
  control::SimulatedRcmArm& arm = *psm;
  const control::TaskControllerParams tp = TaskParamsFor(task.task, task.shaft_radius_m, cfg.map_resolution_m);
  control::TaskController controller(tp, &arm, &mailbox);

  ClosedLoopResult res;
  res.goal_W = task.task.goal_W;
  res.approach_W = controller.approach_W();
  res.push_W = controller.push_W();
  res.safe_W = task.task.safe_W;
  const datasets::TaskSpec& ts = task.task;
  const double full = 0.5 + ts.appro_s + ts.push_s + ts.hold_s + ts.release_s + ts.depart_s + 15.0;
  const double duration = cfg.duration_s >= 0.0 ? cfg.duration_s : full;
  const double period = cfg.source == SourceKind::kLive ? 1.0 / cfg.fps : 0.05;

  // The source thread: a replay releases each frame once the wall clock reaches its stamp (older
  // unread frames are dropped, as a camera's would be); a camera delivers frames as they come.
  struct Captured {
    long n = 0;
    datasets::StereoFrame frame;
    double t_s = 0.0;
  };
  std::mutex mu;
  std::shared_ptr<const Captured> captured;
  long released = 0, perceived = -1;
  double replay_offset = -first.stamp_s;  // wall time of a stamp: (stamp + offset) / speed
  std::optional<datasets::StereoFrame> next = std::move(first);
  bool dark = false;
  control::Scheduler sched;
  sched.AddLoop("camera", period / 2.0, [&](double t) {
    if (dark) return;
    std::optional<datasets::StereoFrame> newest;
    while (next && (cfg.source == SourceKind::kLive || (next->stamp_s + replay_offset) / cfg.speed <= t)) {
      newest = std::move(next);
      next.reset();
      datasets::StereoFrame f;
      std::string problem;
      datasets::ReadResult r = seq->Next(&f, &problem);
      if (r == datasets::ReadResult::kEnd && cfg.repeat && cfg.source == SourceKind::kReplay) {
        seq = open();  // start over: its stamps continue after the last one
        replay_offset = newest->stamp_s + replay_offset + 1.0 / 20.0;
        r = seq->Next(&f, &problem);
      }
      while (r == datasets::ReadResult::kSkipped) r = seq->Next(&f, &problem);
      if (r == datasets::ReadResult::kFrame) next = std::move(f);
      if (cfg.source == SourceKind::kLive) break;  // one grab per tick
    }
    if (!next && !newest) dark = true;  // the recording ended: perception goes stale
    if (!newest) return;
    auto c = std::make_shared<Captured>();
    c->n = released++;
    c->t_s = t;
    c->frame = std::move(*newest);
    std::lock_guard<std::mutex> lock(mu);
    captured = std::move(c);
  }, {.nice = 5, .best_effort = true});
  int perception_loop = -1;
  perception_loop = sched.AddLoop("perception", period, [&](double t) {
    std::shared_ptr<const Captured> c;
    {
      std::lock_guard<std::mutex> lock(mu);
      c = captured;
    }
    if (!c || c->n == perceived) return;
    // Its deadline is the next frame: frames the source released and perception never took.
    if (c->n > perceived + 1) sched.AddMisses(perception_loop, c->n - perceived - 1);
    perceived = c->n;
    control::CartesianState m;
    arm.measured_cp(t, &m);
    FrameRecord rec;
    rec.t_s = c->t_s;
    rec.state = controller.state();
    rec.tip_W = m.T_W_tip.translation();
    rec.perception = world.Process(c->frame.left, c->frame.right, c->t_s, {{task.trocar_W, rec.tip_W}, task.shaft_radius_m}, &mailbox);
    // Clearances against what was perceived (the ground truth is the offline job's).
    const std::shared_ptr<const control::WorldSnapshot> w = mailbox.Latest();
    if (const auto rod = ClipFromRcm({{task.trocar_W, rec.tip_W}, task.shaft_radius_m}, task.trocar_W, kCannulaM); rod && w) {
      if (const auto d = w->scene->DistanceToTissue(*rod, 0.25)) rec.clearance_tissue_m = d->distance_m;
      for (const auto& tr : w->instruments) {
        rec.clearance_instruments_m = std::min(rec.clearance_instruments_m, Distance(*rod, tr.capsule()).distance_m);
        rec.other_tips_W.push_back(tr.tip_W);
      }
    }
    if (c->n % 40 == 0) res.kept_frames.emplace_back(c->t_s, OverlayFrame(c->frame.left, world.last_segmentation().labels, rec.state, c->t_s));
    res.frames.push_back(std::move(rec));
    if (progress) progress(t, duration);
  }, {.realtime_priority = 5, .source_driven = true});  // below the planner threads, above the source
  sched.AddLoop("self-check", 0.75, [&](double) { world.RunSelfCheck(); }, {.nice = 10, .best_effort = true});
  AddPlannerLoops(&sched, &controller, 0.5, true);
  res.realtime_memory = control::PrepareRealtimeMemory();
  sched.Run(control::ClockMode::kWall, duration, [&] { return controller.finished(); });
  CollectRunResult(sched, controller, world, wall0, &res);
  return res;
}

}  // namespace trocar::cli
