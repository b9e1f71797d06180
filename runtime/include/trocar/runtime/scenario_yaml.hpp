#pragma once

#include <filesystem>
#include <string>

#include "trocar/datasets/synthetic_scene.hpp"

/// Scenario files (YAML, docs/datasets.md): strict reading (unknown keys, wrong types and
/// missing required keys are errors naming the file and the key path) and writing.
namespace trocar::runtime {

/// Reads a scenario; keys left out take the defaults of the datasets::Scenario structs.
/// Throws trocar::ConfigError naming the file and the key.
datasets::Scenario LoadScenario(const std::filesystem::path& path);
/// Parses YAML text (for tests and the built-in scenario); `source` names it in errors.
/// Relative file names in it (a PSM's arm and tool files) are taken from `base_dir`.
datasets::Scenario ParseScenario(const std::string& text, const std::string& source,
                                 const std::filesystem::path& base_dir = ".");
/// Task files (YAML, docs/control.md "Task files"): the schema of a scenario's `task:` block at
/// the top level (goal_m, goal_normal and safe_m required; commanded_instrument, arm,
/// target_organ, push_depth_m, hold_s, the phase times and roll_rad optional). Every value is
/// checked for finiteness and its physical range; errors name the file and the key.
datasets::TaskSpec LoadTask(const std::filesystem::path& path);
datasets::TaskSpec ParseTask(const std::string& text, const std::string& source);
/// Whether `path` reads as a task file rather than a scenario (a top-level goal_m, no instruments).
bool IsTaskFile(const std::filesystem::path& path);
/// The YAML of a task (every field).
std::string TaskYaml(const datasets::TaskSpec& task);

/// The YAML of a scenario (every field).
std::string ScenarioYaml(const datasets::Scenario& scenario);

}  // namespace trocar::runtime
