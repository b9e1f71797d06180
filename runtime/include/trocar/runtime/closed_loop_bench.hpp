#pragma once
// The closed-loop suite (`trocar bench closed-loop SCENARIO_DIR --out DIR`): every scene run as its
// own `trocar demo` process (scenes in parallel over the cores; a crash or hang of one is that
// scene's row), each scene's row read back from its metrics.json, and the suite's table, summary
// and report.

#include <nlohmann/json.hpp>

#include <filesystem>
#include <functional>
#include <string>
#include <vector>

namespace trocar::runtime {

/// One scene's outcome, as a surgeon judges it (docs/control.md, "The closed-loop suite").
struct SceneRow {
  std::string scene;        ///< The scenario file's name
  std::string name;         ///< The scenario's name
  int exit_code = -1;       ///< Of its `trocar demo` (0 completed, 1 not, 2 bad scene; -1 killed)
  std::string final_state;  ///< FSM state at the end
  std::string reason;       ///< The last transition's reason
  bool completed = false;
  bool at_time_limit = false;  ///< Ended neither completed nor in a safety state
  double min_clearance_instruments_m = NAN;
  double min_clearance_tissue_m = NAN;  ///< Outside the contact phases
  double goal_error_m = NAN;
  double nominal_path_m = NAN, reference_path_ratio = NAN, executed_path_ratio = NAN;
  double reference_peak_speed_mps = NAN, reference_peak_acceleration_mps2 = NAN, reference_peak_jerk_mps3 = NAN;
  double executed_peak_speed_mps = NAN, executed_peak_acceleration_mps2 = NAN, executed_peak_jerk_mps3 = NAN;
  double contact_peak_speed_mps = NAN, chatter_per_s = NAN;
  nlohmann::json time_in_state_s = nlohmann::json::object();
  double wall_s = NAN;

  [[nodiscard]] bool collided() const { return min_clearance_instruments_m < 0.0 || min_clearance_tissue_m < 0.0; }
};

/// A scene's row from its demo's exit code and metrics.json (absent or unreadable: a row naming why).
[[nodiscard]] SceneRow ReadSceneRow(const std::string& scene, int exit_code, const std::filesystem::path& metrics_json);
[[nodiscard]] nlohmann::json RowJson(const SceneRow& row);

struct ClosedLoopBenchOptions {
  std::filesystem::path scenes;  ///< A folder of scenario YAML files (sorted by name)
  std::filesystem::path out;     ///< scenes/NAME/ (each demo's outputs), results.csv, results.md, report.html
  int jobs = 1;                  ///< Scenes run at once
  std::filesystem::path executable;  ///< The trocar binary to run `demo` with
  double max_duration_s = -1.0;  ///< Passed to demo --max-duration (< 0: demo's own limit)
};

/// Runs every scene; `done(row, finished, total)` after each (in completion order). Returns the rows
/// in scene order. Throws trocar::ConfigError when the folder holds no scenario.
std::vector<SceneRow> RunClosedLoopBench(const ClosedLoopBenchOptions& options,
                                         const std::function<void(const SceneRow&, int, int)>& done = {});

/// results.csv (one row per scene), results.md (the summary and the table), report.html with
/// distribution plots (each figure's values over the scenes, sorted), written all at once; returns
/// the summary.
nlohmann::json WriteClosedLoopReport(const std::filesystem::path& out, const std::vector<SceneRow>& rows);

}  // namespace trocar::runtime
