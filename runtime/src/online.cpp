#include "trocar/runtime/online.hpp"

#include <cmath>

#include "trocar/runtime/psm.hpp"
#include "trocar/runtime/scenario_yaml.hpp"
#include "trocar/runtime/sequences.hpp"
#include "trocar/runtime/simulated_run.hpp"
#include "trocar/runtime/sources.hpp"
#include "trocar/datasets/key_reader.hpp"

namespace trocar::runtime {
namespace {

namespace fs = std::filesystem;

fs::path Relative(const fs::path& base, const std::string& p) {
  if (p.empty()) return {};
  const fs::path q(p);
  return q.is_absolute() ? q : base / q;
}

}  // namespace

OnlineConfig LoadOnlineConfig(const fs::path& file) {
  const datasets::InputDocument doc = datasets::LoadYamlInput(file);
  const datasets::KeyNode top(doc);
  top.OnlyKeys({"source", "task", "arm", "working_width", "map_resolution_m", "duration_s", "out"});
  OnlineConfig c;
  c.file = file;
  const fs::path base = file.parent_path();
  if (!top.Has("source")) top.Child("source").Fail("missing (kind: simulated, replay or live)");
  const datasets::KeyNode src = top.Child("source");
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
  c.arm = DefaultArmFile();
  c.tool = DefaultToolFile();
  if (top.Has("arm")) {
    const datasets::KeyNode arm = top.Child("arm");
    arm.OnlyKeys({"kind", "kinematics", "tool", "latency_s"});
    std::string ak = "simulated";
    arm.Get("kind", &ak);
    if (ak != "simulated") arm.Child("kind").Fail("'" + ak + "': only the simulated PSM is built in (a dVRK is driven through the ROS nodes, docs/ros.md)");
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
  // A run of a second's fraction to a day; unset: until the task ends (its phases + the slack).
  if (top.Has("duration_s") && !(c.duration_s >= 0.01 && c.duration_s <= 86400.0)) {
    top.Child("duration_s").Fail(std::to_string(c.duration_s) + ": must be in [0.01, 86400] s");
  }
  if (top.Has("out")) c.out = Relative(base, top.Child("out").String());
  (void)s;
  return c;
}

ClosedLoopResult RunOnline(const OnlineConfig& cfg, const std::function<void(double, double)>& progress) {
  LoopHooks hooks;
  hooks.progress = progress;
  if (cfg.source == SourceKind::kSimulated) {
    SimulatedRunOptions o;
    if (!cfg.scenario.empty()) o.scenario = LoadScenario(cfg.scenario);
    if (!cfg.task.empty()) o.scenario.task = IsTaskFile(cfg.task) ? LoadTask(cfg.task) : LoadScenario(cfg.task).task;
    o.arm_file = cfg.arm;
    o.tool_file = cfg.tool;
    o.loop.clock = control::ClockMode::kWall;
    o.loop.max_duration_s = cfg.duration_s;
    o.working_width = cfg.working_width;
    o.map_resolution_m = cfg.map_resolution_m;
    o.latency_s = cfg.latency_s;
    return RunSimulated(o, hooks);
  }
  datasets::OpenOptions oo;
  oo.calibration = cfg.calibration;
  oo.layout = cfg.layout;
  const bool live = cfg.source == SourceKind::kLive;
  SequenceSourceOptions so;
  so.mode = live ? SequenceMode::kLive : SequenceMode::kReplay;
  so.speed = cfg.speed;
  so.repeat = cfg.repeat;
  so.fps = cfg.fps;
  SequenceSource source(
      [&]() { return live ? datasets::OpenStereoCamera(cfg.device, oo) : OpenAnySequence(cfg.sequence, oo); }, so,
      live ? "camera " + cfg.device : cfg.sequence.string());
  // The first frame sets up the task (derived from it when no task file is given).
  CommandedTask task = TaskForSequence(cfg.task, live ? fs::path() : cfg.sequence, cfg.working_width,
                                       source.calibration(), source.first_frame());
  if (task.name.empty()) task.name = live ? "camera " + cfg.device : cfg.sequence.string();
  source.SetTask(task);
  FrontEndOptions fe;
  fe.working_width = cfg.working_width;
  fe.map_resolution_m = cfg.map_resolution_m;
  fe.commanded_by_trocar = true;
  const std::unique_ptr<control::SimulatedRcmArm> psm = MakeSimulatedPsm(
      cfg.arm, cfg.tool, task.trocar_W, task.task.goal_W, task.tip0_W, cfg.latency_s, "task '" + task.name + "' (" + task.source + ")");
  LoopSettings ls;
  ls.clock = control::ClockMode::kWall;
  ls.max_duration_s = cfg.duration_s;
  ClosedLoop loop(task, FrontEndParams(fe, task), TaskParamsFor(task, cfg.map_resolution_m), &source, psm.get(), ls);
  return loop.Run(hooks);
}

}  // namespace trocar::runtime
