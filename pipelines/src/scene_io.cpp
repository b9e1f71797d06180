#include "scene_io.hpp"

#include <filesystem>
#include <fstream>

namespace trocar::cli {

mapping::TissueMap LoadMap(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw ConfigError(path + ": cannot open the map for reading");
  const std::string ext = std::filesystem::path(path).extension().string();
  if (ext == ".ot") return mapping::TissueMap::ReadFull(in, path);
  if (ext == ".bt") return mapping::TissueMap::ReadBinary(in, path);
  throw ConfigError(path + ": unknown map format '" + ext + "' (expected .bt or .ot)");
}

std::vector<Capsule> ParseCapsules(const KeyNode& list) {
  std::vector<Capsule> out;
  for (std::size_t i = 0; i < list.Size(); ++i) {
    const KeyNode c = list.At(i);
    if (c.Has("rcm")) {
      c.OnlyKeys({"rcm", "tip", "radius"});
      out.push_back({{c["rcm"].Vector3(), c["tip"].Vector3()}, c["radius"].Number()});
    } else {
      c.OnlyKeys({"a", "b", "radius"});
      out.push_back({{c["a"].Vector3(), c.Has("b") ? c["b"].Vector3() : c["a"].Vector3()},
                     c["radius"].Number()});
    }
    if (out.back().radius_m < 0.0) c["radius"].Fail("must be >= 0");
  }
  return out;
}

std::vector<Capsule> LoadCapsules(const std::string& path) {
  const datasets::InputDocument doc = datasets::LoadJsonInput(path);
  const KeyNode root(doc);
  root.OnlyKeys({"capsules"});
  return ParseCapsules(root["capsules"]);
}

}  // namespace trocar::cli
