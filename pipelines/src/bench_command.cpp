// `trocar bench closed-loop SCENARIO_DIR --out DIR [--jobs N]`: the closed-loop suite
// (runtime/closed_loop_bench.hpp): every scene through `trocar demo`, one JSON line per scene on
// stdout, results.csv, results.md, summary.json and report.html in DIR.
#include <filesystem>
#include <iostream>
#include <memory>
#include <thread>

#include "commands.hpp"
#include "progress_bar.hpp"
#include "trocar/runtime/closed_loop_bench.hpp"

namespace trocar::cli {

Action AddBenchCommand(CLI::App& app) {
  auto* bench = app.add_subcommand("bench", "Benchmarks over many scenes (closed-loop)");
  bench->require_subcommand(1, 1);
  auto* cl = bench->add_subcommand("closed-loop", "Run every scenario of a folder through the closed loop and report");
  auto o = std::make_shared<runtime::ClosedLoopBenchOptions>();
  o->jobs = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  auto scenes = std::make_shared<std::string>();
  auto out = std::make_shared<std::string>();
  cl->add_option("scenes", *scenes, "Folder of scenario YAML files (trocar sim scenarios writes them)")->required();
  cl->add_option("--out", *out, "Output folder")->required()->check(OutputFolder());
  cl->add_option("--jobs", o->jobs, "Scenes run at once (default: the cores)")->check(CLI::Range(1, 256));
  cl->add_option("--max-duration", o->max_duration_s, "Each run's limit [s] (default: demo's own)");
  return [o, scenes, out] {
    o->scenes = *scenes;
    o->out = *out;
    o->executable = std::filesystem::read_symlink("/proc/self/exe");
    ProgressBar bar("scenes");
    const auto rows = runtime::RunClosedLoopBench(*o, [&](const runtime::SceneRow& r, int done, int total) {
      std::cout << runtime::RowJson(r).dump() << std::endl;
      bar.Update(done, total);
    });
    bar.Finish();
    const nlohmann::json summary = runtime::WriteClosedLoopReport(o->out, rows);
    std::cerr << "trocar bench closed-loop: " << summary["depart"] << " of " << summary["scenes"] << " Depart, "
              << summary["collisions"] << " with a collision, " << summary["at_time_limit"]
              << " at the time limit; " << (o->out / "report.html").string() << "\n";
    return kExitOk;
  };
}

}  // namespace trocar::cli
