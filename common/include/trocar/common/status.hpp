#pragma once

#include <stdexcept>
#include <string>
#include <string_view>

namespace trocar {

/// Outcome of a per-cycle call (planner step, geometric query on a degenerate input, ...).
/// Expected outcomes inside loops are reported with a Status, never thrown.
enum class Status {
  kOk,            ///< The result is valid.
  kInvalidInput,  ///< The input lies outside the function's domain (e.g. a tip at the RCM).
  kNoSolution,    ///< No collision-free solution exists (planner).
  kEmergency,     ///< A collision is imminent: leave along the escape direction (planner).
  kTimeout,       ///< The time budget ran out before a result was found.
  kStale,         ///< An input is older than its allowed age.
};

/// A stable lower-case name ("ok", "invalid_input", "no_solution", ...), used in logs and JSON.
[[nodiscard]] std::string_view ToString(Status status) noexcept;

/// The exception thrown for bad input or configuration (never inside the control path).
class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// The one error for bad configuration or input: a library's Params field out of its range, a
/// missing, unreadable or malformed file, or a bad key or value in it. The message names the field
/// or the file and key path, and the value ("DsParams.reactivity_rho = -1: must be > 0 and finite",
/// "scene.json: obstacles[1].radius: expected a number, got string"). The trocar command maps it to
/// exit code 2 in one place (pipelines/src/main.cpp); any other Error is a failure (exit 1).
class ConfigError : public Error {
 public:
  explicit ConfigError(const std::string& message) : Error(message) {}
  /// "field = value: requirement".
  ConfigError(std::string_view field, std::string_view value, std::string_view requirement)
      : Error(std::string(field) + " = " + std::string(value) + ": " + std::string(requirement)) {}
};

}  // namespace trocar
