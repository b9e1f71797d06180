#include "trocar/runtime/scene_files.hpp"

#include <algorithm>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <system_error>

#include "trocar/common/status.hpp"

namespace trocar::runtime {

using datasets::KeyNode;

// ---- depth-map scenes ----

mapping::TissueMap LoadMap(const std::string& path) {
  // Maps are read whole into memory: a bound on the file, far above any tissue map (a 0.3 m
  // volume at 1 mm, every voxel stored, is about 60 MB as .ot).
  constexpr std::uintmax_t kMaxMapBytes = std::uintmax_t{1} << 30;
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) throw ConfigError(path + ": is a folder, not a map file");
  if (const std::uintmax_t n = std::filesystem::file_size(path, ec); !ec && n > kMaxMapBytes) {
    throw ConfigError(path + ": " + std::to_string(n) + " bytes, more than the 1 GiB a map file may have");
  }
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


// ---- DS modulation scenes (docs/modulate.md) ----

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

}  // namespace

void LoadDsScene(const std::filesystem::path& file, DsScene* s) {
  const datasets::InputDocument doc = datasets::LoadJsonInput(file);
  const KeyNode root(doc);
  root.OnlyKeys({"rcm", "tip", "desired_tip_velocity", "dt", "params", "obstacles"});
  if (root.Has("params")) s->params = LoadDsParams(root["params"]);
  s->obstacles.clear();
  if (root.Has("obstacles")) {
    const KeyNode list = root["obstacles"];
    for (std::size_t i = 0; i < list.Size(); ++i) s->obstacles.push_back(LoadObstacle(list.At(i)));
  }
  s->params.max_obstacles = std::max<std::size_t>(s->obstacles.size(), 1);
  root.Child("params").Checked([&] { s->params.Validate(); });
  planning::DsInput& in = s->input;
  in.rcm = root["rcm"].Vector3(kMaxPositionM);
  in.tip = root["tip"].Vector3(kMaxPositionM);
  in.desired_tip_velocity = root["desired_tip_velocity"].Vector3(kMaxSpeedMps);
  in.dt_s = root.Number("dt", in.dt_s);
  if (!(in.dt_s > 0.0 && in.dt_s <= 1.0)) root["dt"].Fail("must be in (0, 1] s");
  in.obstacles = s->obstacles;
}

// ---- DTR scenes (docs/dtr.md) ----

planning::DtrObstacle ScriptedObstacle::At(double t) const {
  planning::DtrObstacle o{capsule, Vec3::Zero(), Vec3::Zero()};
  if (!instrument || keys.empty()) return o;
  Vec3 tip = keys.front().second, vel = Vec3::Zero();
  for (std::size_t i = 0; i + 1 < keys.size(); ++i) {
    if (t >= keys[i].first && t < keys[i + 1].first) {
      const double f = (t - keys[i].first) / (keys[i + 1].first - keys[i].first);
      tip = keys[i].second + f * (keys[i + 1].second - keys[i].second);
      vel = (keys[i + 1].second - keys[i].second) / (keys[i + 1].first - keys[i].first);
      break;
    }
    if (t >= keys[i + 1].first) tip = keys[i + 1].second;
  }
  o.capsule.axis.b = tip;
  o.velocity_b = vel;
  return o;
}

DtrScene LoadDtrScene(const std::string& file) {
  const datasets::InputDocument doc = datasets::LoadJsonInput(file);
  const KeyNode root(doc);
  root.OnlyKeys({"description", "rcm", "start", "start_direction", "goal", "duration", "dt",
                 "trajectory_time", "params", "obstacles"});
  DtrScene s;
  if (root.Has("description")) (void)root["description"].String();  // free text, but text
  // Positions within 10 m of W's origin (an abdomen is 0.3 m across; beyond, distances square to
  // infinity), at most 10 min simulated in at most 10⁶ steps of at least 0.1 ms.
  constexpr double kMaxNorm = 10.0;
  s.rcm = root["rcm"].Vector3(kMaxNorm);
  s.start = root["start"].Vector3(kMaxNorm);
  // [0, 0, 0] or absent: no current direction of motion, the initial cubic starts toward the goal.
  s.start_direction = root.Has("start_direction") ? root["start_direction"].Vector3(kMaxNorm) : Vec3::Zero();
  const KeyNode g = root["goal"];
  g.OnlyKeys({"position", "arrival_direction", "on_surface"});
  s.goal.position_W = g["position"].Vector3(kMaxNorm);
  s.goal.arrival_direction_W = g["arrival_direction"].Vector3(kMaxNorm);
  s.goal.on_surface = g.Bool("on_surface", true);
  if (s.goal.arrival_direction_W.norm() == 0.0) g["arrival_direction"].Fail("must be non-zero");
  s.duration_s = root.Number("duration", s.duration_s);
  s.dt_s = root.Number("dt", s.dt_s);
  s.trajectory_time_s = root.Number("trajectory_time", s.trajectory_time_s);
  if (!(s.dt_s >= 1e-4 && s.dt_s <= 1.0)) root["dt"].Fail("must be in [0.0001, 1] s");
  if (!(s.duration_s > 0.0 && s.duration_s <= 600.0)) root["duration"].Fail("must be in (0, 600] s");
  if (!(s.duration_s / s.dt_s <= 1e6)) root["duration"].Fail("needs more than 10^6 steps of dt: shorten it or raise dt");
  if (!(s.trajectory_time_s > 0.0 && s.trajectory_time_s <= 600.0)) root["trajectory_time"].Fail("must be in (0, 600] s");
  if (root.Has("params")) {
    const KeyNode p = root["params"];
    p.OnlyKeys({"cp_spacing", "tool_radius", "safety_margin", "influence", "k_repulsion", "k_origin",
                "k_neighbour", "damping", "max_cp_speed"});
    s.params.cp_spacing_m = p.Number("cp_spacing", s.params.cp_spacing_m);
    s.params.tool_radius_m = p.Number("tool_radius", s.params.tool_radius_m);
    s.params.safety_margin_m = p.Number("safety_margin", s.params.safety_margin_m);
    s.params.influence_m = p.Number("influence", s.params.influence_m);
    s.params.k_repulsion = p.Number("k_repulsion", s.params.k_repulsion);
    s.params.k_origin = p.Number("k_origin", s.params.k_origin);
    s.params.k_neighbour = p.Number("k_neighbour", s.params.k_neighbour);
    s.params.damping = p.Number("damping", s.params.damping);
    s.params.max_cp_speed_mps = p.Number("max_cp_speed", s.params.max_cp_speed_mps);
    p.Checked([&] { s.params.Validate(); });
  }
  if (root.Has("obstacles")) {
    const KeyNode list = root["obstacles"];
    if (list.Size() > s.params.max_obstacles)
      list.Fail("has " + std::to_string(list.Size()) + " obstacles; the planner takes at most " + std::to_string(s.params.max_obstacles));
    for (std::size_t i = 0; i < list.Size(); ++i) {
      const KeyNode o = list.At(i);
      ScriptedObstacle sc;
      const std::string type = o["type"].String();
      if (type == "capsule") {
        o.OnlyKeys({"type", "a", "b", "radius"});
        sc.capsule = {{o["a"].Vector3(kMaxNorm), o["b"].Vector3(kMaxNorm)}, o["radius"].Number()};
      } else if (type == "instrument") {
        o.OnlyKeys({"type", "rcm", "radius", "keyframes"});
        const KeyNode keys = o["keyframes"];
        if (keys.Size() == 0) keys.Fail("needs at least one keyframe");
        for (std::size_t k = 0; k < keys.Size(); ++k) {
          const KeyNode key = keys.At(k);
          key.OnlyKeys({"t", "tip"});
          sc.keys.emplace_back(key["t"].Number(), key["tip"].Vector3(kMaxNorm));
          if (k > 0 && !(sc.keys[k].first > sc.keys[k - 1].first)) key["t"].Fail("times must increase");
        }
        sc.instrument = true;
        sc.capsule = {{o["rcm"].Vector3(kMaxNorm), sc.keys.front().second}, o["radius"].Number()};
      } else {
        o["type"].Fail("unknown obstacle type '" + type + "' (capsule, instrument)");
      }
      if (!(sc.capsule.radius_m >= 0.0 && sc.capsule.radius_m <= 1.0)) o["radius"].Fail("must be in [0, 1] m");
      s.obstacles.push_back(sc);
    }
  }
  return s;
}

}  // namespace trocar::runtime
