#pragma once
// Opening a bag for writing, for the writers of the ROS component (C++17: includes rosbag).

#include <rosbag/bag.h>

#include <exception>
#include <filesystem>

#include "trocar/common/status.hpp"

namespace trocar::roslink {

/// Opens `out` for writing at `path` (the temporary file of the bag `named`, see
/// datasets::TemporaryPathFor). Throws ConfigError naming `named` when rosbag cannot.
inline void OpenBagForWriting(rosbag::Bag* out, const std::filesystem::path& path, const std::filesystem::path& named) {
  try {
    out->open(path.string(), rosbag::bagmode::Write);
  } catch (const std::exception& e) {
    throw ConfigError(named.string() + ": cannot write (" + e.what() + ")");
  }
}

}  // namespace trocar::roslink
