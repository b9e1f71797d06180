// `trocar sim render [SCENARIO] --frames N --out DIR`: renders the synthetic scene into trocar's
// recorded format; `trocar sim scenario` prints the built-in scenario as YAML.
#include <nlohmann/json.hpp>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>

#include "commands.hpp"
#include "progress_bar.hpp"
#include "trocar/runtime/scenario_yaml.hpp"
#include "trocar/common/status.hpp"
#include "trocar/datasets/image_io.hpp"
#include "trocar/datasets/sequence.hpp"
#include "trocar/datasets/synthetic_scene.hpp"

namespace trocar::cli {
namespace {

namespace fs = std::filesystem;

struct SimOptions {
  std::string scenario, out;
  long frames = 100;
  double start_s = 0.0;
};

}  // namespace

Action AddSimCommand(CLI::App& app) {
  auto* sim = app.add_subcommand("sim", "The synthetic laparoscopic scene (render, scenario)");
  sim->require_subcommand(1, 1);
  auto o = std::make_shared<SimOptions>();
  auto* render = sim->add_subcommand("render", "Render a scenario into trocar's recorded format");
  render->add_option("scenario", o->scenario, "Scenario YAML (default: the built-in bladder-pushing scenario)");
  render->add_option("--frames", o->frames, "Frames to render")->check(CLI::PositiveNumber)->capture_default_str();
  render->add_option("--start", o->start_s, "Time of the first frame [s]")->capture_default_str();
  render->add_option("--out", o->out, "Output directory (sequence.json, calibration.yaml, frames/)")->required();
  auto* scenario = sim->add_subcommand("scenario", "Print the built-in scenario as YAML (a template for your own)");
  return [o, scenario] {
    if (scenario->parsed()) {
      std::cout << runtime::ScenarioYaml(datasets::DefaultScenario());
      return kExitOk;
    }
    const datasets::Scenario sc = o->scenario.empty() ? datasets::DefaultScenario() : runtime::LoadScenario(o->scenario);
    datasets::SyntheticRenderer renderer(sc);
    const fs::path out(o->out);
    datasets::RecordingWriter writer(out, renderer.calibration());
    datasets::WriteAllOrNothing({{out / "scenario.yaml", [&](const fs::path& t) {
                                    std::ofstream f(t);
                                    f << runtime::ScenarioYaml(sc);
                                    if (!f) throw Error(t.string() + ": write failed");
                                  }}});
    ProgressBar progress("frames");
    const auto t0 = std::chrono::steady_clock::now();
    double render_ms = 0.0;
    for (long i = 0; i < o->frames; ++i) {
      const auto r0 = std::chrono::steady_clock::now();
      const datasets::StereoFrame f = renderer.Render(i, o->start_s + i / sc.fps);
      render_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - r0).count();
      writer.Append(f);
      progress.Update(static_cast<double>(i + 1), static_cast<double>(o->frames));
    }
    progress.Finish();
    const double total_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::cout << nlohmann::json{{"frames", o->frames}, {"scenario", sc.name}, {"out", o->out},
                                {"render_ms_per_frame", render_ms / o->frames}, {"total_s", total_s}}
                     .dump()
              << std::endl;
    return kExitOk;
  };
}

}  // namespace trocar::cli
