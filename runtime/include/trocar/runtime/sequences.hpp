#pragma once
// What the jobs open as a recorded sequence: anything datasets::OpenSequence opens, and the kinds
// an optional component registers (the ROS component registers `.bag`).

#include <filesystem>
#include <functional>
#include <memory>
#include <string>

#include "trocar/datasets/sequence.hpp"

namespace trocar::runtime {

/// Image topics of a ROS bag sequence (empty: detected).
struct BagTopics {
  std::string left, right;
};

using SequenceOpener = std::function<std::unique_ptr<datasets::StereoSequence>(
    const std::filesystem::path& path, const datasets::OpenOptions& options, const BagTopics& topics)>;

/// Registers the opener of files with this extension (".bag"); a later one replaces it.
void RegisterSequenceOpener(const std::string& extension, SequenceOpener opener);
/// Whether files with this extension have a registered opener.
bool HaveSequenceOpener(const std::string& extension);

/// Opens `path` with the opener registered for its extension, else datasets::OpenSequence.
/// Throws trocar::ConfigError naming the path (a `.bag` without the ROS component among them;
/// topics given for anything but a bag).
std::unique_ptr<datasets::StereoSequence> OpenAnySequence(const std::filesystem::path& path,
                                                          const datasets::OpenOptions& options,
                                                          const BagTopics& topics = {});

}  // namespace trocar::runtime
