#pragma once

#include <string>
#include <vector>

#include "trocar/datasets/key_reader.hpp"
#include "trocar/common/segment.hpp"
#include "trocar/mapping/tissue_map.hpp"

/// Readers shared by the depth-map commands. Errors are ConfigError naming the file and key.
namespace trocar::cli {

using datasets::KeyNode;

/// An OctoMap file by extension: .bt (binary) or .ot (full).
mapping::TissueMap LoadMap(const std::string& path);

/// Capsules from a JSON node: a list of {"a", "b", "radius"} (rigid capsules; no "b": a sphere) or
/// {"rcm", "tip", "radius"} (an instrument's rod inside the body).
std::vector<Capsule> ParseCapsules(const KeyNode& list);

/// A JSON file {"capsules": [...]}.
std::vector<Capsule> LoadCapsules(const std::string& path);

}  // namespace trocar::cli
