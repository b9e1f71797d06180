#include "trocar/datasets/dvrk_io.hpp"

#include <cmath>
#include <string>

#include "trocar/common/status.hpp"
#include "trocar/datasets/key_reader.hpp"

namespace trocar::datasets {
namespace {

void AppendJoints(const KeyNode& root, std::vector<DhJoint>* out) {
  const KeyNode dh = root["DH"];
  if (dh.Child("convention").json() != "modified") {
    dh.Child("convention").Fail("expected \"modified\" (the only convention supported)");
  }
  const KeyNode joints = dh["joints"];
  if (joints.Size() == 0) joints.Fail("expected a non-empty list");
  for (std::size_t i = 0; i < joints.Size(); ++i) {
    const KeyNode j = joints.At(i);
    DhJoint d;
    d.name = j.Has("name") ? j["name"].String() : "joint" + std::to_string(out->size());
    d.alpha = j["alpha"].Number();
    d.a = j["A"].Number();
    d.theta = j["theta"].Number();
    d.d = j["D"].Number();
    const std::string type = j.Has("type") ? j["type"].String() : std::string();
    if (type != "revolute" && type != "prismatic") j.Child("type").Fail("expected revolute or prismatic, got \"" + type + "\"");
    d.prismatic = type == "prismatic";
    d.offset = j.Number("offset", 0.0);
    d.q_min = j["qmin"].Number();
    d.q_max = j["qmax"].Number();
    if (!(d.q_min <= d.q_max)) j["qmin"].Fail("greater than qmax");
    out->push_back(d);
  }
}

}  // namespace

DhChain ReadDvrkArmWithTool(const std::filesystem::path& arm_json, const std::filesystem::path& tool_json) {
  std::vector<DhJoint> joints;
  const InputDocument arm_doc = LoadJsonInput(arm_json);
  const KeyNode arm(arm_doc);
  AppendJoints(arm, &joints);
  // The PSM's remote-centre arm: yaw and pitch about the RCM, then the insertion along the shaft
  // (the structure eqs. (4)-(6) assume). A tool file given as the arm has only revolute joints.
  const char* const kArmTypes[] = {"revolute", "revolute", "prismatic"};
  if (joints.size() != 3) {
    arm["DH"]["joints"].Fail("expected the PSM arm's 3 joints (yaw, pitch, insertion), got " +
                             std::to_string(joints.size()) + (joints.size() < 3 ? " (is this a tool file?)" : ""));
  }
  for (std::size_t i = 0; i < 3; ++i) {
    if (joints[i].prismatic != (i == 2)) {
      arm["DH"]["joints"].At(i)["type"].Fail(std::string("expected ") + kArmTypes[i] +
                                             (i == 2 ? " (the insertion)" : " (the arm turns about the RCM)") +
                                             (i < 2 ? "" : "; is this a tool file?"));
    }
  }
  const InputDocument tool_doc = LoadJsonInput(tool_json);
  const KeyNode tool(tool_doc);
  AppendJoints(tool, &joints);
  for (std::size_t i = 3; i < joints.size(); ++i) {
    if (joints[i].prismatic) tool["DH"]["joints"].At(i - 3)["type"].Fail("expected revolute (a tool's joints turn)");
  }
  Pose3 T_last_tip = Pose3::Identity();
  if (tool.Has("tooltip_offset")) {
    const KeyNode m = tool["tooltip_offset"];
    if (m.Size() != 4) m.Fail("expected a 4 x 4 matrix");
    Eigen::Matrix4d M;
    for (int r = 0; r < 4; ++r) {
      const KeyNode row = m.At(static_cast<std::size_t>(r));
      if (row.Size() != 4) row.Fail("expected 4 numbers");
      for (int c = 0; c < 4; ++c) M(r, c) = row.At(static_cast<std::size_t>(c)).Number();
    }
    const Mat3 R = M.topLeftCorner<3, 3>();
    if ((R.transpose() * R - Mat3::Identity()).cwiseAbs().maxCoeff() > 1e-6 || std::abs(R.determinant() - 1.0) > 1e-6 ||
        M.row(3) != Eigen::RowVector4d(0, 0, 0, 1)) {
      m.Fail("not a rigid transform");
    }
    T_last_tip.linear() = R;
    T_last_tip.translation() = M.topRightCorner<3, 1>();
  }
  return DhChain(std::move(joints), T_last_tip);
}

}  // namespace trocar::datasets
