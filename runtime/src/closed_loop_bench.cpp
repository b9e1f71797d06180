#include "trocar/runtime/closed_loop_bench.hpp"

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <sstream>
#include <thread>

#include "trocar/common/status.hpp"
#include "trocar/datasets/all_or_nothing.hpp"
#include "trocar/datasets/key_reader.hpp"
#include "trocar/datasets/charts.hpp"
#include "trocar/runtime/run_record.hpp"

extern char** environ;

namespace trocar::runtime {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

double Num(const datasets::KeyNode& n, std::string_view key) {
  return n.Has(key) && n[key].json().is_number() ? n[key].json().get<double>() : NAN;
}

// A scene that runs past this on the wall clock is killed (a hang is that scene's failure).
constexpr double kSceneWallLimitS = 900.0;

// A number as text, all 17 significant digits unless told (the CSV keeps full precision); "" if not finite.
std::string Text(double v, int precision = 17) {
  if (!std::isfinite(v)) return "";
  char b[32];
  std::snprintf(b, sizeof b, "%.*g", precision, v);
  return b;
}

// The nearest-rank quantile of the finite values (NaN when there are none).
double Quantile(std::vector<double> v, double q) {
  v.erase(std::remove_if(v.begin(), v.end(), [](double x) { return !std::isfinite(x); }), v.end());
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  return NearestRank(v, q);
}

}  // namespace

SceneRow ReadSceneRow(const std::string& scene, int exit_code, const fs::path& metrics_json) {
  SceneRow r;
  r.scene = scene;
  r.exit_code = exit_code;
  if (!fs::exists(metrics_json)) {
    r.final_state = "(no result)";
    r.reason = exit_code == -1 ? "killed: ran past the wall-clock limit or by a signal"
                               : "demo exited " + std::to_string(exit_code) + " without metrics.json (see its stderr.txt)";
    return r;
  }
  try {
    const datasets::InputDocument doc = datasets::LoadJsonInput(metrics_json);
    const datasets::KeyNode m(doc);
    r.name = m["scenario"].String();
    r.final_state = m["final_state"].String();
    r.completed = m["completed"].Bool();
    const datasets::KeyNode tr = m["transitions"];
    if (tr.Size() > 0) r.reason = tr.At(tr.Size() - 1)["reason"].String();
    r.at_time_limit = !r.completed && r.final_state != "Z-emergency" && r.final_state != "No-solution";
    r.min_clearance_instruments_m = Num(m["min_clearance_m"], "instruments");
    r.min_clearance_tissue_m = Num(m["min_clearance_m"], "tissue");
    r.goal_error_m = Num(m, "goal_error_m");
    r.wall_s = Num(m, "wall_time_s");
    if (m.Has("motion")) {
      const datasets::KeyNode q = m["motion"];
      r.nominal_path_m = Num(q, "nominal_path_m");
      r.reference_path_ratio = Num(q, "reference_path_ratio");
      r.executed_path_ratio = Num(q, "executed_path_ratio");
      r.contact_peak_speed_mps = Num(q, "contact_peak_speed_mps");
      r.chatter_per_s = Num(q, "chatter_per_s");
      r.reference_peak_speed_mps = Num(q["reference"], "peak_speed_mps");
      r.reference_peak_acceleration_mps2 = Num(q["reference"], "peak_acceleration_mps2");
      r.reference_peak_jerk_mps3 = Num(q["reference"], "peak_jerk_mps3");
      r.executed_peak_speed_mps = Num(q["executed"], "peak_speed_mps");
      r.executed_peak_acceleration_mps2 = Num(q["executed"], "peak_acceleration_mps2");
      r.executed_peak_jerk_mps3 = Num(q["executed"], "peak_jerk_mps3");
      r.time_in_state_s = q["time_in_state_s"].json();
    }
  } catch (const ConfigError& e) {
    r.final_state = "(unreadable result)";
    r.reason = e.what();
  }
  return r;
}

json RowJson(const SceneRow& r) {
  const auto f = FiniteOrNull;
  return {{"scene", r.scene},
          {"name", r.name},
          {"exit_code", r.exit_code},
          {"final_state", r.final_state},
          {"reason", r.reason},
          {"completed", r.completed},
          {"at_time_limit", r.at_time_limit},
          {"collided", r.collided()},
          {"min_clearance_instruments_m", f(r.min_clearance_instruments_m)},
          {"min_clearance_tissue_m", f(r.min_clearance_tissue_m)},
          {"goal_error_m", f(r.goal_error_m)},
          {"nominal_path_m", f(r.nominal_path_m)},
          {"reference_path_ratio", f(r.reference_path_ratio)},
          {"executed_path_ratio", f(r.executed_path_ratio)},
          {"reference_peak", {{"speed_mps", f(r.reference_peak_speed_mps)},
                              {"acceleration_mps2", f(r.reference_peak_acceleration_mps2)},
                              {"jerk_mps3", f(r.reference_peak_jerk_mps3)}}},
          {"executed_peak", {{"speed_mps", f(r.executed_peak_speed_mps)},
                             {"acceleration_mps2", f(r.executed_peak_acceleration_mps2)},
                             {"jerk_mps3", f(r.executed_peak_jerk_mps3)}}},
          {"contact_peak_speed_mps", f(r.contact_peak_speed_mps)},
          {"chatter_per_s", f(r.chatter_per_s)},
          {"time_in_state_s", r.time_in_state_s},
          {"wall_s", f(r.wall_s)}};
}

std::vector<SceneRow> RunClosedLoopBench(const ClosedLoopBenchOptions& o,
                                         const std::function<void(const SceneRow&, int, int)>& done) {
  std::vector<fs::path> scenes;
  if (!fs::is_directory(o.scenes)) throw ConfigError(o.scenes.string() + ": not a folder of scenarios");
  for (const auto& e : fs::directory_iterator(o.scenes)) {
    const std::string ext = e.path().extension().string();
    if (e.is_regular_file() && (ext == ".yaml" || ext == ".yml")) scenes.push_back(e.path());
  }
  std::sort(scenes.begin(), scenes.end());
  if (scenes.empty()) throw ConfigError(o.scenes.string() + ": holds no scenario (.yaml)");
  const int total = static_cast<int>(scenes.size());
  std::vector<SceneRow> rows(scenes.size());
  struct Running {
    std::size_t index;
    std::chrono::steady_clock::time_point start;
  };
  std::map<pid_t, Running> running;
  std::size_t next = 0;
  int finished = 0;
  const auto scene_dir = [&](std::size_t i) { return o.out / "scenes" / scenes[i].stem(); };
  const auto launch = [&](std::size_t i) {
    const fs::path dir = scene_dir(i);
    fs::create_directories(dir);
    std::vector<std::string> args = {o.executable.string(), "demo", scenes[i].string(), "--out", (dir / "run").string()};
    if (o.max_duration_s > 0.0) {
      args.push_back("--max-duration");
      args.push_back(Text(o.max_duration_s, 10));
    }
    std::vector<char*> argv;
    for (std::string& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, STDOUT_FILENO, (dir / "stdout.txt").c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawn_file_actions_addopen(&fa, STDERR_FILENO, (dir / "stderr.txt").c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    pid_t pid = -1;
    const int err = posix_spawn(&pid, argv[0], &fa, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&fa);
    if (err != 0) throw Error(o.executable.string() + ": cannot start (" + std::to_string(err) + ")");
    running[pid] = {i, std::chrono::steady_clock::now()};
  };
  const int jobs = std::max(1, o.jobs);
  while (finished < total) {
    while (next < scenes.size() && static_cast<int>(running.size()) < jobs) launch(next++);
    int status = 0;
    const pid_t pid = waitpid(-1, &status, WNOHANG);
    if (pid <= 0) {
      const auto now = std::chrono::steady_clock::now();
      for (const auto& [p, r] : running) {
        if (std::chrono::duration<double>(now - r.start).count() > kSceneWallLimitS) kill(p, SIGKILL);
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
      continue;
    }
    const auto it = running.find(pid);
    if (it == running.end()) continue;
    const std::size_t i = it->second.index;
    running.erase(it);
    const int code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    rows[i] = ReadSceneRow(scenes[i].filename().string(), code, scene_dir(i) / "run" / "metrics.json");
    ++finished;
    if (done) done(rows[i], finished, total);
  }
  return rows;
}

json WriteClosedLoopReport(const fs::path& out, const std::vector<SceneRow>& rows) {
  const int n = static_cast<int>(rows.size());
  int depart = 0, safety = 0, time_limit = 0, collisions = 0, instrument_collisions = 0, tissue_collisions = 0, errors = 0;
  std::vector<double> inst, tissue, exec_ratio, ref_ratio, ref_acc, exec_acc, ref_jerk, exec_jerk, contact, chatter, ref_speed;
  for (const SceneRow& r : rows) {
    depart += r.completed;
    safety += r.final_state == "Z-emergency" || r.final_state == "No-solution";
    time_limit += r.at_time_limit && r.exit_code >= 0 && r.final_state.front() != '(';
    errors += r.final_state.front() == '(';
    collisions += r.collided();
    instrument_collisions += r.min_clearance_instruments_m < 0.0;
    tissue_collisions += r.min_clearance_tissue_m < 0.0;
    inst.push_back(r.min_clearance_instruments_m);
    tissue.push_back(r.min_clearance_tissue_m);
    exec_ratio.push_back(r.executed_path_ratio);
    ref_ratio.push_back(r.reference_path_ratio);
    ref_acc.push_back(r.reference_peak_acceleration_mps2);
    exec_acc.push_back(r.executed_peak_acceleration_mps2);
    ref_jerk.push_back(r.reference_peak_jerk_mps3);
    exec_jerk.push_back(r.executed_peak_jerk_mps3);
    contact.push_back(r.contact_peak_speed_mps);
    chatter.push_back(r.chatter_per_s);
    ref_speed.push_back(r.reference_peak_speed_mps);
  }
  const auto dist = [](const std::vector<double>& v) {
    const auto f = FiniteOrNull;
    return json{{"min", f(Quantile(v, 0.0))}, {"p10", f(Quantile(v, 0.1))}, {"median", f(Quantile(v, 0.5))},
                {"p90", f(Quantile(v, 0.9))}, {"max", f(Quantile(v, 1.0))}};
  };
  json summary = {{"scenes", n},
                  {"depart", depart},
                  {"depart_fraction", n > 0 ? static_cast<double>(depart) / n : 0.0},
                  {"safety_state", safety},
                  {"at_time_limit", time_limit},
                  {"no_result", errors},
                  {"collisions", collisions},
                  {"instrument_collisions", instrument_collisions},
                  {"tissue_collisions_outside_contact", tissue_collisions},
                  {"min_clearance_instruments_m", dist(inst)},
                  {"min_clearance_tissue_m", dist(tissue)},
                  {"executed_path_ratio", dist(exec_ratio)},
                  {"reference_path_ratio", dist(ref_ratio)},
                  {"reference_peak_speed_mps", dist(ref_speed)},
                  {"reference_peak_acceleration_mps2", dist(ref_acc)},
                  {"executed_peak_acceleration_mps2", dist(exec_acc)},
                  {"reference_peak_jerk_mps3", dist(ref_jerk)},
                  {"executed_peak_jerk_mps3", dist(exec_jerk)},
                  {"contact_peak_speed_mps", dist(contact)},
                  {"chatter_per_s", dist(chatter)}};

  std::ostringstream csv;
  csv << "scene,name,exit_code,final_state,completed,at_time_limit,collided,min_clearance_instruments_m,"
         "min_clearance_tissue_m,goal_error_m,nominal_path_m,reference_path_ratio,executed_path_ratio,"
         "reference_peak_speed_mps,reference_peak_acceleration_mps2,reference_peak_jerk_mps3,executed_peak_speed_mps,"
         "executed_peak_acceleration_mps2,executed_peak_jerk_mps3,contact_peak_speed_mps,chatter_per_s,"
         "appro_s,push_s,hold_s,release_s,depart_s,wall_s,reason\n";
  const auto phase = [](const SceneRow& r, const char* s) {
    return r.time_in_state_s.contains(s) ? Text(r.time_in_state_s[s].get<double>()) : std::string();
  };
  for (const SceneRow& r : rows) {
    std::string reason = r.reason;
    std::replace(reason.begin(), reason.end(), '"', '\'');
    csv << r.scene << "," << r.name << "," << r.exit_code << "," << r.final_state << "," << r.completed << ","
        << r.at_time_limit << "," << r.collided() << "," << Text(r.min_clearance_instruments_m) << ","
        << Text(r.min_clearance_tissue_m) << "," << Text(r.goal_error_m) << "," << Text(r.nominal_path_m) << ","
        << Text(r.reference_path_ratio) << "," << Text(r.executed_path_ratio) << "," << Text(r.reference_peak_speed_mps)
        << "," << Text(r.reference_peak_acceleration_mps2) << "," << Text(r.reference_peak_jerk_mps3) << ","
        << Text(r.executed_peak_speed_mps) << "," << Text(r.executed_peak_acceleration_mps2) << ","
        << Text(r.executed_peak_jerk_mps3) << "," << Text(r.contact_peak_speed_mps) << "," << Text(r.chatter_per_s)
        << "," << phase(r, "Appro") << "," << phase(r, "Push") << "," << phase(r, "Hold") << "," << phase(r, "Release")
        << "," << phase(r, "Depart") << "," << Text(r.wall_s) << ",\"" << reason << "\"\n";
  }
  // The tables for people: three significant digits in each quantity's unit (FormatQuantity); the
  // CSV and summary.json keep full precision.
  using datasets::FormatQuantity;
  using Q = datasets::Quantity;
  std::ostringstream md;
  md << "# Closed-loop suite\n\n"
     << n << " scenes: " << depart << " Depart (" << Text(n > 0 ? 100.0 * depart / n : 0.0, 3) << " %), " << safety
     << " in a safety state, " << time_limit << " at the time limit, " << errors << " without a result; "
     << collisions << " with a true collision (" << instrument_collisions << " instrument, " << tissue_collisions
     << " tissue outside the contact phases).\n\n"
     << "| figure | min | p10 | median | p90 | max |\n|---|---|---|---|---|---|\n";
  const std::pair<const char*, Q> figure_rows[] = {
      {"min_clearance_instruments_m", Q::kLength},       {"min_clearance_tissue_m", Q::kLength},
      {"executed_path_ratio", Q::kRatio},                {"reference_path_ratio", Q::kRatio},
      {"reference_peak_speed_mps", Q::kSpeed},           {"reference_peak_acceleration_mps2", Q::kAcceleration},
      {"executed_peak_acceleration_mps2", Q::kAcceleration}, {"reference_peak_jerk_mps3", Q::kJerk},
      {"executed_peak_jerk_mps3", Q::kJerk},             {"contact_peak_speed_mps", Q::kSpeed},
      {"chatter_per_s", Q::kRate}};
  for (const auto& [key, quantity] : figure_rows) {
    md << "| " << key;
    for (const char* q : {"min", "p10", "median", "p90", "max"}) {
      const json& v = summary[key][q];
      md << " | " << FormatQuantity(v.is_number() ? v.get<double>() : NAN, quantity);
    }
    md << " |\n";
  }
  md << "\n| scene | final state | instr. gap | tissue gap | goal err | path × nominal (ref / exec) | "
        "peak acc ref / exec | contact speed | chatter | reason |\n"
        "|---|---|---|---|---|---|---|---|---|---|\n";
  for (const SceneRow& r : rows) {
    md << "| " << r.scene << " | " << r.final_state << " | " << FormatQuantity(r.min_clearance_instruments_m, Q::kLength)
       << " | " << FormatQuantity(r.min_clearance_tissue_m, Q::kLength) << " | " << FormatQuantity(r.goal_error_m, Q::kLength)
       << " | " << FormatQuantity(r.reference_path_ratio, Q::kRatio) << " / " << FormatQuantity(r.executed_path_ratio, Q::kRatio)
       << " | " << FormatQuantity(r.reference_peak_acceleration_mps2, Q::kAcceleration) << " / "
       << FormatQuantity(r.executed_peak_acceleration_mps2, Q::kAcceleration) << " | "
       << FormatQuantity(r.contact_peak_speed_mps, Q::kSpeed) << " | " << FormatQuantity(r.chatter_per_s, Q::kRate)
       << " | " << r.reason << " |\n";
  }
  // Distribution plots: each figure's values over the scenes, sorted (an empirical quantile curve).
  struct Figure {
    const char* id;  // the chart's
    const char* title;
    std::vector<double> values;
    double scale;
  };
  const std::vector<Figure> figures = {
      {"clearance_instruments", "least true gap to an instrument [mm], scenes sorted", inst, 1e3},
      {"clearance_tissue", "least true gap to tissue outside contact [mm], scenes sorted", tissue, 1e3},
      {"path_ratio", "executed path / nominal path, scenes sorted", exec_ratio, 1.0},
      {"peak_acceleration", "peak reference acceleration [m/s²], scenes sorted", ref_acc, 1.0},
      {"contact_speed", "peak reference speed in contact [m/s], scenes sorted", contact, 1.0},
      {"chatter", "reference direction reversals per second, scenes sorted", chatter, 1.0}};
  std::vector<std::pair<fs::path, std::function<void(const fs::path&)>>> files;
  std::vector<datasets::Chart> charts;
  for (const Figure& fig : figures) {
    std::vector<double> v;
    for (double x : fig.values) {
      if (std::isfinite(x)) v.push_back(fig.scale * x);
    }
    std::sort(v.begin(), v.end());
    datasets::ChartSeries s{"scenes", {}, "#1e5ac8", true, true, false, 1.0};
    for (std::size_t i = 0; i < v.size(); ++i) s.xy.emplace_back(static_cast<double>(i + 1), v[i]);
    if (s.xy.empty()) continue;
    charts.push_back({fig.id, fig.title, "scene (sorted)", "", {s}, {}, {}, false, 2000, {}, {}});
  }
  // For people: the formatted summary and tables (results.md), then the distributions; the full
  // precision is in summary.json and results.csv.
  std::string html = datasets::ChartPageHead("trocar closed-loop suite") + "<h1>Closed-loop suite</h1>\n<pre>" +
                     datasets::HtmlEscape(md.str()) + "</pre>\n";
  for (const auto& c : charts) html += datasets::ChartElement(c);
  html += "</body></html>\n";
  files.push_back({out / "report_data.js", datasets::TextFile(datasets::ChartDataScript(charts))});
  files.push_back({out / "results.csv", datasets::TextFile(csv.str())});
  files.push_back({out / "results.md", datasets::TextFile(md.str())});
  files.push_back({out / "summary.json", datasets::TextFile(summary.dump(2) + "\n")});
  files.push_back({out / "report.html", datasets::TextFile(html)});
  fs::create_directories(out);
  datasets::WriteAllOrNothing(files);
  return summary;
}

}  // namespace trocar::runtime
