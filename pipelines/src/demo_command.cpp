// `trocar demo [SCENARIO] [--out DIR] [--clock sim|wall]`: the closed loop on the default
// bladder-pushing scenario (or a scenario file), ending with the report.
#include <nlohmann/json.hpp>

#include <cmath>
#include <filesystem>
#include <string>
#include <iostream>
#include <memory>

#include "commands.hpp"
#include "progress_bar.hpp"
#include "trocar/runtime/run_record.hpp"
#include "trocar/runtime/scenario_yaml.hpp"
#include "trocar/runtime/simulated_run.hpp"

namespace trocar::cli {
namespace {

namespace fs = std::filesystem;

struct DemoOptions {
  std::string scenario, task, out = "demo", clock = "sim", arm, tool;
  int working_width = 320;
  int render_width = 0;
  double map_resolution_m = 0.002;
  double latency_s = 0.02;
  double max_duration_s = -1.0;
  bool no_realtime_memory = false;
};

}  // namespace

Action AddDemoCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("demo", "The closed loop on the built-in bladder-pushing scenario, with its report");
  auto o = std::make_shared<DemoOptions>();
  o->arm = runtime::DefaultArmFile().string();
  o->tool = runtime::DefaultToolFile().string();
  cmd->add_option("scenario", o->scenario, "Scenario YAML (default: the built-in bladder-pushing scenario)");
  cmd->add_option("--task", o->task, "Task file (YAML, docs/control.md): replaces the scenario's task");
  cmd->add_option("--out", o->out, "Output folder (metrics.json, report.html, trajectories, maps)")
      ->capture_default_str()
      ->check(OutputFolder());
  cmd->add_option("--clock", o->clock, "sim: simulated clock (deterministic); wall: real time")
      ->check(CLI::IsMember({"sim", "wall"}))->capture_default_str();
  cmd->add_option("--arm", o->arm, "dVRK arm kinematics (JSON)")->capture_default_str();
  cmd->add_option("--tool", o->tool, "dVRK tool kinematics (JSON)")->capture_default_str();
  cmd->add_option("--working-width", o->working_width, "Stereo matching width [px]")->check(FiniteIn(16, 8192))->capture_default_str();
  cmd->add_option("--render-width", o->render_width,
                  "Width the endoscope is rendered at [px] (default: the working width)")
      ->check(FiniteIn(16, 8192));
  cmd->add_option("--map-resolution", o->map_resolution_m, "Tissue map voxel edge [m]")->check(FiniteIn(1e-4, 0.1))
      ->capture_default_str();
  cmd->add_option("--latency", o->latency_s, "Arm command latency [s]")->check(FiniteIn(0, 10))->capture_default_str();
  cmd->add_option("--max-duration", o->max_duration_s, "Stop after this long [s] (default: when the task ends)")
      ->check(CLI::Validator(
          [](std::string& v) -> std::string {
            // CLI::Range lets NaN through (its comparisons are false): the range is checked here.
            double d = NAN;
            try {
              d = std::stod(v);
            } catch (const std::exception&) {
            }
            return d >= 0.01 && d <= 86400.0 ? std::string() : "'" + v + "' is not in [0.01, 86400] s";
          },
          "[0.01, 86400] s"));
  cmd->add_flag("--no-realtime-memory", o->no_realtime_memory,
                "Wall clock: leave glibc's memory policy as it is (to measure what PrepareRealtimeMemory buys)");
  return [o] {
    runtime::SimulatedRunOptions c;
    if (!o->scenario.empty()) c.scenario = runtime::LoadScenario(o->scenario);
    if (!o->task.empty()) c.scenario.task = runtime::LoadTask(o->task);
    c.arm_file = o->arm;
    c.tool_file = o->tool;
    c.loop.clock = o->clock == "wall" ? control::ClockMode::kWall : control::ClockMode::kSimulated;
    c.loop.max_duration_s = o->max_duration_s;
    c.loop.realtime_memory = !o->no_realtime_memory;
    c.working_width = o->working_width;
    c.render_width = o->render_width;
    c.map_resolution_m = o->map_resolution_m;
    c.latency_s = o->latency_s;
    ProgressBar bar("s simulated");
    runtime::LoopHooks hooks;
    hooks.progress = [&](double t, double total) { bar.Update(t, total); };
    const runtime::ClosedLoopResult r = runtime::RunSimulated(c, hooks);
    bar.Finish();
    const nlohmann::json metrics = runtime::WriteRunRecord(fs::path(o->out), r, o->clock);
    std::cout << metrics.dump() << std::endl;
    return runtime::TaskExitCode("demo", r);
  };
}

}  // namespace trocar::cli
