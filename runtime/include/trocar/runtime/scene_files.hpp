#pragma once

#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include "trocar/common/segment.hpp"
#include "trocar/datasets/key_reader.hpp"
#include "trocar/mapping/tissue_map.hpp"
#include "trocar/planning/ds_modulation.hpp"
#include "trocar/planning/dtr.hpp"

/// The scene files of the planner and depth-map commands (docs/modulate.md, docs/dtr.md,
/// docs/mapping.md), read strictly: every error is a ConfigError naming the file and key. Kept out
/// of the commands so that tests and the fuzz harnesses (tests/fuzz) read them as users do.
namespace trocar::runtime {

/// An OctoMap file by extension: .bt (binary) or .ot (full).
mapping::TissueMap LoadMap(const std::string& path);

/// Capsules from a JSON node: a list of {"a", "b", "radius"} (rigid capsules; no "b": a sphere) or
/// {"rcm", "tip", "radius"} (an instrument's rod inside the body).
std::vector<Capsule> ParseCapsules(const datasets::KeyNode& list);

/// A JSON file {"capsules": [...]}.
std::vector<Capsule> LoadCapsules(const std::string& path);

/// One DS modulation step's scene (`trocar modulate`): the input (its obstacles point into
/// `obstacles`) and the parameters, validated.
struct DsScene {
  DsScene() = default;
  DsScene(const DsScene&) = delete;  // input.obstacles views this object's vector
  DsScene& operator=(const DsScene&) = delete;
  planning::DsParams params;
  std::vector<planning::DsObstacle> obstacles;
  planning::DsInput input;
};
/// Filled in place (not returned: `input` views `obstacles`).
void LoadDsScene(const std::filesystem::path& file, DsScene* scene);

/// A scripted DTR obstacle: a capsule, or an instrument through its trocar whose tip follows
/// keyframes (linear in between, held after the last).
struct ScriptedObstacle {
  Capsule capsule;
  bool instrument = false;
  std::vector<std::pair<double, Vec3>> keys;  // (t, tip)

  [[nodiscard]] planning::DtrObstacle At(double t) const;
};

/// A DTR scene in simulated time (`trocar dtr`).
struct DtrScene {
  Vec3 rcm, start, start_direction;
  planning::TrajectoryGoal goal;
  double duration_s = 8.0, dt_s = 0.01, trajectory_time_s = 6.0;
  planning::DtrParams params;
  std::vector<ScriptedObstacle> obstacles;
};
DtrScene LoadDtrScene(const std::string& file);

}  // namespace trocar::runtime
