// `trocar depthmap-regress`: recomputes every golden RCM depth map of a regression suite, compares
// it with its golden file, writes difference images, prints one verdict line per scene and exits
// non-zero when a scene is outside its tolerance. Goldens change only with --update-golden.
// Scene format: docs/depthmap-regression.md.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <memory>
#include <numbers>

#include "commands.hpp"
#include "trocar/datasets/key_reader.hpp"
#include "trocar/runtime/scene_files.hpp"
#include "trocar/datasets/image_io.hpp"
#include "trocar/mapping/raycast_scene.hpp"
#include "trocar/mapping/synthetic_scenes.hpp"
#include "trocar/mapping/tissue_map.hpp"

namespace trocar::cli {

using datasets::KeyNode;
namespace {

namespace fs = std::filesystem;

struct Scene {
  std::string name;
  fs::path file;
  double tolerance_m = 1e-5;
  mapping::DepthMapSpec spec;
  std::string missing;  // non-empty: a required input is absent (the scene is skipped)
  std::unique_ptr<mapping::TissueMap> map;
  std::vector<Capsule> capsules;
};

Scene LoadScene(const fs::path& file) {
  Scene s;
  s.file = file;
  s.name = file.filename().string();
  s.name = s.name.substr(0, s.name.size() - std::string(".scene.json").size());
  const datasets::InputDocument doc = datasets::LoadJsonInput(file.string());
  const KeyNode root(doc);
  root.OnlyKeys({"description", "obstacles", "depthmap", "tolerance"});
  if (root.Has("description")) (void)root["description"].String();  // free text, but text
  s.tolerance_m = root.Number("tolerance", s.tolerance_m);

  const KeyNode dm = root["depthmap"];
  dm.OnlyKeys({"rcm", "axis", "theta_max_deg", "n_theta", "n_phi", "r_tool", "r_max"});
  s.spec.rcm_W = dm["rcm"].Vector3();
  s.spec.axis_W = dm["axis"].Vector3();
  s.spec.theta_max_rad = dm.Number("theta_max_deg", 90.0) * std::numbers::pi / 180.0;
  s.spec.n_theta = static_cast<int>(dm.Number("n_theta", 90));
  s.spec.n_phi = static_cast<int>(dm.Number("n_phi", 360));
  s.spec.r_tool_m = dm.Number("r_tool", 0.0);
  s.spec.r_max_m = dm.Number("r_max", 0.3);
  dm.Checked([&] { s.spec.Validate(); });

  const KeyNode ob = root["obstacles"];
  ob.OnlyKeys({"map", "synthetic", "capsules"});
  if (ob.Has("map")) {
    const fs::path map_path = file.parent_path() / ob["map"].String();
    if (!fs::exists(map_path)) {
      s.missing = map_path.string();
    } else {
      s.map = std::make_unique<mapping::TissueMap>(runtime::LoadMap(map_path.string()));
    }
  } else if (ob.Has("synthetic")) {
    const KeyNode syn = ob["synthetic"];
    const std::string type = syn["type"].String();
    const double res = syn["resolution"].Number();
    s.map = std::make_unique<mapping::TissueMap>(mapping::TissueMapParams{.resolution_m = res});
    if (type == "slab") {
      syn.OnlyKeys({"type", "resolution", "z0", "thickness", "half_width"});
      s.map->MarkOccupied(mapping::synthetic::Slab(res, syn["z0"].Number(), syn["thickness"].Number(),
                                                   syn["half_width"].Number()));
    } else if (type == "abdomen") {
      syn.OnlyKeys({"type", "resolution"});
      s.map->MarkOccupied(mapping::synthetic::Abdomen(res));
    } else {
      syn["type"].Fail("unknown synthetic scene '" + type + "' (slab, abdomen)");
    }
  }
  if (ob.Has("capsules")) s.capsules = runtime::ParseCapsules(ob["capsules"]);
  return s;
}

mapping::DepthMap Compute(const Scene& s) {
  mapping::RaycastScene scene(
      {.max_tool_radius_m = s.spec.r_tool_m, .num_threads = 0, .view_origin_W = s.spec.rcm_W});
  if (s.map) scene.SetVoxels(s.map->OccupiedLeaves());
  scene.SetCapsules(s.capsules);
  scene.Commit();
  return scene.ComputeDepthMap(s.spec);
}

struct Options {
  std::string suite = "tests/data/depthmaps";
  std::string out = "depthmap-regress";
  bool update = false;
};

}  // namespace

Action AddDepthmapRegressCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("depthmap-regress",
                                 "Recompute the golden RCM depth maps of a suite and compare them");
  auto o = std::make_shared<Options>();
  cmd->add_option("--suite", o->suite, "Folder of <name>.scene.json and <name>.golden.tiff")
      ->capture_default_str();
  cmd->add_option("--out", o->out, "Folder for the difference images (<name>.diff.tiff/.png)")
      ->capture_default_str()
      ->check(OutputFolder());
  cmd->add_flag("--update-golden", o->update, "Rewrite the golden files from this build");
  return [o] {
    if (!fs::is_directory(o->suite)) throw ConfigError(o->suite + ": not a folder");
    std::vector<fs::path> files;
    for (const auto& e : fs::directory_iterator(o->suite)) {
      const std::string n = e.path().filename().string();
      if (n.size() > 11 && n.ends_with(".scene.json")) files.push_back(e.path());
    }
    std::sort(files.begin(), files.end());
    if (files.empty()) throw ConfigError(o->suite + ": no *.scene.json files");
    fs::create_directories(o->out);

    int passed = 0, failed = 0, skipped = 0;
    for (const fs::path& f : files) {
      const Scene s = LoadScene(f);
      const fs::path golden = f.parent_path() / (s.name + ".golden.tiff");
      const int cells = s.spec.n_theta * s.spec.n_phi;
      if (!s.missing.empty()) {
        std::printf("SKIP  %-22s input not found: %s\n", s.name.c_str(), s.missing.c_str());
        ++skipped;
        continue;
      }
      const mapping::DepthMap dm = Compute(s);
      if (o->update) {
        datasets::WriteAllOrNothing({{golden, [&](const fs::path& p) {
                                        datasets::WriteFloatTiff(p, dm.rows(), dm.cols(), dm.data());
                                      }}});
        std::printf("UPDATED %-20s %s (%dx%d)\n", s.name.c_str(), golden.string().c_str(),
                    dm.rows(), dm.cols());
        ++passed;
        continue;
      }
      if (!fs::exists(golden)) {
        std::printf("FAIL  %-22s no golden file %s (run with --update-golden)\n", s.name.c_str(),
                    golden.string().c_str());
        ++failed;
        continue;
      }
      const datasets::FloatImage g = datasets::ReadFloatTiff(golden);
      if (g.rows != dm.rows() || g.cols != dm.cols()) {
        std::printf("FAIL  %-22s golden is %dx%d, the scene asks for %dx%d\n", s.name.c_str(),
                    g.rows, g.cols, dm.rows(), dm.cols());
        ++failed;
        continue;
      }
      std::vector<float> diff(dm.data().size());
      double worst = 0.0;
      int worst_i = 0, worst_j = 0, outside = 0;
      for (std::size_t k = 0; k < diff.size(); ++k) {
        diff[k] = dm.data()[k] - g.data[k];
        const double a = std::abs(static_cast<double>(diff[k]));
        if (!(a <= s.tolerance_m)) ++outside;
        if (!(a <= worst)) {
          worst = a;
          worst_i = static_cast<int>(k) / dm.cols();
          worst_j = static_cast<int>(k) % dm.cols();
        }
      }
      const fs::path diff_tiff = fs::path(o->out) / (s.name + ".diff.tiff");
      const fs::path diff_png = fs::path(o->out) / (s.name + ".diff.png");
      const float scale = static_cast<float>(std::max(worst, s.tolerance_m));
      datasets::WriteAllOrNothing(
          {{diff_tiff, [&](const fs::path& p) { datasets::WriteFloatTiff(p, dm.rows(), dm.cols(), diff); }},
           {diff_png, [&](const fs::path& p) {
              datasets::WriteColourPng(p, dm.rows(), dm.cols(), diff, -scale, scale);
            }}});
      const bool ok = outside == 0;
      (ok ? passed : failed)++;
      std::printf("%s  %-22s max|diff| = %.3g m at cell (%d, %d), %d of %d cells beyond %.3g m\n",
                  ok ? "PASS" : "FAIL", s.name.c_str(), worst, worst_i, worst_j, outside, cells,
                  s.tolerance_m);
    }
    std::printf("%d passed, %d failed, %d skipped\n", passed, failed, skipped);
    return failed == 0 ? kExitOk : kExitFailure;
  };
}

}  // namespace trocar::cli
