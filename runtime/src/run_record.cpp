#include "trocar/runtime/run_record.hpp"

#include <opencv2/imgcodecs.hpp>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>

#include "trocar/datasets/all_or_nothing.hpp"
#include "trocar/datasets/charts.hpp"
#include "trocar/datasets/image_io.hpp"
#include "trocar/common/rcm.hpp"
#include "trocar/runtime/motion_quality.hpp"

namespace trocar::runtime {
namespace {

namespace fs = std::filesystem;
using Writer = std::function<void(const fs::path&)>;

std::string Num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}

std::string Xyz(const Vec3& v) { return Num(v.x()) + "," + Num(v.y()) + "," + Num(v.z()); }

std::string Html(const std::string& s) { return datasets::HtmlEscape(s); }

// t, tip, FSM state and the sample's status (`status_column` names it) per sample.
std::string TrajectoryCsv(const std::vector<control::TrajectorySample>& samples, const char* status_column) {
  std::string s = std::string("t,x,y,z,state,") + status_column + "\n";
  for (const auto& p : samples) {
    s += Num(p.t_s) + "," + Xyz(p.tip_W) + "," + std::string(control::ToString(p.state)) + "," +
         std::string(ToString(p.status)) + "\n";
  }
  return s;
}

constexpr const char* kStyle =
    "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-collapse:collapse}"
    "td,th{border:1px solid #ccc;padding:3px 8px;text-align:left}th{font-weight:normal;color:#333}"
    "figure{display:inline-block;margin:4px}.chart{margin:8px 0}.hint{color:#666;font-size:90%}</style>\n";

// The FSM's phases as bands of a time axis, from the transitions.
std::vector<datasets::ChartBand> PhaseBands(const ClosedLoopResult& r) {
  std::vector<datasets::ChartBand> bands;
  const double t_end = r.frames.empty() ? (r.transitions.empty() ? 0.0 : r.transitions.back().t_s) : r.frames.back().t_s;
  double t0 = r.frames.empty() ? 0.0 : r.frames.front().t_s;
  std::string state = "Idle";
  for (const auto& t : r.transitions) {
    bands.push_back({t0, t.t_s, state, datasets::PhaseColour(state)});
    t0 = t.t_s;
    state = control::ToString(t.to);
  }
  bands.push_back({t0, std::max(t0, t_end), state, datasets::PhaseColour(state)});
  return bands;
}

// The last RCM depth map (depth_map.png) on θ and φ axes in degrees, its colour scale in mm, the
// commanded tool's last direction and the goal's marked.
datasets::Chart DepthMapChart(const ClosedLoopResult& r) {
  constexpr double kDeg = 180.0 / 3.14159265358979323846;
  const mapping::DepthMap& dm = *r.last_depth_map;
  datasets::Chart c{"depth_map", "last RCM depth map (free insertion depth per direction)", "φ [°]", "θ [°]", {}, {}, {},
                    false, 2000, {}, {}};
  c.image.push_back({"depth_map.png", 0.0, 360.0, 0.0, kDeg * dm.spec().theta_max_rad});
  c.colour_scale.push_back({"free depth [mm]", 0.0, 1e3 * dm.spec().r_max_m, datasets::ColourScaleStops(11)});
  const auto mark = [&](const std::string& label, const Vec3& p_W, const char* colour) {
    RodConfig q;
    if (dm.frame().TipToConfig(p_W, &q) != Status::kOk) return;
    const double phi = std::fmod(kDeg * q.phi_rad + 360.0, 360.0);
    c.series.push_back({label, {{phi, kDeg * q.theta_rad}}, colour, false, true, false, 3.0});
  };
  if (!r.executed.empty()) mark("commanded tool (last)", r.executed.back().tip_W, "#ffffff");
  mark("goal", r.goal_W, "#00c000");
  return c;
}

// Paper Figs. 7 and 8 and the path, in mm.
std::vector<datasets::Chart> RunCharts(const ClosedLoopResult& r) {
  constexpr double kMm = 1e3;
  const std::vector<datasets::ChartBand> bands = PhaseBands(r);
  std::vector<datasets::Chart> charts;
  const char* axes[3] = {"x", "y", "z"};
  for (int a = 0; a < 3; ++a) {
    datasets::Chart c{std::string("tip_") + axes[a], std::string("tip ") + axes[a] + " in the world frame W", "t [s]",
                      std::string(axes[a]) + " [mm]", {}, bands, {}, false, 2000, {}, {}};
    datasets::ChartSeries plan{"planned reference (200 Hz)", {}, "#999999", true, false, false, 1.0};
    datasets::ChartSeries tool{"commanded tool's tip", {}, "#2a5ad8", true, false, false, 2.0};
    datasets::ChartSeries other{"surgeon's instrument tip", {}, "#d83a2a", true, false, false, 2.0};
    for (const auto& p : r.planned) plan.xy.emplace_back(p.t_s, kMm * p.tip_W[a]);
    for (const auto& f : r.frames) {
      tool.xy.emplace_back(f.t_s, kMm * f.tip_W[a]);
      if (!f.other_tips_W.empty()) other.xy.emplace_back(f.t_s, kMm * f.other_tips_W[0][a]);
    }
    c.series = {plan, tool, other};
    c.lines = {{kMm * r.approach_W[a], "approach", "#1a8a1a"}, {kMm * r.push_W[a], "push", "#c07000"},
               {kMm * r.safe_W[a], "safe", "#6a4ac0"}};
    charts.push_back(std::move(c));
  }
  datasets::Chart gap{"clearance", "surface gap of the commanded tool", "t [s]", "gap [mm]", {}, bands, {}, false, 2000, {}, {}};
  datasets::ChartSeries inst{"to the surgeon's instrument", {}, "#d83a2a", true, false, false, 2.0};
  datasets::ChartSeries tissue{"to tissue", {}, "#2a5ad8", true, false, false, 2.0};
  for (const auto& f : r.frames) {
    inst.xy.emplace_back(f.t_s, kMm * f.clearance_instruments_m);  // non-finite (none seen) dropped
    tissue.xy.emplace_back(f.t_s, kMm * f.clearance_tissue_m);
  }
  gap.series = {inst, tissue};
  gap.lines = {{kMm * r.safety_margin_m, "safety margin", "#c07000"}, {0.0, "contact", "#444444"}};
  charts.push_back(std::move(gap));
  datasets::Chart path{"path_xz", "tip path seen from the side (x, z in W)", "x [mm]", "z [mm]", {}, {}, {}, true, 2000, {}, {}};
  datasets::ChartSeries plan{"planned reference", {}, "#999999", true, false, false, 1.0};
  datasets::ChartSeries exec{"executed tip", {}, "#2a5ad8", true, false, false, 2.0};
  for (const auto& p : r.planned) plan.xy.emplace_back(kMm * p.tip_W.x(), kMm * p.tip_W.z());
  for (const auto& e : r.executed) exec.xy.emplace_back(kMm * e.tip_W.x(), kMm * e.tip_W.z());
  datasets::ChartSeries goals{"approach, push, safe poses", {{kMm * r.approach_W.x(), kMm * r.approach_W.z()},
                                                             {kMm * r.push_W.x(), kMm * r.push_W.z()},
                                                             {kMm * r.safe_W.x(), kMm * r.safe_W.z()}},
                              "#1a8a1a", false, true, false, 2.0};
  path.series = {plan, exec, goals};
  charts.push_back(std::move(path));
  if (r.last_depth_map) charts.push_back(DepthMapChart(r));
  return charts;
}

}  // namespace

nlohmann::json MotionJson(const ClosedLoopResult& r) {
  const Vec3 start = r.planned.empty() ? r.safe_W : r.planned.front().tip_W;
  const MotionQuality q = MeasureMotion(r.planned, r.executed, start, r.approach_W, r.push_W, r.safe_W);
  const auto peaks = [](const DerivativePeaks& d) {
    return nlohmann::json{{"path_m", d.path_m}, {"peak_speed_mps", d.speed_mps},
                          {"peak_acceleration_mps2", d.acceleration_mps2}, {"peak_jerk_mps3", d.jerk_mps3}};
  };
  nlohmann::json phases = nlohmann::json::object();
  for (int s = 0; s < control::kNumTaskStates; ++s) {
    if (q.time_in_state_s[static_cast<std::size_t>(s)] > 0.0) {
      phases[std::string(control::ToString(static_cast<control::TaskState>(s)))] = q.time_in_state_s[static_cast<std::size_t>(s)];
    }
  }
  return {{"nominal_path_m", q.nominal_path_m}, {"reference", peaks(q.reference)}, {"executed", peaks(q.executed)},
          {"reference_path_ratio", q.reference_path_ratio}, {"executed_path_ratio", q.executed_path_ratio},
          {"contact_peak_speed_mps", q.contact_peak_speed_mps}, {"chatter_per_s", q.chatter_per_s},
          {"time_in_state_s", phases}};
}

int TaskExitCode(const char* command, const ClosedLoopResult& r) {
  if (r.completed) return 0;
  std::cerr << "trocar " << command << ": the task did not complete: final state " << control::ToString(r.final_state)
            << (r.transitions.empty() ? std::string() : std::string(" (") + r.transitions.back().reason.data() + ")")
            << "\n";
  return 1;
}

std::string PlannedCsv(const ClosedLoopResult& r) { return TrajectoryCsv(r.planned, "status"); }
std::string ExecutedCsv(const ClosedLoopResult& r) { return TrajectoryCsv(r.executed, "command"); }

nlohmann::json FiniteOrNull(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); }

double NearestRank(const std::vector<double>& sorted, double q) {
  return sorted[static_cast<std::size_t>(q * static_cast<double>(sorted.size() - 1) + 0.5)];
}

nlohmann::json QuantileSummary(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const auto q = [&](double p) { return v.empty() ? 0.0 : NearestRank(v, p); };
  return nlohmann::json{{"p50", q(0.5)}, {"p90", q(0.9)}, {"max", q(1.0)}};
}

nlohmann::json WriteRunRecord(const fs::path& dir, const ClosedLoopResult& r, const std::string& clock,
                              const nlohmann::json& extra_metrics, const std::string& extra_html) {
  using nlohmann::json;
  json m;
  m["scenario"] = r.name;
  m["clock"] = clock;
  json visited = json::array({"Idle"});
  for (const auto& t : r.transitions) visited.push_back(std::string(control::ToString(t.to)));
  m["states_visited"] = visited;
  m["final_state"] = std::string(control::ToString(r.final_state));
  m["completed"] = r.completed;
  m["min_clearance_m"] = {{"instruments", FiniteOrNull(r.min_clearance_instruments_m)},
                          {"tissue", FiniteOrNull(r.min_clearance_tissue_free_m)},
                          {"tissue_in_contact_phases", FiniteOrNull(r.min_clearance_tissue_contact_m)}};
  m["goal_error_m"] = FiniteOrNull(r.goal_error_m);
  json pe = json::object();
  for (const auto& [name, e] : r.phase_errors) pe[name] = e;
  m["phase_goal_error_m"] = pe;
  json misses = json::object(), skipped = json::object(), times = json::object(), runs = json::object();
  for (const auto& l : r.loops) {
    (l.best_effort ? skipped : misses)[l.name] = l.misses;
    runs[l.name] = l.runs;
    times[l.name] = {{"p50", l.Percentile(0.5)}, {"p90", l.Percentile(0.9)}, {"p99", l.Percentile(0.99)},
                     {"max", l.Percentile(1.0)}, {"period_us", l.period_s * 1e6},
                     {"max_lateness_us", l.max_lateness_s * 1e6}, {"sched_fifo", l.realtime},
                     {"late_releases", l.late_releases}};
  }
  m["deadline_misses"] = misses;
  m["best_effort_skipped_releases"] = skipped;  // the simulator's camera, the background self-check
  m["loop_runs"] = runs;
  m["loop_time_us"] = times;
  m["realtime_memory"] = {{"malloc_keeps_memory", r.realtime_memory.malloc_keeps_memory},
                          {"locked", r.realtime_memory.locked}};
  const auto perc = [&](auto get) {
    std::vector<double> v;
    for (const auto& f : r.frames) {
      if (f.perceived) v.push_back(get(f.perception.timings));
    }
    return QuantileSummary(std::move(v));
  };
  m["perception_ms"] = {{"depth", perc([](const auto& t) { return t.depth_ms; })},
                        {"segment", perc([](const auto& t) { return t.segment_ms; })},
                        {"integrate", perc([](const auto& t) { return t.integrate_ms; })},
                        {"scene_update", perc([](const auto& t) { return t.scene_ms; })},
                        {"total", perc([](const auto& t) { return t.total_ms; })}};
  m["frames"] = std::count_if(r.frames.begin(), r.frames.end(), [](const FrameRecord& f) { return f.perceived; });
  json tr = json::array();
  for (const auto& t : r.transitions) {
    tr.push_back({{"t_s", t.t_s}, {"from", std::string(control::ToString(t.from))},
                  {"to", std::string(control::ToString(t.to))}, {"reason", std::string(t.reason.data())}});
  }
  m["transitions"] = tr;
  m["clearance_reference"] = r.clearance_reference;
  m["motion"] = MotionJson(r);
  const auto v3 = [](const Vec3& v) { return json::array({v.x(), v.y(), v.z()}); };
  m["task_poses_m"] = {{"goal", v3(r.goal_W)}, {"approach", v3(r.approach_W)}, {"push", v3(r.push_W)},
                       {"safe", v3(r.safe_W)}, {"approach_standoff", (r.approach_W - r.goal_W).norm()}};
  m["wall_time_s"] = r.wall_s;
  for (const auto& [key, value] : extra_metrics.items()) m[key] = value;

  // Per-frame records.
  std::string frames = "t,state,tip_x,tip_y,tip_z,clearance_instruments_m,clearance_tissue_m,tissue_points,voxels_flipped,chunks_rebuilt,detected,tracks,lost_tracks\n";
  for (const auto& f : r.frames) {
    frames += Num(f.t_s) + "," + std::string(control::ToString(f.state)) + "," + Xyz(f.tip_W) + "," +
              Num(f.clearance_instruments_m) + "," + Num(f.clearance_tissue_m) + "," +
              std::to_string(f.perception.tissue_points) + "," + std::to_string(f.perception.voxels_flipped) + "," +
              std::to_string(f.perception.chunks_rebuilt) + "," + std::to_string(f.perception.instruments_detected) + "," +
              std::to_string(f.perception.tracks) + "," + std::to_string(f.perception.lost_tracks) + "\n";
  }
  std::string fsm = "t,from,to,reason\n";
  for (const auto& t : r.transitions) {
    fsm += Num(t.t_s) + "," + std::string(control::ToString(t.from)) + "," + std::string(control::ToString(t.to)) +
           ",\"" + std::string(t.reason.data()) + "\"\n";
  }

  // Charts: coordinates over time (paper Fig. 7), distances over time (Fig. 8), the path; the FSM
  // phases shaded on every time axis.
  const std::vector<datasets::Chart> charts = RunCharts(r);
  std::vector<std::pair<fs::path, Writer>> out;
  if (r.last_depth_map) {
    const mapping::DepthMap& dm = *r.last_depth_map;
    out.emplace_back(dir / "depth_map.tiff", [&dm](const fs::path& p) { datasets::WriteFloatTiff(p, dm.rows(), dm.cols(), dm.data()); });
    out.emplace_back(dir / "depth_map.png", [&dm](const fs::path& p) {
      datasets::WriteColourPng(p, dm.rows(), dm.cols(), dm.data(), 0.0f, static_cast<float>(dm.spec().r_max_m));
    });
  }
  out.emplace_back(dir / "tissue_map.bt", datasets::TextFile(r.tissue_map_bt));
  std::string imgs;
  for (std::size_t i = 0; i < r.kept_frames.size(); ++i) {
    char name[64];
    std::snprintf(name, sizeof name, "frames/overlay_%03zu.png", i);
    const cv::Mat img = r.kept_frames[i].second;
    out.emplace_back(dir / name, [img](const fs::path& p) {
      if (!cv::imwrite(p.string() + ".png", img)) throw Error(p.string() + ": cannot write");
      fs::rename(p.string() + ".png", p);
    });
    imgs += "<figure><img src=\"" + std::string(name) + "\" width=\"320\"><figcaption>t = " +
            datasets::FormatQuantity(r.kept_frames[i].first, datasets::Quantity::kDuration) + "</figcaption></figure>\n";
  }
  out.emplace_back(dir / "trajectory_planned.csv", datasets::TextFile(PlannedCsv(r)));
  out.emplace_back(dir / "trajectory_executed.csv", datasets::TextFile(ExecutedCsv(r)));
  out.emplace_back(dir / "frames.csv", datasets::TextFile(frames));
  out.emplace_back(dir / "fsm_transitions.csv", datasets::TextFile(fsm));
  out.emplace_back(dir / "metrics.json", datasets::TextFile(m.dump(2) + "\n"));

  using datasets::FormatQuantity;
  using Q = datasets::Quantity;
  std::ostringstream h;
  h << datasets::ChartPageHead("trocar run: " + r.name, kStyle);
  h << "<h1>trocar closed loop: " << Html(r.name) << "</h1>\n<p>Clock: " << Html(clock)
    << ". Final state: <b>" << Html(m["final_state"].get<std::string>()) << "</b>"
    << (r.completed ? " (task completed)" : " (task not completed)") << ".</p>\n<table>\n";
  const nlohmann::json& mo = m["motion"];
  const auto row = [&h](const std::string& name, const std::string& value) {
    h << "<tr><th>" << Html(name) << "</th><td>" << Html(value) << "</td></tr>\n";
  };
  row("least gap to the instruments", FormatQuantity(r.min_clearance_instruments_m, Q::kLength));
  row("least gap to tissue (Appro, Depart)", FormatQuantity(r.min_clearance_tissue_free_m, Q::kLength));
  row("goal error (largest over the phases)", FormatQuantity(r.goal_error_m, Q::kLength));
  row("path: nominal / reference / executed",
      FormatQuantity(mo["nominal_path_m"].get<double>(), Q::kLength) + " / " +
          FormatQuantity(mo["reference"]["path_m"].get<double>(), Q::kLength) + " / " +
          FormatQuantity(mo["executed"]["path_m"].get<double>(), Q::kLength));
  row("reference peak speed / acceleration / jerk",
      FormatQuantity(mo["reference"]["peak_speed_mps"].get<double>(), Q::kSpeed) + " / " +
          FormatQuantity(mo["reference"]["peak_acceleration_mps2"].get<double>(), Q::kAcceleration) + " / " +
          FormatQuantity(mo["reference"]["peak_jerk_mps3"].get<double>(), Q::kJerk));
  for (const auto& l : r.loops) {
    row("loop " + l.name + " (" + FormatQuantity(1.0 / l.period_s, Q::kRatio) + " Hz)",
        std::to_string(l.runs) + " runs, " + std::to_string(l.misses) +
            (l.best_effort ? " skipped releases (best effort)" : " deadline misses") + ", median " +
            FormatQuantity(l.Percentile(0.5) * 1e-6, Q::kDuration) + ", p99 " +
            FormatQuantity(l.Percentile(0.99) * 1e-6, Q::kDuration));
  }
  h << "</table>\n" << extra_html << "<h2>State machine</h2>\n<table><tr><th>t</th><th>from</th><th>to</th><th>reason</th></tr>\n";
  for (const auto& t : r.transitions) {
    h << "<tr><td>" << FormatQuantity(t.t_s, Q::kDuration) << "</td><td>" << control::ToString(t.from) << "</td><td>"
      << control::ToString(t.to) << "</td><td>" << Html(t.reason.data()) << "</td></tr>\n";
  }
  h << "</table>\n<p class=\"hint\">Charts: hover for values, click a legend entry to hide its series, drag across a "
       "chart to zoom its time axis (double-click resets). Shaded: the task's phases.</p>\n";
  h << "<h2 id=\"fig7\">Tool tip and the surgeon's instrument over time (cf. paper Fig. 7)</h2>\n";
  for (const auto& c : charts) {
    if (c.id == "clearance") h << "<h2 id=\"fig8\">Distances over time (cf. paper Fig. 8)</h2>\n";
    if (c.id == "path_xz") h << "<h2 id=\"path\">Path</h2>\n";
    if (c.id == "depth_map") h << "<h2 id=\"depthmap\">Last RCM depth map</h2>\n";
    h << datasets::ChartElement(c);
  }
  h << "<h2>Frames with overlays (instruments tinted blue)</h2>\n" << imgs << "</body></html>\n";
  out.emplace_back(dir / "report_data.js", datasets::TextFile(datasets::ChartDataScript(charts)));
  out.emplace_back(dir / "report.html", datasets::TextFile(h.str()));

  fs::create_directories(dir / "frames");
  datasets::WriteAllOrNothing(out);
  return m;
}

}  // namespace trocar::runtime
