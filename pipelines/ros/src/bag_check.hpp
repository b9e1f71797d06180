#pragma once
// The structure of a ROS 1 bag (format 2.0), checked before rosbag reads it: rosbag trusts every
// length in the file (a flipped length byte makes it allocate gigabytes, or read past a buffer).

#include <cstdint>
#include <filesystem>

namespace trocar::roslink {

/// Limits of CheckBagStructure, stated so that a bag's memory is bounded before rosbag sees it.
struct BagLimits {
  /// One record's header [bytes]: field names, types and message definitions (a connection's
  /// header holds its full message definition, a few kB; sensor_msgs/CameraInfo's is 3 kB).
  std::uint32_t max_header_bytes = 1u << 20;
  /// One chunk's uncompressed size [bytes]. rosbag's default chunk threshold is 768 kB and a chunk
  /// holds at least one message: 256 MiB admits one raw 8K stereo frame (7680 x 4320 x 3 x 2).
  std::uint32_t max_chunk_bytes = 256u << 20;
};

/// Walks every record of `bag`: the version line, the bag header (first record; its index
/// position at a record), each record's header fields and data within the file, each chunk's
/// compression (none, bz2, lz4) and its uncompressed size (within the limit; decompressed here to
/// that exact size, its inner records walked), each index record's entries at message records of
/// the chunk before it, each chunk info at a chunk. Reads the whole file once. Throws
/// trocar::ConfigError naming the bag, the byte offset and what is wrong. Encrypted bags (an
/// `encryptor` field) are refused: trocar does not read them.
void CheckBagStructure(const std::filesystem::path& bag, const BagLimits& limits = {});

}  // namespace trocar::roslink
