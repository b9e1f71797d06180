// `trocar modulate`: one DS modulation step from a JSON scene, all quantities of eqs. (4)–(18)
// printed as JSON, for comparison with other DS implementations. Format: docs/modulate.md.
#include <iostream>
#include <vector>

#include "commands.hpp"
#include "trocar/datasets/key_reader.hpp"
#include "trocar/planning/ds_modulation.hpp"

namespace trocar::cli {

using datasets::KeyNode;
namespace {

planning::DsParams LoadDsParams(const KeyNode& n) {
  n.OnlyKeys({"rho", "safety_margin", "tool_radius", "tail_effect", "max_tip_speed",
              "safety_filter", "barrier_rate", "barrier_buffer", "barrier_headway", "escape_speed",
              "min_lever"});
  planning::DsParams p;
  p.reactivity_rho = n.Number("rho", p.reactivity_rho);
  p.safety_margin_m = n.Number("safety_margin", p.safety_margin_m);
  p.tool_radius_m = n.Number("tool_radius", p.tool_radius_m);
  p.tail_effect = n.Bool("tail_effect", p.tail_effect == planning::TailEffect::kOn)
                      ? planning::TailEffect::kOn
                      : planning::TailEffect::kOff;
  p.max_tip_speed_mps = n.Number("max_tip_speed", p.max_tip_speed_mps);
  p.safety_filter = n.Bool("safety_filter", true) ? planning::SafetyFilter::kOn
                                                  : planning::SafetyFilter::kOff;
  p.barrier_rate = n.Number("barrier_rate", p.barrier_rate);
  p.barrier_buffer_m = n.Number("barrier_buffer", p.barrier_buffer_m);
  p.barrier_headway_s = n.Number("barrier_headway", p.barrier_headway_s);
  p.escape_speed_mps = n.Number("escape_speed", p.escape_speed_mps);
  p.min_lever_m = n.Number("min_lever", p.min_lever_m);
  return p;
}

// Bounds of a scene's numbers: positions within 10 m of the origin, speeds up to 10 m/s (a surgical
// scene is centimetres across; beyond these the geometry is meaningless, not merely large).
constexpr double kMaxPositionM = 10.0, kMaxSpeedMps = 10.0;

planning::DsObstacle LoadObstacle(const KeyNode& n) {
  planning::DsObstacle o;
  if (n.Has("rcm")) {  // a laparoscopic instrument pivoting about its own trocar
    n.OnlyKeys({"rcm", "tip", "radius", "tip_velocity"});
    o.motion = planning::DsObstacle::Motion::kPivot;
    o.capsule.axis = {n["rcm"].Vector3(kMaxPositionM), n["tip"].Vector3(kMaxPositionM)};
    o.velocity_b = n.Has("tip_velocity") ? n["tip_velocity"].Vector3(kMaxSpeedMps) : Vec3::Zero();
  } else {  // a capsule whose end points move with given velocities (zero: static)
    n.OnlyKeys({"a", "b", "radius", "velocity_a", "velocity_b"});
    o.capsule.axis = {n["a"].Vector3(kMaxPositionM), n.Has("b") ? n["b"].Vector3(kMaxPositionM) : n["a"].Vector3(kMaxPositionM)};
    o.velocity_a = n.Has("velocity_a") ? n["velocity_a"].Vector3(kMaxSpeedMps) : Vec3::Zero();
    o.velocity_b = n.Has("velocity_b") ? n["velocity_b"].Vector3(kMaxSpeedMps) : o.velocity_a;
  }
  o.capsule.radius_m = n["radius"].Number();
  if (!(o.capsule.radius_m >= 0.0 && o.capsule.radius_m <= kMaxPositionM)) n["radius"].Fail("must be in [0, 10] m");
  return o;
}

nlohmann::json ToJson(const Vec3& v) { return {v.x(), v.y(), v.z()}; }
nlohmann::json ToJson(const Mat3& m) {
  return {ToJson(Vec3(m.row(0).transpose())), ToJson(Vec3(m.row(1).transpose())),
          ToJson(Vec3(m.row(2).transpose()))};
}

}  // namespace

Action AddModulateCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "modulate", "One DS modulation step (paper eqs. (4)-(18)) from a JSON scene; JSON out");
  auto input = std::make_shared<std::string>();
  auto pretty = std::make_shared<bool>(false);
  cmd->add_option("scene", *input, "Scene JSON file ('-' for standard input); see docs/modulate.md")
      ->required();
  cmd->add_flag("--pretty", *pretty, "Indent the output");
  return [input, pretty] {
    const std::string& file = *input;
    // (Standard input through its device: the same bounded read as a file.)
    const datasets::InputDocument doc = datasets::LoadJsonInput(file == "-" ? "/dev/stdin" : file);
    const KeyNode root(doc);
    root.OnlyKeys({"rcm", "tip", "desired_tip_velocity", "dt", "params", "obstacles"});
    planning::DsParams params;
    if (root.Has("params")) params = LoadDsParams(root["params"]);
    std::vector<planning::DsObstacle> obstacles;
    if (root.Has("obstacles")) {
      const KeyNode list = root["obstacles"];
      for (std::size_t i = 0; i < list.Size(); ++i) obstacles.push_back(LoadObstacle(list.At(i)));
    }
    params.max_obstacles = std::max<std::size_t>(obstacles.size(), 1);
    root.Child("params").Checked([&] { params.Validate(); });
    const planning::DsModulator ds(params);
    planning::DsInput in;
    in.rcm = root["rcm"].Vector3(kMaxPositionM);
    in.tip = root["tip"].Vector3(kMaxPositionM);
    in.desired_tip_velocity = root["desired_tip_velocity"].Vector3(kMaxSpeedMps);
    in.dt_s = root.Number("dt", in.dt_s);
    if (!(in.dt_s > 0.0 && in.dt_s <= 1.0)) root["dt"].Fail("must be in (0, 1] s");
    in.obstacles = obstacles;
    planning::DsOutput out = ds.MakeOutput();
    const Status status = ds.Update(in, &out);

    nlohmann::json j;
    j["status"] = std::string(ToString(status));
    j["tip_velocity"] = ToJson(out.tip_velocity);
    j["next_tip"] = ToJson(out.next_tip);
    if (status == Status::kEmergency) j["escape_direction"] = ToJson(out.escape_direction);
    j["closest_obstacle"] = out.closest_obstacle;
    j["control_point"] = ToJson(out.control_point);
    j["point_velocity"] = ToJson(out.point_velocity);
    j["obstacle_velocity"] = ToJson(out.obstacle_velocity);
    j["relative_velocity"] = ToJson(out.relative_velocity);
    j["modulated_relative_velocity"] = ToJson(out.modulated_relative_velocity);
    j["modulation"] = ToJson(out.modulation);
    j["filter_active"] = out.filter_active;
    j["speed_limited"] = out.speed_limited;
    j["obstacles"] = nlohmann::json::array();
    for (const auto& r : out.obstacles) {
      j["obstacles"].push_back({{"gamma", r.gamma},
                                {"weight", r.weight},
                                {"gap", r.gap_m},
                                {"tool_point", ToJson(r.tool_point)},
                                {"tool_point_distance", r.tool_point_distance_m},
                                {"obstacle_point", ToJson(r.obstacle_point)},
                                {"obstacle_point_velocity", ToJson(r.obstacle_point_velocity)},
                                {"E", ToJson(r.E)},
                                {"D", ToJson(r.D)},
                                {"modulated", r.modulated}});
    }
    std::cout << j.dump(*pretty ? 2 : -1) << "\n";
    if (status == Status::kInvalidInput) {
      // The DS step's domain (docs/modulate.md): the tip at the RCM, or more obstacles than it holds.
      std::cerr << "trocar modulate: error: " << file << ": the DS step refused its input (invalid_input: the tip at the "
                   "RCM, or an input outside its domain)\n";
      return kExitUsage;
    }
    return kExitOk;
  };
}

}  // namespace trocar::cli
