// `trocar dtr SCENE.json --out DIR`: the global planner (DTR, paper §II) on a scripted scene in
// simulated time. Writes the CPs and the tool per step as CSV, the final spline samples, a summary
// JSON and a PNG of the initial and reconfigured trajectories with the obstacles (paper Figs. 5–6).
// Scene format: docs/dtr.md.
#include <array>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <sstream>

#include "commands.hpp"
#include "trocar/datasets/key_reader.hpp"
#include "scene_io.hpp"
#include "trocar/datasets/all_or_nothing.hpp"
#include "trocar/datasets/image_io.hpp"
#include "trocar/datasets/plot.hpp"
#include "trocar/planning/dtr.hpp"

namespace trocar::cli {

using datasets::KeyNode;
namespace {

namespace fs = std::filesystem;

// A scripted obstacle: a capsule, or an instrument through its trocar whose tip follows
// keyframes (linear in between, held after the last).
struct Scripted {
  Capsule capsule;
  bool instrument = false;
  std::vector<std::pair<double, Vec3>> keys;  // (t, tip)

  planning::DtrObstacle At(double t) const {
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
};

struct DtrScene {
  Vec3 rcm, start, start_direction;
  planning::TrajectoryGoal goal;
  double duration_s = 8.0, dt_s = 0.01, trajectory_time_s = 6.0;
  planning::DtrParams params;
  std::vector<Scripted> obstacles;
};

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
      Scripted sc;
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

std::string Csv(const Vec3& v) {
  std::ostringstream os;
  os.precision(9);
  os << v.x() << "," << v.y() << "," << v.z();
  return os.str();
}

}  // namespace

Action AddDtrCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("dtr", "Run the global planner (DTR) on a scripted scene");
  auto scene_file = std::make_shared<std::string>();
  auto out_dir = std::make_shared<std::string>("dtr-out");
  cmd->add_option("scene", *scene_file, "Scene JSON (docs/dtr.md)")->required();
  cmd->add_option("--out", *out_dir, "Output folder")->capture_default_str();
  return [scene_file, out_dir] {
    const DtrScene s = LoadDtrScene(*scene_file);
    planning::DtrPlanner dtr(s.params);
    if (dtr.Plan(s.rcm, s.start, s.start_direction, s.goal) != Status::kOk) {
      throw ConfigError(*scene_file + ": cannot plan: the start is the goal, or the trajectory needs "
                       "more than " + std::to_string(s.params.max_cps) + " control points");
    }
    const std::vector<Vec3> initial = dtr.cps();
    const double L = (s.goal.position_W - s.start).norm();
    const Vec3 gn = (L / s.trajectory_time_s) * s.goal.arrival_direction_W.normalized();

    std::ostringstream cps_csv, tool_csv, spline_csv;
    cps_csv << "step,t,k,x,y,z,x0,y0,z0\n";
    tool_csv << "step,t,tip_x,tip_y,tip_z,min_clearance,min_ttc,status\n";
    std::vector<planning::DtrObstacle> obs(s.obstacles.size());
    std::vector<planning::HermiteSegment> segs;
    segs.reserve(s.params.max_cps);
    // 3-D polylines of the plot; projected on the x–z and y–z planes at the end.
    struct Series3 {
      std::vector<Vec3> pts;
      std::array<unsigned char, 3> rgb;
      int thickness;
      bool markers, line;
    };
    std::vector<Series3> plot;
    Series3 tool_path{{}, {40, 90, 220}, 2, false, true};
    double min_clearance = INFINITY;
    int counts[6] = {0, 0, 0, 0, 0, 0};
    const int steps = static_cast<int>(std::ceil(s.duration_s / s.dt_s));
    for (int step = 0; step <= steps; ++step) {
      const double t = step * s.dt_s;
      for (std::size_t j = 0; j < obs.size(); ++j) obs[j] = s.obstacles[j].At(t);
      // The plan keeps CP 0 at the start; the tool tip travels along the spline of the current CPs
      // (knots equally spaced in time over trajectory_time).
      const planning::DtrStepReport rep = dtr.Step(s.start, obs, nullptr, s.dt_s);
      ++counts[static_cast<int>(rep.status)];
      min_clearance = std::min(min_clearance, rep.min_clearance_m);
      const double knot = s.trajectory_time_s / static_cast<double>(dtr.cps().size() - 1);
      dtr.Spline(0.0, knot, 0.5 / knot, Vec3::Zero(), gn, &segs);
      const double tt = std::min(t, s.trajectory_time_s);
      const auto seg = std::min<std::size_t>(static_cast<std::size_t>(tt / knot), segs.size() - 1);
      const Vec3 tip = segs[seg].Position(tt);
      tool_path.pts.push_back(tip);
      tool_csv << step << "," << t << "," << Csv(tip) << "," << rep.min_clearance_m << ","
               << rep.min_time_to_collision_s << "," << ToString(rep.status) << "\n";
      for (std::size_t k = 0; k < dtr.cps().size(); ++k) {
        cps_csv << step << "," << t << "," << k << "," << Csv(dtr.cps()[k]) << ","
                << Csv(dtr.original_cps()[k]) << "\n";
      }
      if (step % std::max(1, steps / 6) == 0) {  // obstacle snapshots for the plot
        for (const auto& o : obs) {
          plot.push_back({{o.capsule.axis.a, o.capsule.axis.b}, {30, 30, 30}, 3, false, true});
        }
      }
    }
    spline_csv << "t,x,y,z\n";
    Series3 final_spline{{}, {220, 40, 40}, 2, false, true};
    for (const auto& sg : segs) {
      for (int q = 0; q < 20; ++q) {
        const double t = sg.t0_s() + (sg.t1_s() - sg.t0_s()) * q / 20.0;
        const Vec3 p = sg.Position(t);
        spline_csv << t << "," << Csv(p) << "\n";
        final_spline.pts.push_back(p);
      }
    }
    plot.push_back({initial, {150, 150, 150}, 2, true, true});
    plot.push_back(final_spline);
    plot.push_back({dtr.cps(), {220, 40, 40}, 1, true, false});
    plot.push_back(tool_path);
    plot.push_back({{s.rcm}, {0, 150, 0}, 2, true, false});
    const auto project = [&](int axis) {
      std::vector<datasets::PlotSeries> out;
      for (const Series3& p3 : plot) {
        datasets::PlotSeries p2{{}, p3.rgb, p3.thickness, p3.markers, p3.line};
        for (const Vec3& v : p3.pts) p2.xy.emplace_back(v[axis], v.z());
        out.push_back(p2);
      }
      return out;
    };

    nlohmann::json summary = {{"steps", steps + 1},
                              {"cps", dtr.cps().size()},
                              {"min_clearance", min_clearance},
                              {"margin", s.params.safety_margin_m},
                              {"status_counts", {{"ok", counts[0]}, {"no_solution", counts[2]},
                                                 {"emergency", counts[3]}}}};
    const fs::path out(*out_dir);  // created by the writer, removed again if a file fails
    datasets::WriteAllOrNothing(
        {{out / "cps.csv", datasets::TextFile(cps_csv.str())},
         {out / "tool.csv", datasets::TextFile(tool_csv.str())},
         {out / "spline.csv", datasets::TextFile(spline_csv.str())},
         {out / "summary.json", datasets::TextFile(summary.dump(2) + "\n")},
         {out / "trajectories_xz.png", [&](const fs::path& p) {
            datasets::WritePlotPng(p, project(0), "DTR: initial (grey), reconfigured (red), tool (blue)",
                                   "x [m]", "z [m]");
          }},
         {out / "trajectories_yz.png", [&](const fs::path& p) {
            datasets::WritePlotPng(p, project(1), "DTR: initial (grey), reconfigured (red), tool (blue)",
                                   "y [m]", "z [m]");
          }}});
    std::cout << summary.dump() << "\n";
    return kExitOk;
  };
}

}  // namespace trocar::cli
