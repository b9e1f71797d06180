#pragma once
// What the closed-loop jobs write: trajectories (CSV), per-frame records, the FSM's transitions,
// metrics.json, the final tissue map and depth map, plots and an HTML report; and a progress bar.

#include <nlohmann/json.hpp>

#include <chrono>
#include <filesystem>
#include <string>
#include <vector>

#include "closed_loop.hpp"

namespace trocar::cli {

/// A progress bar on stderr: redrawn in place on a terminal, one line per 10 % otherwise.
class ProgressBar {
 public:
  explicit ProgressBar(std::string unit);
  void Update(double done, double total);
  void Finish();

 private:
  using Clock = std::chrono::steady_clock;
  std::string unit_;
  bool tty_;
  Clock::time_point start_;
  int last_decile_ = -1;
  double done_ = 0.0, total_ = 0.0;
};

/// Writes every output of a closed-loop run into `dir` at once (nothing is left half-written) and
/// returns metrics.json's content; `extra_metrics`' members are added to metrics.json and
/// `extra_html` to the report.
nlohmann::json WriteClosedLoopOutputs(const std::filesystem::path& dir, const ClosedLoopOptions& options,
                                      const ClosedLoopResult& result, const std::string& clock,
                                      const nlohmann::json& extra_metrics = nlohmann::json::object(),
                                      const std::string& extra_html = "");

/// {"p50", "p90", "max"} of `values` (nearest rank; all 0 when empty): how metrics.json summarises
/// a timing.
nlohmann::json QuantileSummary(std::vector<double> values);

/// The exit code of a closed-loop job: kExitOk when the task completed, else kExitFailure with
/// the final state and its reason on stderr ("trocar demo: the task did not complete: ...").
int TaskExitCode(const char* command, const ClosedLoopResult& result);

/// The trajectory CSVs (deterministic in simulated time: no timings in them).
std::string PlannedCsv(const ClosedLoopResult& r);
std::string ExecutedCsv(const ClosedLoopResult& r);

}  // namespace trocar::cli
