// `trocar online --config FILE [--out DIR]`: the live loop on the wall clock on a simulated,
// replayed or live stereo source, driving the arm interface; ends with the run's outputs.
#include <nlohmann/json.hpp>

#include <iostream>
#include <memory>

#include "commands.hpp"
#include "online.hpp"
#include "run_outputs.hpp"
#include "scenario_yaml.hpp"

namespace trocar::cli {

Action AddOnlineCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("online", "The live loop on the wall clock (simulated, replayed or live source)");
  auto config = std::make_shared<std::string>(), out = std::make_shared<std::string>();
  cmd->add_option("--config", *config, "Online configuration (YAML; docs/control.md)")->required();
  cmd->add_option("--out", *out, "Output folder (default: the configuration's out, else online)");
  return [config, out] {
    OnlineConfig cfg = LoadOnlineConfig(*config);
    if (!out->empty()) cfg.out = *out;
    if (cfg.out.empty()) cfg.out = "online";
    ClosedLoopOptions c;
    c.clock = control::ClockMode::kWall;
    c.arm_file = cfg.arm;
    c.tool_file = cfg.tool;
    c.working_width = cfg.working_width;
    c.map_resolution_m = cfg.map_resolution_m;
    c.latency_s = cfg.latency_s;
    c.max_duration_s = cfg.duration_s;
    ProgressBar bar("s");
    const auto update = [&](double t, double total) { bar.Update(t, total); };
    ClosedLoopResult r;
    nlohmann::json extra = nlohmann::json::object();
    if (cfg.source == SourceKind::kSimulated) {
      c.scenario = cfg.scenario.empty() ? datasets::DefaultScenario() : LoadScenario(cfg.scenario);
      r = RunClosedLoop(c, update);
      extra["source"] = "simulated";
    } else {
      c.scenario.name = cfg.source == SourceKind::kLive ? "camera " + cfg.device : cfg.sequence.string();
      r = RunSequenceLoop(cfg, update);
      extra["source"] = cfg.source == SourceKind::kLive ? "live" : "replay";
      extra["clearance_reference"] = "perceived map and tracks";
    }
    bar.Finish();
    const nlohmann::json metrics = WriteClosedLoopOutputs(cfg.out, c, r, "wall", extra);
    std::cout << metrics.dump() << std::endl;
    return TaskExitCode("online", r);
  };
}

}  // namespace trocar::cli
