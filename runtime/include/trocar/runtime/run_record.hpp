#pragma once
// What the closed-loop jobs write: trajectories (CSV), per-frame records, the FSM's transitions,
// metrics.json, the final tissue map and depth map, plots and an HTML report.

#include <nlohmann/json.hpp>

#include <filesystem>
#include <string>
#include <vector>

#include "trocar/runtime/closed_loop.hpp"

namespace trocar::runtime {

/// Writes every output of a closed-loop run into `dir` at once (nothing is left half-written) and
/// returns metrics.json's content; `extra_metrics`' members are added to metrics.json and
/// `extra_html` to the report.
nlohmann::json WriteRunRecord(const std::filesystem::path& dir, const ClosedLoopResult& result, const std::string& clock,
                              const nlohmann::json& extra_metrics = nlohmann::json::object(),
                              const std::string& extra_html = "");

/// {"p50", "p90", "max"} of `values` (nearest rank; all 0 when empty): how metrics.json summarises
/// a timing.
nlohmann::json QuantileSummary(std::vector<double> values);

/// The nearest-rank q-quantile (q in [0, 1]) of `sorted` (ascending, not empty): metrics.json's and
/// the closed-loop suite's one definition.
double NearestRank(const std::vector<double>& sorted, double q);

/// A number for JSON: itself when finite, null otherwise (JSON has no NaN or infinity).
nlohmann::json FiniteOrNull(double v);

/// metrics.json's "motion" block: runtime/motion_quality.hpp's figures of the run.
nlohmann::json MotionJson(const ClosedLoopResult& result);

/// The exit code of a closed-loop job: 0 when the task completed, else 1 with
/// the final state and its reason on stderr ("trocar demo: the task did not complete: ...").
int TaskExitCode(const char* command, const ClosedLoopResult& result);

/// The trajectory CSVs (deterministic in simulated time: no timings in them).
std::string PlannedCsv(const ClosedLoopResult& r);
std::string ExecutedCsv(const ClosedLoopResult& r);

}  // namespace trocar::runtime
