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
#include "trocar/runtime/scene_files.hpp"
#include "trocar/datasets/all_or_nothing.hpp"
#include "trocar/datasets/image_io.hpp"
#include "trocar/datasets/charts.hpp"
#include "trocar/planning/dtr.hpp"

namespace trocar::cli {

using runtime::DtrScene;
using runtime::LoadDtrScene;
namespace {

namespace fs = std::filesystem;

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
  cmd->add_option("--out", *out_dir, "Output folder")->capture_default_str()->check(OutputFolder());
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
      std::string label;
      std::vector<Vec3> pts;
      std::string colour;
      double width_px;
      bool markers, line;
    };
    std::vector<Series3> plot;
    Series3 tool_path{"tool tip", {}, "#2a5ad8", 2, false, true};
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
          plot.push_back({"obstacle axis at t = " + datasets::FormatQuantity(t, datasets::Quantity::kDuration),
                          {o.capsule.axis.a, o.capsule.axis.b}, "#333333", 3, false, true});
        }
      }
    }
    spline_csv << "t,x,y,z\n";
    Series3 final_spline{"reconfigured trajectory", {}, "#d83a2a", 2, false, true};
    for (const auto& sg : segs) {
      for (int q = 0; q < 20; ++q) {
        const double t = sg.t0_s() + (sg.t1_s() - sg.t0_s()) * q / 20.0;
        const Vec3 p = sg.Position(t);
        spline_csv << t << "," << Csv(p) << "\n";
        final_spline.pts.push_back(p);
      }
    }
    plot.push_back({"initial trajectory", initial, "#999999", 2, true, true});
    plot.push_back(final_spline);
    plot.push_back({"control points", dtr.cps(), "#d83a2a", 1, true, false});
    plot.push_back(tool_path);
    plot.push_back({"RCM (trocar)", {s.rcm}, "#1a8a1a", 2, true, false});
    const auto project = [&](int axis) {  // in mm, seen along the other horizontal axis
      const std::string a = axis == 0 ? "x" : "y";
      datasets::Chart c{"trajectories_" + a + "z", "DTR trajectories in the " + a + "-z plane", a + " [mm]", "z [mm]",
                        {}, {}, {}, true, 2000, {}, {}};
      for (const Series3& p3 : plot) {
        datasets::ChartSeries p2{p3.label, {}, p3.colour, p3.line, p3.markers, false, p3.width_px};
        for (const Vec3& v : p3.pts) p2.xy.emplace_back(1e3 * v[axis], 1e3 * v.z());
        c.series.push_back(std::move(p2));
      }
      return c;
    };
    const std::vector<datasets::Chart> charts = {project(0), project(1)};
    std::string html = datasets::ChartPageHead("trocar dtr", "<style>body{font-family:sans-serif;max-width:1000px;margin:auto}</style>\n") +
                       "<h1>Dynamic trajectory reconfiguration</h1>\n";
    for (const auto& c : charts) html += datasets::ChartElement(c);
    html += "</body></html>\n";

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
         {out / "report_data.js", datasets::TextFile(datasets::ChartDataScript(charts))},
         {out / "report.html", datasets::TextFile(html)}});
    std::cout << summary.dump() << "\n";
    return kExitOk;
  };
}

}  // namespace trocar::cli
