#include "trocar/datasets/dvrk_io.hpp"

#include <cmath>
#include <fstream>
#include <string>

#include <nlohmann/json.hpp>

#include "trocar/common/status.hpp"

namespace trocar::datasets {
namespace {

using nlohmann::json;

[[noreturn]] void Fail(const std::filesystem::path& path, const std::string& key, const std::string& what) {
  throw InputError(path.string() + ": " + key + ": " + what);
}

json Load(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) throw InputError(path.string() + ": cannot open");
  try {
    return json::parse(in, nullptr, /*allow_exceptions=*/true, /*ignore_comments=*/true);
  } catch (const json::exception& e) {
    throw InputError(path.string() + ": not valid JSON: " + e.what());
  }
}

double Number(const std::filesystem::path& path, const json& j, const std::string& at, const char* key) {
  if (!j.contains(key)) Fail(path, at + "." + key, "missing");
  if (!j[key].is_number() || !std::isfinite(j[key].get<double>())) Fail(path, at + "." + key, "expected a finite number");
  return j[key].get<double>();
}

void AppendJoints(const std::filesystem::path& path, const json& root, std::vector<DhJoint>* out) {
  if (!root.contains("DH") || !root["DH"].is_object()) Fail(path, "DH", "missing");
  const json& dh = root["DH"];
  if (dh.value("convention", std::string()) != "modified") {
    Fail(path, "DH.convention", "expected \"modified\" (the only convention supported)");
  }
  if (!dh.contains("joints") || !dh["joints"].is_array() || dh["joints"].empty()) Fail(path, "DH.joints", "expected a non-empty list");
  for (std::size_t i = 0; i < dh["joints"].size(); ++i) {
    const json& j = dh["joints"][i];
    const std::string at = "DH.joints[" + std::to_string(i) + "]";
    DhJoint d;
    d.name = j.value("name", "joint" + std::to_string(out->size()));
    d.alpha = Number(path, j, at, "alpha");
    d.a = Number(path, j, at, "A");
    d.theta = Number(path, j, at, "theta");
    d.d = Number(path, j, at, "D");
    const std::string type = j.value("type", std::string());
    if (type != "revolute" && type != "prismatic") Fail(path, at + ".type", "expected revolute or prismatic, got \"" + type + "\"");
    d.prismatic = type == "prismatic";
    d.offset = j.contains("offset") ? Number(path, j, at, "offset") : 0.0;
    d.q_min = Number(path, j, at, "qmin");
    d.q_max = Number(path, j, at, "qmax");
    if (!(d.q_min <= d.q_max)) Fail(path, at + ".qmin", "greater than qmax");
    out->push_back(d);
  }
}

}  // namespace

DhChain ReadDvrkArmWithTool(const std::filesystem::path& arm_json, const std::filesystem::path& tool_json) {
  std::vector<DhJoint> joints;
  AppendJoints(arm_json, Load(arm_json), &joints);
  const json tool = Load(tool_json);
  AppendJoints(tool_json, tool, &joints);
  Pose3 T_last_tip = Pose3::Identity();
  if (tool.contains("tooltip_offset")) {
    const json& m = tool["tooltip_offset"];
    if (!m.is_array() || m.size() != 4) Fail(tool_json, "tooltip_offset", "expected a 4 x 4 matrix");
    Eigen::Matrix4d M;
    for (int r = 0; r < 4; ++r) {
      if (!m[r].is_array() || m[r].size() != 4) Fail(tool_json, "tooltip_offset[" + std::to_string(r) + "]", "expected 4 numbers");
      for (int c = 0; c < 4; ++c) {
        if (!m[r][c].is_number()) Fail(tool_json, "tooltip_offset[" + std::to_string(r) + "][" + std::to_string(c) + "]", "expected a number");
        M(r, c) = m[r][c].get<double>();
      }
    }
    const Mat3 R = M.topLeftCorner<3, 3>();
    if ((R.transpose() * R - Mat3::Identity()).cwiseAbs().maxCoeff() > 1e-6 || std::abs(R.determinant() - 1.0) > 1e-6 ||
        M.row(3) != Eigen::RowVector4d(0, 0, 0, 1)) {
      Fail(tool_json, "tooltip_offset", "not a rigid transform");
    }
    T_last_tip.linear() = R;
    T_last_tip.translation() = M.topRightCorner<3, 1>();
  }
  return DhChain(std::move(joints), T_last_tip);
}

}  // namespace trocar::datasets
