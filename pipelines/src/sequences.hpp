#pragma once

#include <filesystem>
#include <memory>
#include <string>

#include "trocar/datasets/sequence.hpp"

namespace trocar::cli {

/// Image topics of a ROS bag sequence (empty: detected; see roslink::OpenRosbagSequence).
struct BagTopics {
  std::string left, right;
};

/// What the jobs open as a sequence: a ROS bag (`.bag`, when trocar is built with its ROS
/// component) or anything datasets::OpenSequence opens. Throws trocar::InputError naming the path,
/// also for a bag given to a trocar built without ROS.
std::unique_ptr<datasets::StereoSequence> OpenAnySequence(const std::filesystem::path& path,
                                                          const datasets::OpenOptions& options,
                                                          const BagTopics& topics = {});

/// Whether this trocar reads and writes ROS bags.
bool HaveRos();

}  // namespace trocar::cli
