// `trocar depthmap`: an RCM spherical depth map (DESIGN.md) ray-cast from an OctoMap file and
// optional instrument capsules; writes the float TIFF, its JSON sidecar and a colour PNG preview,
// all or nothing.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <numbers>
#include <sstream>

#include "commands.hpp"
#include "trocar/common/status.hpp"
#include "trocar/runtime/scene_files.hpp"
#include "trocar/datasets/all_or_nothing.hpp"
#include "trocar/datasets/image_io.hpp"
#include "trocar/mapping/raycast_scene.hpp"
#include "trocar/mapping/tissue_map.hpp"

namespace trocar::cli {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

double Ms(Clock::duration d) { return std::chrono::duration<double, std::milli>(d).count(); }

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

Vec3 ParseVec3(const std::vector<double>& v, const char* name) {
  if (v.size() != 3) {
    throw ConfigError(std::string("--") + name + ": expected X,Y,Z, got " + std::to_string(v.size()) +
                     " values");
  }
  return {v[0], v[1], v[2]};
}

struct Options {
  std::string map, out, capsules;
  std::vector<double> rcm, axis;
  double theta_max_deg = 90.0, r_tool = 0.0, r_max = 0.3;
  int n_theta = 90, n_phi = 360, repeat = 1;
  bool stats = false;
};

}  // namespace

Action AddDepthmapCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("depthmap", "Ray-cast an RCM spherical depth map from an OctoMap");
  auto o = std::make_shared<Options>();
  cmd->add_option("--map", o->map, "OctoMap file (.bt or .ot)")->required();
  cmd->add_option("--rcm", o->rcm, "Trocar point X,Y,Z [m]")->required()->delimiter(',')->expected(3);
  cmd->add_option("--axis", o->axis, "Insertion axis X,Y,Z (into the body)")
      ->required()->delimiter(',')->expected(3);
  cmd->add_option("--theta-max-deg", o->theta_max_deg, "Half-angle of the cone [deg]")
      ->capture_default_str();
  cmd->add_option("--n-theta", o->n_theta, "Rows (theta cells)")->capture_default_str();
  cmd->add_option("--n-phi", o->n_phi, "Columns (phi cells)")->capture_default_str();
  cmd->add_option("--r-tool", o->r_tool, "Instrument radius [m]")->capture_default_str();
  cmd->add_option("--r-max", o->r_max, "Largest depth [m]")->capture_default_str();
  cmd->add_option("--capsules", o->capsules, "JSON file of instrument capsules");
  cmd->add_option("--out", o->out, "Output TIFF (writes also <name>.json and <name>.png)")->required()->check(OutputFile());
  cmd->add_flag("--stats", o->stats, "Print one JSON line of timings (medians over --repeat)");
  cmd->add_option("--repeat", o->repeat, "Repetitions for --stats")->check(FiniteIn(1, 1e6));

  return [o] {
    mapping::DepthMapSpec spec;
    spec.rcm_W = ParseVec3(o->rcm, "rcm");
    spec.axis_W = ParseVec3(o->axis, "axis");
    spec.theta_max_rad = o->theta_max_deg * std::numbers::pi / 180.0;
    spec.n_theta = o->n_theta;
    spec.n_phi = o->n_phi;
    spec.r_tool_m = o->r_tool;
    spec.r_max_m = o->r_max;
    spec.Validate();  // a ConfigError naming the field (--n-theta → DepthMapSpec.n_theta): exit 2
    const fs::path out(o->out);
    if (out.extension() != ".tiff" && out.extension() != ".tif") {
      throw ConfigError(o->out + ": the output must be a .tiff or .tif file");
    }
    RefuseOverwritingInputs({out, fs::path(out).replace_extension(".json"), fs::path(out).replace_extension(".png")},
                            {{o->map, "--map"}, {o->capsules, "--capsules"}});
    const std::vector<Capsule> capsules = o->capsules.empty() ? std::vector<Capsule>{}
                                                              : runtime::LoadCapsules(o->capsules);

    std::vector<double> load_ms, build_ms, cast_ms;
    std::unique_ptr<mapping::DepthMap> dm;
    std::size_t leaves = 0, quads = 0;
    double resolution = 0.0;
    for (int rep = 0; rep < o->repeat; ++rep) {
      const auto t0 = Clock::now();
      const mapping::TissueMap map = runtime::LoadMap(o->map);
      const auto t1 = Clock::now();
      if (map.IsOccupied(spec.rcm_W)) {
        throw ConfigError("--rcm " + std::to_string(spec.rcm_W.x()) + "," +
                         std::to_string(spec.rcm_W.y()) + "," + std::to_string(spec.rcm_W.z()) +
                         " lies inside an occupied voxel of " + o->map);
      }
      mapping::RaycastScene scene(
          {.max_tool_radius_m = spec.r_tool_m, .num_threads = 0, .view_origin_W = spec.rcm_W});
      const auto occupied = map.OccupiedLeaves();
      scene.SetVoxels(occupied);
      scene.SetCapsules(capsules);
      scene.Commit();
      const auto t2 = Clock::now();
      dm = std::make_unique<mapping::DepthMap>(scene.ComputeDepthMap(spec));
      const auto t3 = Clock::now();
      load_ms.push_back(Ms(t1 - t0));
      build_ms.push_back(Ms(t2 - t1));
      cast_ms.push_back(Ms(t3 - t2));
      leaves = occupied.size();
      quads = scene.num_quads();
      resolution = map.resolution_m();
      if (!o->stats) break;
    }

    // DESIGN.md's sidecar.
    nlohmann::json side;
    side["rcm"] = {spec.rcm_W.x(), spec.rcm_W.y(), spec.rcm_W.z()};
    const Mat3 R = dm->frame().R_W_R();
    side["R"] = nlohmann::json::array();
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) side["R"].push_back(R(r, c));
    }
    side["theta_max"] = spec.theta_max_rad;
    side["n_theta"] = spec.n_theta;
    side["n_phi"] = spec.n_phi;
    side["r_tool"] = spec.r_tool_m;
    side["r_max"] = spec.r_max_m;
    side["map_resolution"] = resolution;
    side["source"] = {{"map", fs::absolute(o->map).string()},
                      {"capsules", o->capsules.empty() ? "" : fs::absolute(o->capsules).string()},
                      {"trocar_version", kVersionString}};
    const fs::path json_path = fs::path(out).replace_extension(".json");
    const fs::path png_path = fs::path(out).replace_extension(".png");
    datasets::WriteAllOrNothing(
        {{out, [&](const fs::path& p) {
            datasets::WriteFloatTiff(p, dm->rows(), dm->cols(), dm->data());
          }},
         {json_path, datasets::TextFile(side.dump(2) + "\n")},
         {png_path, [&](const fs::path& p) {
            datasets::WriteColourPng(p, dm->rows(), dm->cols(), dm->data(), 0.0f,
                                     static_cast<float>(spec.r_max_m));
          }}});
    if (o->stats) {
      nlohmann::json s = {{"map_load_ms", Median(load_ms)},
                          {"scene_build_ms", Median(build_ms)},
                          {"raycast_ms", Median(cast_ms)},
                          {"repeat", o->repeat},
                          {"cells", spec.n_theta * spec.n_phi},
                          {"leaves", leaves},
                          {"quads", quads}};
      std::cout << s.dump() << "\n";
    }
    return kExitOk;
  };
}

}  // namespace trocar::cli
