#include "trocar/runtime/run_record.hpp"

#include <opencv2/imgcodecs.hpp>

#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>

#include "trocar/datasets/all_or_nothing.hpp"
#include "trocar/datasets/image_io.hpp"
#include "trocar/runtime/motion_quality.hpp"
#include "trocar/datasets/plot.hpp"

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

std::string Html(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (c == '<') o += "&lt;";
    else if (c == '>') o += "&gt;";
    else if (c == '&') o += "&amp;";
    else o += c;
  }
  return o;
}

// t, tip, FSM state and the sample's status (`status_column` names it) per sample.
std::string TrajectoryCsv(const std::vector<control::TrajectorySample>& samples, const char* status_column) {
  std::string s = std::string("t,x,y,z,state,") + status_column + "\n";
  for (const auto& p : samples) {
    s += Num(p.t_s) + "," + Xyz(p.tip_W) + "," + std::string(control::ToString(p.state)) + "," +
         std::string(ToString(p.status)) + "\n";
  }
  return s;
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
  std::string frames = "t,state,tip_x,tip_y,tip_z,clearance_instruments_m,clearance_tissue_m,tissue_points,voxels_flipped,chunks_rebuilt,detected\n";
  for (const auto& f : r.frames) {
    frames += Num(f.t_s) + "," + std::string(control::ToString(f.state)) + "," + Xyz(f.tip_W) + "," +
              Num(f.clearance_instruments_m) + "," + Num(f.clearance_tissue_m) + "," +
              std::to_string(f.perception.tissue_points) + "," + std::to_string(f.perception.voxels_flipped) + "," +
              std::to_string(f.perception.chunks_rebuilt) + "," + std::to_string(f.perception.instruments_detected) + "\n";
  }
  std::string fsm = "t,from,to,reason\n";
  for (const auto& t : r.transitions) {
    fsm += Num(t.t_s) + "," + std::string(control::ToString(t.from)) + "," + std::string(control::ToString(t.to)) +
           ",\"" + std::string(t.reason.data()) + "\"\n";
  }

  // Plots: coordinates over time (paper Fig. 7), distances over time (Fig. 8), the path.
  std::vector<std::pair<fs::path, Writer>> out;
  const std::array<unsigned char, 3> blue{40, 90, 220}, red{220, 40, 40}, grey{150, 150, 150}, green{0, 150, 0};
  const char* axes[3] = {"x", "y", "z"};
  for (int a = 0; a < 3; ++a) {
    datasets::PlotSeries tool{{}, blue, 2, false, true}, obst{{}, red, 2, false, true}, plan{{}, grey, 1, false, true};
    for (const auto& f : r.frames) {
      tool.xy.emplace_back(f.t_s, f.tip_W[a]);
      if (!f.other_tips_W.empty()) obst.xy.emplace_back(f.t_s, f.other_tips_W[0][a]);
    }
    for (std::size_t i = 0; i < r.planned.size(); i += 10) plan.xy.emplace_back(r.planned[i].t_s, r.planned[i].tip_W[a]);
    const std::string name = std::string("tip_") + axes[a] + ".png";
    out.emplace_back(dir / name, [=](const fs::path& p) {
      datasets::WritePlotPng(p, {plan, obst, tool}, std::string("tool tip (blue), planned (grey), surgeon's tip (red): ") + axes[a],
                             "t [s]", std::string(axes[a]) + " [m]", 900, 400, false);
    });
  }
  {
    datasets::PlotSeries ci{{}, red, 2, false, true}, ct{{}, blue, 2, false, true};
    for (const auto& f : r.frames) {
      if (std::isfinite(f.clearance_instruments_m)) ci.xy.emplace_back(f.t_s, f.clearance_instruments_m);
      if (std::isfinite(f.clearance_tissue_m)) ct.xy.emplace_back(f.t_s, f.clearance_tissue_m);
    }
    datasets::PlotSeries zero{{{r.frames.empty() ? 0.0 : r.frames.front().t_s, 0.0}, {r.frames.empty() ? 1.0 : r.frames.back().t_s, 0.0}}, grey, 1, false, true};
    out.emplace_back(dir / "clearance.png", [=](const fs::path& p) {
      datasets::WritePlotPng(p, {zero, ci, ct}, "surface gap to the surgeon's instrument (red) and to tissue (blue)",
                             "t [s]", "gap [m]", 900, 400, false);
    });
  }
  {
    datasets::PlotSeries plan{{}, grey, 1, false, true}, exec{{}, blue, 2, false, true};
    for (std::size_t i = 0; i < r.planned.size(); i += 4) plan.xy.emplace_back(r.planned[i].tip_W.x(), r.planned[i].tip_W.z());
    for (const auto& e : r.executed) exec.xy.emplace_back(e.tip_W.x(), e.tip_W.z());
    datasets::PlotSeries goals{{{r.approach_W.x(), r.approach_W.z()}, {r.push_W.x(), r.push_W.z()}, {r.safe_W.x(), r.safe_W.z()}}, green, 2, true, false};
    out.emplace_back(dir / "path_xz.png", [=](const fs::path& p) {
      datasets::WritePlotPng(p, {plan, exec, goals}, "planned (grey) and executed (blue) tip path, goals (green)", "x [m]", "z [m]");
    });
  }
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
    imgs += "<figure><img src=\"" + std::string(name) + "\" width=\"320\"><figcaption>t = " + Num(r.kept_frames[i].first) +
            " s</figcaption></figure>\n";
  }
  out.emplace_back(dir / "trajectory_planned.csv", datasets::TextFile(PlannedCsv(r)));
  out.emplace_back(dir / "trajectory_executed.csv", datasets::TextFile(ExecutedCsv(r)));
  out.emplace_back(dir / "frames.csv", datasets::TextFile(frames));
  out.emplace_back(dir / "fsm_transitions.csv", datasets::TextFile(fsm));
  out.emplace_back(dir / "metrics.json", datasets::TextFile(m.dump(2) + "\n"));

  std::ostringstream h;
  h << "<!doctype html><html><head><meta charset=\"utf-8\"><title>trocar run: " << Html(r.name)
    << "</title><style>body{font-family:sans-serif;max-width:1000px;margin:auto}table{border-collapse:collapse}"
       "td,th{border:1px solid #ccc;padding:3px 8px}figure{display:inline-block;margin:4px}</style></head><body>\n";
  h << "<h1>trocar closed loop: " << Html(r.name) << "</h1>\n<p>Clock: " << Html(clock)
    << ". Final state: <b>" << Html(m["final_state"].get<std::string>()) << "</b>"
    << (r.completed ? " (task completed)" : " (task not completed)") << ".</p>\n<table>\n";
  h << "<tr><th>minimum clearance to the instruments</th><td>" << Num(r.min_clearance_instruments_m) << " m</td></tr>\n";
  h << "<tr><th>minimum clearance to tissue (Appro, Depart)</th><td>" << Num(r.min_clearance_tissue_free_m) << " m</td></tr>\n";
  h << "<tr><th>goal error (largest over the phases)</th><td>" << Num(r.goal_error_m) << " m</td></tr>\n";
  for (const auto& l : r.loops) {
    h << "<tr><th>loop " << Html(l.name) << " (" << Num(1.0 / l.period_s) << " Hz)</th><td>" << l.runs << " runs, "
      << l.misses << (l.best_effort ? " skipped releases (best effort)" : " deadline misses") << ", median " << Num(l.Percentile(0.5)) << " µs, p99 " << Num(l.Percentile(0.99))
      << " µs</td></tr>\n";
  }
  h << "</table>\n" << extra_html << "<h2>State machine</h2>\n<table><tr><th>t [s]</th><th>from</th><th>to</th><th>reason</th></tr>\n";
  for (const auto& t : r.transitions) {
    h << "<tr><td>" << Num(t.t_s) << "</td><td>" << control::ToString(t.from) << "</td><td>" << control::ToString(t.to)
      << "</td><td>" << Html(t.reason.data()) << "</td></tr>\n";
  }
  h << "</table>\n<h2>Tool tip and obstacle coordinates over time (cf. paper Fig. 7)</h2>\n"
       "<img src=\"tip_x.png\"><img src=\"tip_y.png\"><img src=\"tip_z.png\">\n"
       "<h2>Tool–obstacle distance over time (cf. paper Fig. 8)</h2>\n<img src=\"clearance.png\">\n"
       "<h2>Path</h2>\n<img src=\"path_xz.png\">\n";
  if (r.last_depth_map) h << "<h2>Last RCM depth map</h2>\n<img src=\"depth_map.png\" width=\"720\">\n";
  h << "<h2>Frames with overlays (instruments tinted blue)</h2>\n" << imgs << "</body></html>\n";
  out.emplace_back(dir / "report.html", datasets::TextFile(h.str()));

  fs::create_directories(dir / "frames");
  datasets::WriteAllOrNothing(out);
  return m;
}

}  // namespace trocar::runtime
