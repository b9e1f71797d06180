#pragma once

#include <string>
#include <vector>

#include "json_input.hpp"
#include "trocar/common/segment.hpp"
#include "trocar/mapping/tissue_map.hpp"

/// Readers shared by the depth-map commands. Errors are InputError naming the file and key.
namespace trocar::cli {

/// An OctoMap file by extension: .bt (binary) or .ot (full).
mapping::TissueMap LoadMap(const std::string& path);

/// Capsules from a JSON node: a list of {"a", "b", "radius"} (rigid capsules; no "b": a sphere) or
/// {"rcm", "tip", "radius"} (an instrument's rod inside the body).
std::vector<Capsule> ParseCapsules(const JsonNode& list);

/// A JSON file {"capsules": [...]}.
std::vector<Capsule> LoadCapsules(const std::string& path);

/// A whole file as text; InputError naming it when it cannot be read.
std::string ReadTextFile(const std::string& path, const char* what);

}  // namespace trocar::cli
