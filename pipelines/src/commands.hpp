#pragma once

#include <CLI/CLI.hpp>

#include <cmath>
#include <filesystem>
#include <functional>
#include <sstream>
#include <string>
#include <system_error>
#include <utility>
#include <vector>

#include "trocar/common/status.hpp"

namespace trocar::cli {

/// An option's value must be a finite number in [lo, hi] (CLI11's PositiveNumber lets NaN through
/// and prints its range as 309 digits): "--latency: nan: must be a finite number in [0, 10]".
inline CLI::Validator FiniteIn(double lo, double hi) {
  return CLI::Validator(
      [lo, hi](std::string& text) -> std::string {
        double v = 0.0;
        try {
          std::size_t used = 0;
          v = std::stod(text, &used);
          if (used != text.size()) return text + ": not a number";
        } catch (const std::exception&) {
          return text + ": not a number";
        }
        if (std::isfinite(v) && v >= lo && v <= hi) return {};
        std::ostringstream os;
        os << text << ": must be a finite number in [" << lo << ", " << hi << "]";
        return os.str();
      },
      "", "FiniteIn");
}

/// An output folder's path: absent (the command makes it) or a folder; an existing file is
/// refused at parse time (exit 2) rather than after the run, when the first write fails.
inline CLI::Validator OutputFolder() {
  return CLI::Validator(
      [](std::string& path) -> std::string {
        std::error_code ec;
        if (std::filesystem::exists(path, ec) && !std::filesystem::is_directory(path, ec)) {
          return path + ": exists and is not a folder (this option names an output folder)";
        }
        return {};
      },
      "FOLDER", "OutputFolder");
}

/// An output file's path: absent or a file; an existing folder is refused at parse time (exit 2).
inline CLI::Validator OutputFile() {
  return CLI::Validator(
      [](std::string& path) -> std::string {
        std::error_code ec;
        if (std::filesystem::is_directory(path, ec)) return path + ": is a folder (this option names an output file)";
        return {};
      },
      "FILE", "OutputFile");
}

/// A subcommand's action, run after a successful parse; returns the process exit code.
using Action = std::function<int()>;

/// Each subcommand registers its options on `app` and returns the action to run when chosen.
Action AddInfoCommand(CLI::App& app);
Action AddModulateCommand(CLI::App& app);
Action AddDepthmapCommand(CLI::App& app);
Action AddDepthmapRegressCommand(CLI::App& app);
Action AddDtrCommand(CLI::App& app);
Action AddDepthCommand(CLI::App& app);
Action AddSegmentCommand(CLI::App& app);
Action AddCalibrateCommand(CLI::App& app);
Action AddSimCommand(CLI::App& app);
Action AddDemoCommand(CLI::App& app);
Action AddOfflineCommand(CLI::App& app);
Action AddOnlineCommand(CLI::App& app);
Action AddToBagCommand(CLI::App& app);
Action AddBenchCommand(CLI::App& app);

/// Whether this trocar was built with its ROS component (reads and writes ROS bags).
bool HaveRos();
/// Registers what optional components add to the runtime (the ROS component: `.bag` sequences).
void RegisterComponents();

/// The version string, for outputs that record what made them.
extern const char* const kVersionString;

/// Process exit codes shared by every subcommand.
/// Refuses, before anything runs, an output path that is one of the command's inputs (the same
/// file however it is spelt): `inputs` are (path, option) pairs, empty paths ignored. Throws
/// ConfigError "OUT: would overwrite the input IN (--option): choose another --out".
inline void RefuseOverwritingInputs(const std::vector<std::filesystem::path>& outputs,
                                    const std::vector<std::pair<std::string, std::string>>& inputs) {
  for (const std::filesystem::path& out : outputs) {
    std::error_code ec;
    const std::filesystem::path a = std::filesystem::weakly_canonical(out, ec);
    if (ec) continue;
    for (const auto& [in, option] : inputs) {
      if (in.empty()) continue;
      std::error_code ec2;
      if (a == std::filesystem::weakly_canonical(in, ec2) && !ec2)
        throw ConfigError(out.string() + ": would overwrite the input " + in + " (" + option + "): choose another --out");
    }
  }
}

inline constexpr int kExitOk = 0;
inline constexpr int kExitFailure = 1;  ///< The run failed (I/O error, internal error, ...).
/// Bad command line (unknown subcommand, bad argument) or bad input (a missing, unreadable or
/// malformed input file, a bad key or value in it).
inline constexpr int kExitUsage = 2;

}  // namespace trocar::cli
