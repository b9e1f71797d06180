#include "scene_io.hpp"

#include <filesystem>
#include <fstream>
#include <sstream>

namespace trocar::cli {

std::string ReadTextFile(const std::string& path, const char* what) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open the " + what + " for reading");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

mapping::TissueMap LoadMap(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open the map for reading");
  const std::string ext = std::filesystem::path(path).extension().string();
  try {
    if (ext == ".ot") return mapping::TissueMap::ReadFull(in);
    if (ext == ".bt") return mapping::TissueMap::ReadBinary(in);
  } catch (const Error& e) {
    throw InputError(path + ": " + e.what());
  }
  throw InputError(path + ": unknown map format '" + ext + "' (expected .bt or .ot)");
}

std::vector<Capsule> ParseCapsules(const JsonNode& list) {
  std::vector<Capsule> out;
  for (std::size_t i = 0; i < list.ArraySize(); ++i) {
    const JsonNode c = list.At(i);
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
  const nlohmann::json doc = JsonNode::Parse(ReadTextFile(path, "capsules file"), path);
  const JsonNode root(doc, path, "");
  root.OnlyKeys({"capsules"});
  return ParseCapsules(root["capsules"]);
}

}  // namespace trocar::cli
