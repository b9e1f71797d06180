// `trocar online --config FILE [--out DIR]`: the live loop on the wall clock on a simulated,
// replayed or live stereo source, driving the arm interface; ends with the run's outputs.
#include <nlohmann/json.hpp>

#include <iostream>
#include <memory>

#include "commands.hpp"
#include "progress_bar.hpp"
#include "trocar/runtime/online.hpp"
#include "trocar/runtime/run_record.hpp"

namespace trocar::cli {

Action AddOnlineCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("online", "The live loop on the wall clock (simulated, replayed or live source)");
  auto config = std::make_shared<std::string>(), out = std::make_shared<std::string>();
  cmd->add_option("--config", *config, "Online configuration (YAML; docs/control.md)")->required();
  cmd->add_option("--out", *out, "Output folder (default: the configuration's out, else online)")->check(OutputFolder());
  return [config, out] {
    runtime::OnlineConfig cfg = runtime::LoadOnlineConfig(*config);
    if (!out->empty()) cfg.out = *out;
    if (cfg.out.empty()) cfg.out = "online";
    ProgressBar bar("s");
    const runtime::ClosedLoopResult r = runtime::RunOnline(cfg, [&](double t, double total) { bar.Update(t, total); });
    bar.Finish();
    const char* kinds[] = {"simulated", "replay", "live"};
    const nlohmann::json metrics =
        runtime::WriteRunRecord(cfg.out, r, "wall", {{"source", kinds[static_cast<int>(cfg.source)]}});
    std::cout << metrics.dump() << std::endl;
    return runtime::TaskExitCode("online", r);
  };
}

}  // namespace trocar::cli
