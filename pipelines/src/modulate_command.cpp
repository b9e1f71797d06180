// `trocar modulate`: one DS modulation step from a JSON scene, all quantities of eqs. (4)–(18)
// printed as JSON, for comparison with other DS implementations. Format: docs/modulate.md.
#include <iostream>
#include <vector>

#include "commands.hpp"
#include "trocar/runtime/scene_files.hpp"
#include "trocar/planning/ds_modulation.hpp"

namespace trocar::cli {

namespace {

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
    runtime::DsScene scene;
    runtime::LoadDsScene(file == "-" ? "/dev/stdin" : file, &scene);
    const planning::DsModulator ds(scene.params);
    const planning::DsInput& in = scene.input;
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
