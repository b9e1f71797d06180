// `trocar sim render [SCENARIO] --frames N --out DIR`: renders the synthetic scene into trocar's
// recorded format; `trocar sim scenario` prints the built-in scenario as YAML; `trocar sim scenarios
// --n N --seed S --out DIR [--base FILE]` writes N generated variants of it (datasets/scenario_generator.hpp).
#include <nlohmann/json.hpp>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <iostream>
#include <memory>

#include "commands.hpp"
#include "progress_bar.hpp"
#include "trocar/runtime/scenario_yaml.hpp"
#include "trocar/common/status.hpp"
#include "trocar/datasets/all_or_nothing.hpp"
#include "trocar/datasets/image_io.hpp"
#include "trocar/datasets/scenario_generator.hpp"
#include "trocar/datasets/sequence.hpp"
#include "trocar/datasets/synthetic_scene.hpp"

namespace trocar::cli {
namespace {

namespace fs = std::filesystem;

struct SimOptions {
  std::string scenario, out;
  long frames = 100;
  double start_s = 0.0;
  int n = 24;
  std::uint64_t seed = 1;
  std::string base;
};

// N generated scenes, scene_000.yaml ..., each headed by what was drawn for it; written all at once.
int WriteScenarios(const SimOptions& o) {
  const datasets::Scenario base = o.base.empty() ? datasets::DefaultScenario() : runtime::LoadScenario(o.base);
  const fs::path out(o.out);
  std::vector<std::pair<fs::path, std::function<void(const fs::path&)>>> files;
  nlohmann::json index = nlohmann::json::array();
  for (int i = 0; i < o.n; ++i) {
    const datasets::GeneratedScenario g = datasets::GenerateScenario(base, o.seed, i);
    std::string text = "# trocar sim scenarios --seed " + std::to_string(o.seed) + ", scene " + std::to_string(i) +
                       " of the base '" + base.name + "'. Drawn:\n";
    for (const std::string& d : g.drawn) text += "#   " + d + "\n";
    text += runtime::ScenarioYaml(g.scenario);
    char name[32];
    std::snprintf(name, sizeof name, "scene_%03d.yaml", i);
    files.push_back({out / name, datasets::TextFile(text)});
    index.push_back({{"file", name}, {"name", g.scenario.name}, {"drawn", g.drawn}});
  }
  datasets::WriteAllOrNothing(files);
  std::cout << nlohmann::json{{"scenes", o.n}, {"seed", o.seed}, {"out", o.out}, {"index", index}}.dump() << std::endl;
  return kExitOk;
}

}  // namespace

Action AddSimCommand(CLI::App& app) {
  auto* sim = app.add_subcommand("sim", "The synthetic laparoscopic scene (render, scenario)");
  sim->require_subcommand(1, 1);
  auto o = std::make_shared<SimOptions>();
  auto* render = sim->add_subcommand("render", "Render a scenario into trocar's recorded format");
  render->add_option("scenario", o->scenario, "Scenario YAML (default: the built-in bladder-pushing scenario)");
  render->add_option("--frames", o->frames, "Frames to render")->check(FiniteIn(1, 1e7))->capture_default_str();
  render->add_option("--start", o->start_s, "Time of the first frame [s]")->check(FiniteIn(0, 1e6))->capture_default_str();
  render->add_option("--out", o->out, "Output directory (sequence.json, calibration.yaml, frames/)")
      ->required()
      ->check(OutputFolder());
  auto* scenario = sim->add_subcommand("scenario", "Print the built-in scenario as YAML (a template for your own)");
  auto* scenarios = sim->add_subcommand("scenarios", "Write generated variants of a scenario (docs/datasets.md)");
  scenarios->add_option("--n", o->n, "Number of scenes")->check(CLI::Range(1, 100000))->capture_default_str();
  scenarios->add_option("--seed", o->seed, "Seed of the family (the same seed gives the same scenes)")->capture_default_str();
  scenarios->add_option("--base", o->base, "Scenario to vary (default: the built-in one)");
  scenarios->add_option("--out", o->out, "Output directory (scene_NNN.yaml)")->required()->check(OutputFolder());
  return [o, scenario, scenarios] {
    if (scenario->parsed()) {
      std::cout << runtime::ScenarioYaml(datasets::DefaultScenario());
      return kExitOk;
    }
    if (scenarios->parsed()) return WriteScenarios(*o);
    const datasets::Scenario sc = o->scenario.empty() ? datasets::DefaultScenario() : runtime::LoadScenario(o->scenario);
    datasets::SyntheticRenderer renderer(sc);
    // Rendered into a temporary sibling, renamed at the end: a failed render leaves nothing.
    datasets::StagedDirectory out(o->out, "sequence.json");
    datasets::RecordingWriter writer(out.path(), renderer.calibration());
    datasets::WriteAllOrNothing({{out.path() / "scenario.yaml", datasets::TextFile(runtime::ScenarioYaml(sc))}});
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
    out.Commit();
    const double total_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::cout << nlohmann::json{{"frames", o->frames}, {"scenario", sc.name}, {"out", o->out},
                                {"render_ms_per_frame", render_ms / o->frames}, {"total_s", total_s}}
                     .dump()
              << std::endl;
    return kExitOk;
  };
}

}  // namespace trocar::cli
