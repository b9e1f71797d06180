#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <utility>
#include <vector>

// Kept apart from image_io.hpp (C++20: std::span) so that C++17 code (the ROS component) can use it.
namespace trocar::datasets {

/// The temporary path a file is written to before it is renamed into place: `.STEM.tmp.EXT` beside
/// it (same directory, so the rename is atomic; the extension last, as encoders pick the format
/// from it). For a file that is written over a whole run (a recorder) as for WriteAllOrNothing.
std::filesystem::path TemporaryPathFor(const std::filesystem::path& target);

/// Writes a set of files all-or-nothing: each writer is given a temporary path beside its target
/// (same directory, so the final rename is atomic); only when every writer has succeeded are they
/// renamed into place. On any failure the temporary files are removed and the error rethrown, so
/// no output is left behind half-written.
void WriteAllOrNothing(
    const std::vector<std::pair<std::filesystem::path,
                                std::function<void(const std::filesystem::path&)>>>& outputs);

/// A writer for WriteAllOrNothing that writes `content` as it is (text: CSV, JSON, YAML, HTML);
/// throws trocar::Error "PATH: cannot write" when the stream fails (a full disk).
std::function<void(const std::filesystem::path&)> TextFile(std::string content);

}  // namespace trocar::datasets
