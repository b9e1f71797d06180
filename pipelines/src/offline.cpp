#include "offline.hpp"
#include "sequences.hpp"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <deque>
#include <fstream>
#include <sstream>

#include "run_outputs.hpp"
#include "scenario_yaml.hpp"
#include "trocar/common/labels.hpp"
#include "trocar/common/segment.hpp"
#include "trocar/datasets/frame_io.hpp"
#include "trocar/datasets/image_io.hpp"
#include "trocar/datasets/sequence.hpp"

namespace trocar::cli {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using control::TaskState;

// Version of the folder layout below; a folder of another version is not resumed.
constexpr int kLayoutVersion = 1;

// Derived task (a sequence without a scenario): the assistant's port sits beside the endoscope's,
// 5 cm to the camera's right and 3 cm behind its tip (laparoscopic ports are placed 5–8 cm apart
// for triangulation, the endoscope's tip a few centimetres inside the wall); the tool starts 4 cm
// inside its port and departs to 5 cm.
const Vec3 kDerivedTrocarC(0.05, 0.0, -0.03);
constexpr double kStartInsideM = 0.04, kSafeInsideM = 0.05;
// The goal is the tissue seen at the image centre: the median point of the central 20 % × 20 %
// window, its normal that of the plane fitted to the window; at least this many valid points.
constexpr int kMinGoalPoints = 30;

std::string FrameName(long index) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%06ld", index);
  return buf;
}

json V(const Vec3& v) { return json::array({v.x(), v.y(), v.z()}); }
json PoseJson(const Pose3& T) {
  json a = json::array();
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) a.push_back(T.matrix()(r, c));
  }
  return a;
}

json ReadJson(const fs::path& p) {
  std::ifstream f(p);
  if (!f) throw InputError(p.string() + ": cannot read");
  std::stringstream ss;
  ss << f.rdbuf();
  try {
    return json::parse(ss.str());
  } catch (const json::exception& e) {
    throw InputError(p.string() + ": not valid JSON (" + e.what() + "); rerun with --restart");
  }
}

// Strict reads of trocar's own state files (their errors name the file and the key).
struct Reader {
  fs::path file;
  [[noreturn]] void Fail(const std::string& key, const std::string& what) const {
    throw InputError(file.string() + ": " + key + ": " + what + "; rerun with --restart");
  }
  const json& At(const json& j, const std::string& key) const {
    if (!j.is_object() || !j.contains(key)) Fail(key, "missing");
    return j.at(key);
  }
  double Num(const json& j, const std::string& key) const {
    const json& v = At(j, key);
    if (!v.is_number()) Fail(key, "expected a number");
    return v.get<double>();
  }
  std::string Str(const json& j, const std::string& key) const {
    const json& v = At(j, key);
    if (!v.is_string()) Fail(key, "expected a string");
    return v.get<std::string>();
  }
  bool Bool(const json& j, const std::string& key) const {
    const json& v = At(j, key);
    if (!v.is_boolean()) Fail(key, "expected true or false");
    return v.get<bool>();
  }
  std::uint64_t U64(const json& j, const std::string& key) const {
    const json& v = At(j, key);
    if (!v.is_number_unsigned()) Fail(key, "expected a non-negative integer");
    return v.get<std::uint64_t>();
  }
  Vec3 Vec(const json& j, const std::string& key) const { return VecOf(At(j, key), key); }
  Vec3 VecOf(const json& v, const std::string& key) const {
    if (!v.is_array() || v.size() != 3 || !v[0].is_number() || !v[1].is_number() || !v[2].is_number())
      Fail(key, "expected [x, y, z]");
    return {v[0].get<double>(), v[1].get<double>(), v[2].get<double>()};
  }
  Pose3 Pose(const json& j, const std::string& key) const {
    const json& v = At(j, key);
    if (!v.is_array() || v.size() != 16 || !std::all_of(v.begin(), v.end(), [](const json& x) { return x.is_number(); }))
      Fail(key, "expected 16 numbers");
    Pose3 T;
    for (int r = 0; r < 4; ++r) {
      for (int c = 0; c < 4; ++c) T.matrix()(r, c) = v[static_cast<std::size_t>(4 * r + c)].get<double>();
    }
    return T;
  }
};

json TaskJson(const OfflineTask& t) {
  const datasets::TaskSpec& k = t.task;
  return {{"name", t.name}, {"source", t.source}, {"T_W_C", PoseJson(t.T_W_C)}, {"trocar_W", V(t.trocar_W)},
          {"tip0_W", V(t.tip0_W)}, {"shaft_radius_m", t.shaft_radius_m}, {"commanded_label", t.commanded_label},
          {"goal_W", V(k.goal_W)}, {"goal_normal_W", V(k.goal_normal_W)}, {"push_depth_m", k.push_depth_m},
          {"hold_s", k.hold_s}, {"safe_W", V(k.safe_W)}, {"appro_s", k.appro_s}, {"push_s", k.push_s},
          {"release_s", k.release_s}, {"depart_s", k.depart_s}};
}

OfflineTask TaskFromJson(const json& j, const Reader& r) {
  OfflineTask t;
  t.name = r.Str(j, "name");
  t.source = r.Str(j, "source");
  t.T_W_C = r.Pose(j, "T_W_C");
  t.trocar_W = r.Vec(j, "trocar_W");
  t.tip0_W = r.Vec(j, "tip0_W");
  t.shaft_radius_m = r.Num(j, "shaft_radius_m");
  t.commanded_label = static_cast<int>(r.Num(j, "commanded_label"));
  t.task.goal_W = r.Vec(j, "goal_W");
  t.task.goal_normal_W = r.Vec(j, "goal_normal_W");
  t.task.push_depth_m = r.Num(j, "push_depth_m");
  t.task.hold_s = r.Num(j, "hold_s");
  t.task.safe_W = r.Vec(j, "safe_W");
  t.task.appro_s = r.Num(j, "appro_s");
  t.task.push_s = r.Num(j, "push_s");
  t.task.release_s = r.Num(j, "release_s");
  t.task.depart_s = r.Num(j, "depart_s");
  return t;
}

// What a rerun must share with the run it resumes.
json Fingerprint(const OfflineOptions& o) {
  auto abs = [](const fs::path& p) { return p.empty() ? std::string() : fs::absolute(p).lexically_normal().string(); };
  return {{"layout", kLayoutVersion}, {"sequence", abs(o.sequence)}, {"calibration", abs(o.calibration)},
          {"task_file", abs(o.task_file)}, {"arm", abs(o.arm_file)}, {"tool", abs(o.tool_file)},
          {"working_width", o.working_width}, {"latency_s", o.latency_s}, {"start_delay_s", o.start_delay_s},
          {"max_frames", o.max_frames}, {"overlay_every", o.overlay_every}};
}

// Reads the next frame (skipped ones are reported and passed over); false at the end.
bool NextFrame(datasets::StereoSequence* seq, long max_frames, OfflineResult* res, datasets::StereoFrame* f) {
  while (max_frames < 0 || res->frames_read < max_frames) {
    std::string problem;
    const datasets::ReadResult r = seq->Next(f, &problem);
    if (r == datasets::ReadResult::kEnd) return false;
    if (r == datasets::ReadResult::kSkipped) {
      ++res->frames_skipped;
      res->problems.push_back(problem);
      continue;
    }
    ++res->frames_read;
    return true;
  }
  return false;
}

OfflineTask DeriveTask(const fs::path& sequence, int working_width, const StereoCalibration& calib,
                       const datasets::StereoFrame& f0) {
  perception::StereoDepthParams dp;
  dp.rectifier.working_width_px = working_width;
  perception::StereoDepth depth(calib, dp);
  const perception::DepthFrame d = depth.Process(f0.left, f0.right);
  std::vector<Vec3> pts;
  const cv::Mat& P = d.points_C;
  for (int r = P.rows * 2 / 5; r < P.rows * 3 / 5; ++r) {
    for (int c = P.cols * 2 / 5; c < P.cols * 3 / 5; ++c) {
      const cv::Vec3f q = P.at<cv::Vec3f>(r, c);
      if (std::isfinite(q[0]) && std::isfinite(q[2])) pts.emplace_back(q[0], q[1], q[2]);
    }
  }
  if (static_cast<int>(pts.size()) < kMinGoalPoints) {
    throw InputError(f0.source + ": " + std::to_string(pts.size()) +
                     " depth points in the central 20 % of the first frame, too few to place the default goal; "
                     "give the task with --task");
  }
  Vec3 goal;
  for (int a = 0; a < 3; ++a) {
    std::vector<double> v;
    for (const Vec3& p : pts) v.push_back(p[a]);
    std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
    goal[a] = v[v.size() / 2];
  }
  Vec3 mean = Vec3::Zero();
  for (const Vec3& p : pts) mean += p;
  mean /= static_cast<double>(pts.size());
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (const Vec3& p : pts) cov += (p - mean) * (p - mean).transpose();
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
  Vec3 n = eig.eigenvectors().col(0);
  if (n.dot(-goal) < 0.0) n = -n;  // outward: towards the camera
  OfflineTask t;
  t.name = "derived task on " + sequence.filename().string();
  t.source = "derived from frame " + std::to_string(f0.index) + " (docs/control.md)";
  t.T_W_C = Pose3::Identity();  // W is the left camera's frame
  t.trocar_W = kDerivedTrocarC;
  const Vec3 u = (goal - t.trocar_W).normalized();
  t.tip0_W = t.trocar_W + kStartInsideM * u;
  t.task.goal_W = goal;
  t.task.goal_normal_W = n.normalized();
  t.task.safe_W = t.trocar_W + kSafeInsideM * u;
  return t;
}

OfflineTask ScenarioTask(const datasets::Scenario& sc, const std::string& source, const datasets::StereoFrame& f0) {
  const std::size_t ci = CommandedIndex(sc, source);
  const datasets::InstrumentSpec& tool = sc.instruments[ci];
  OfflineTask t;
  t.name = sc.name;
  t.source = source;
  t.T_W_C = datasets::EndoscopePose(sc.endoscope);
  t.trocar_W = tool.trocar_W;
  t.shaft_radius_m = tool.shaft_radius_m;
  t.task = sc.task;
  t.commanded_label = kLabelFirstInstrument + static_cast<int>(ci);
  // The planned tool starts where the recorded one was in the first frame (else 4 cm inside).
  t.tip0_W = t.trocar_W + kStartInsideM * (sc.task.goal_W - t.trocar_W).normalized();
  for (const datasets::InstrumentPose& p : f0.instruments) {
    if (p.label == t.commanded_label) t.tip0_W = t.T_W_C * p.tip_C;
  }
  return t;
}


// ---- The front end's checkpoint: state/checkpoint.json (the commit point) and state/map_N.ot.

json TrackJson(const mapping::InstrumentTrack& t) {
  return {{"id", t.id}, {"rcm_W", V(t.rcm_W)}, {"tip_W", V(t.tip_W)}, {"radius_m", t.radius_m},
          {"tip_velocity_W", V(t.tip_velocity_W)}, {"stamp_s", t.stamp_s}};
}
mapping::InstrumentTrack TrackFromJson(const json& j, const Reader& r) {
  mapping::InstrumentTrack t;
  t.id = static_cast<int>(r.Num(j, "id"));
  t.rcm_W = r.Vec(j, "rcm_W");
  t.tip_W = r.Vec(j, "tip_W");
  t.radius_m = r.Num(j, "radius_m");
  t.tip_velocity_W = r.Vec(j, "tip_velocity_W");
  t.stamp_s = r.Num(j, "stamp_s");
  return t;
}

void WriteText(const fs::path& p, const std::string& text) {
  datasets::WriteAllOrNothing({{p, [&](const fs::path& tmp) {
                                  std::ofstream f(tmp, std::ios::binary);
                                  f << text;
                                  if (!f) throw Error(tmp.string() + ": cannot write");
                                }}});
}

void WriteCheckpoint(const fs::path& state_dir, long frame, const control::WorldModelState& s) {
  const std::string map_name = "map_" + FrameName(frame) + ".ot";
  WriteText(state_dir / map_name, s.map_ot);
  json corr = json::array();
  for (const auto& c : s.depth.corrections) corr.push_back({c.shift_px, c.slope_x, c.slope_y});
  json rcm = json::array();
  for (const auto& t : s.rcm_tracks) {
    json pts = json::array(), dirs = json::array();
    for (const Vec3& p : t.points) pts.push_back(V(p));
    for (const Vec3& d : t.dirs) dirs.push_back(V(d));
    rcm.push_back({{"id", t.id}, {"missed", t.missed}, {"points", pts}, {"dirs", dirs},
                   {"rcm", {{"valid", t.rcm.valid}, {"point", V(t.rcm.point)}, {"rms_distance_m", t.rcm.rms_distance_m},
                            {"min_eigenvalue", t.rcm.min_eigenvalue}, {"lines", t.rcm.lines}}}});
  }
  json tracks = json::array();
  for (const auto& t : s.tracks) tracks.push_back(TrackJson(t));
  const json ck = {{"last_frame", frame}, {"map", map_name}, {"depth_frames", s.depth.frames},
                   {"corrections", corr}, {"rcm_next_id", s.rcm_next_id}, {"rcm_tracks", rcm},
                   {"tracks", tracks}, {"version", s.version}};
  WriteText(state_dir / "checkpoint.json", ck.dump() + "\n");
  for (const auto& e : fs::directory_iterator(state_dir)) {  // older maps
    const std::string n = e.path().filename().string();
    if (n.rfind("map_", 0) == 0 && n != map_name) fs::remove(e.path());
  }
}

struct Checkpoint {
  long last_frame = -1;
  json j;
};

Checkpoint ReadCheckpoint(const fs::path& state_dir) {
  Checkpoint ck;
  const fs::path p = state_dir / "checkpoint.json";
  if (!fs::exists(p)) return ck;
  ck.j = ReadJson(p);
  ck.last_frame = static_cast<long>(Reader{p}.Num(ck.j, "last_frame"));
  return ck;
}

control::WorldModelState StateFromCheckpoint(const fs::path& state_dir, const json& j) {
  const Reader r{state_dir / "checkpoint.json"};
  control::WorldModelState s;
  const fs::path map = state_dir / r.Str(j, "map");
  std::ifstream f(map, std::ios::binary);
  if (!f) throw InputError(map.string() + ": missing (named by " + r.file.string() + "); rerun with --restart");
  std::stringstream ss;
  ss << f.rdbuf();
  s.map_ot = ss.str();
  s.depth.frames = static_cast<long>(r.Num(j, "depth_frames"));
  for (const json& c : r.At(j, "corrections")) {
    const Vec3 v = r.VecOf(c, "corrections");  // [shift, slope_x, slope_y]
    s.depth.corrections.push_back({v[0], v[1], v[2]});
  }
  s.rcm_next_id = static_cast<int>(r.Num(j, "rcm_next_id"));
  for (const json& t : r.At(j, "rcm_tracks")) {
    perception::RcmTracker::Track tr;
    tr.id = static_cast<int>(r.Num(t, "id"));
    tr.missed = static_cast<int>(r.Num(t, "missed"));
    for (const json& p : r.At(t, "points")) tr.points.push_back(r.VecOf(p, "rcm_tracks[].points"));
    for (const json& d : r.At(t, "dirs")) tr.dirs.push_back(r.VecOf(d, "rcm_tracks[].dirs"));
    const json& e = r.At(t, "rcm");
    tr.rcm.valid = r.Bool(e, "valid");
    tr.rcm.point = r.Vec(e, "point");
    tr.rcm.rms_distance_m = r.Num(e, "rms_distance_m");
    tr.rcm.min_eigenvalue = r.Num(e, "min_eigenvalue");
    tr.rcm.lines = static_cast<int>(r.Num(e, "lines"));
    s.rcm_tracks.push_back(std::move(tr));
  }
  for (const json& t : r.At(j, "tracks")) s.tracks.push_back(TrackFromJson(t, r));
  s.version = r.U64(j, "version");
  return s;
}

// ---- Ground truth of a frame, for the clearances and the accuracy.

struct Truth {
  bool tissue = false, instruments = false;
  std::vector<Vec3> tissue_W;           // tissue surface points (every 4th pixel)
  std::vector<Capsule> others_W;        // instruments other than the commanded one
  std::vector<Vec3> other_tips_W;
};

Truth TruthOf(const datasets::StereoFrame& f, const StereoCalibration& calib, const OfflineTask& task) {
  Truth t;
  if (!f.depth_m.empty()) {
    t.tissue = true;
    const CameraIntrinsics& K = calib.left;
    const double sx = static_cast<double>(calib.width > 0 ? calib.width : f.depth_m.cols) / f.depth_m.cols;
    const double fx = K.K(0, 0), fy = K.K(1, 1), cx = K.K(0, 2), cy = K.K(1, 2);
    for (int r = 0; r < f.depth_m.rows; r += 4) {
      const auto* z = f.depth_m.ptr<float>(r);
      const auto* l = f.labels.empty() ? nullptr : f.labels.ptr<std::uint16_t>(r);
      for (int c = 0; c < f.depth_m.cols; c += 4) {
        if (!std::isfinite(z[c]) || (l != nullptr && l[c] < kLabelTissue)) continue;
        const double u = (c + 0.5) * sx - 0.5, v = (r + 0.5) * sx - 0.5;
        t.tissue_W.push_back(task.T_W_C * Vec3((u - cx) / fx * z[c], (v - cy) / fy * z[c], z[c]));
      }
    }
  }
  if (!f.instruments.empty()) {
    t.instruments = true;
    for (const datasets::InstrumentPose& p : f.instruments) {
      const Vec3 rcm = task.T_W_C * p.rcm_C;
      if (p.label == task.commanded_label || (rcm - task.trocar_W).norm() < 0.01) continue;
      t.others_W.push_back({{rcm, task.T_W_C * p.tip_C}, p.radius_m});
      t.other_tips_W.push_back(task.T_W_C * p.tip_C);
    }
  }
  return t;
}

// Depth and segmentation of a processed frame against its ground truth (working resolution).
json Accuracy(const datasets::StereoFrame& f, const perception::DepthFrame& d, const cv::Mat& labels) {
  json a = json::object();
  if (!f.depth_m.empty()) {
    cv::Mat gt;
    cv::resize(f.depth_m, gt, d.depth_m.size(), 0, 0, cv::INTER_NEAREST);
    std::vector<double> err;
    long gt_valid = 0;
    for (int r = 0; r < gt.rows; ++r) {
      for (int c = 0; c < gt.cols; ++c) {
        const float g = gt.at<float>(r, c), e = d.depth_m.at<float>(r, c);
        if (!std::isfinite(g)) continue;
        ++gt_valid;
        if (std::isfinite(e)) err.push_back(std::abs(double(e) - g));
      }
    }
    std::sort(err.begin(), err.end());
    const auto q = [&](double p) { return err.empty() ? NAN : err[static_cast<std::size_t>(p * (err.size() - 1) + 0.5)]; };
    a["depth_abs_error_m"] = {{"p50", q(0.5)}, {"p90", q(0.9)}};
    a["depth_coverage"] = gt_valid > 0 ? double(err.size()) / double(gt_valid) : 0.0;
  }
  if (!f.labels.empty()) {
    cv::Mat gt;
    cv::resize(f.labels, gt, labels.size(), 0, 0, cv::INTER_NEAREST);
    const cv::Mat gi = (gt >= kLabelFirstInstrument) & (gt < kLabelTissue);
    const cv::Mat ei = (labels >= kLabelFirstInstrument) & (labels < kLabelTissue);
    const int inter = cv::countNonZero(gi & ei), uni = cv::countNonZero(gi | ei);
    a["instrument_iou"] = uni > 0 ? json(double(inter) / uni) : json(nullptr);
  }
  return a;
}

double Finite(const json& j) { return j.is_number() ? j.get<double>() : NAN; }

}  // namespace

control::WorldModelParams SequenceFrontEndParams(int working_width, const OfflineTask& t, bool single_frame) {
  control::WorldModelParams wp;
  wp.depth.rectifier.working_width_px = working_width;
  wp.scene.view_origin_W = t.trocar_W;
  // Two hits make a voxel occupied (single stereo outliers are not obstacles); a sequence of one
  // frame (a SCARED keyframe) has no second view to confirm anything, so there one hit does.
  wp.map.occupancy_threshold = single_frame ? 0.5 : 0.75;
  wp.commanded_trocar_W = t.trocar_W;  // a recorded commanded instrument is not an obstacle of its replan
  return wp;
}

OfflineTask TaskForSequence(const fs::path& task_file, const fs::path& sequence, int working_width,
                            const StereoCalibration& calib, const datasets::StereoFrame& f0) {
  fs::path file = task_file;
  if (file.empty() && !sequence.empty() && fs::is_regular_file(sequence / "scenario.yaml")) file = sequence / "scenario.yaml";
  if (file.empty()) return DeriveTask(sequence, working_width, calib, f0);
  return ScenarioTask(LoadScenario(file), file.string(), f0);
}

OfflineResult RunOffline(const OfflineOptions& o, const std::function<void(long, std::optional<long>)>& progress) {
  const auto wall0 = std::chrono::steady_clock::now();
  if (o.working_width <= 0 || o.overlay_every < 0 || o.checkpoint_every <= 0) {
    throw InputError("offline: --working-width and --checkpoint-every must be > 0, --overlay-every >= 0");
  }
  datasets::OpenOptions oo;
  oo.calibration = o.calibration;
  std::unique_ptr<datasets::StereoSequence> seq = OpenAnySequence(o.sequence, oo, {o.left_topic, o.right_topic});
  const StereoCalibration& calib = seq->calibration();
  const fs::path out = o.out, frames_dir = out / "frames", state_dir = out / "state", run_file = out / "run.json";
  if (o.restart) {
    fs::remove_all(frames_dir);
    fs::remove_all(state_dir);
    fs::remove(run_file);
  }
  OfflineResult res;
  // The first frames: the task may need the first; the second gives the frame period.
  std::deque<datasets::StereoFrame> pending;
  for (int i = 0; i < 2; ++i) {
    datasets::StereoFrame f;
    if (NextFrame(seq.get(), o.max_frames, &res, &f)) pending.push_back(std::move(f));
  }
  if (pending.empty()) throw InputError(o.sequence.string() + ": no readable frame");
  const json fp = Fingerprint(o);
  if (fs::exists(run_file)) {
    const json run = ReadJson(run_file);
    const Reader r{run_file};
    const json& was = r.At(run, "options");
    for (const auto& [key, value] : fp.items()) {
      if (!was.contains(key) || was[key] != value) {
        throw InputError(run_file.string() + ": this folder holds a run with " + key + " = " +
                         (was.contains(key) ? was[key].dump() : std::string("(none)")) + ", not " + value.dump() +
                         ": rerun with --restart to start it over, or choose another --out");
      }
    }
    res.task = TaskFromJson(r.At(run, "task"), r);
  } else {
    res.task = TaskForSequence(o.task_file, o.sequence, o.working_width, calib, pending.front());
  }
  const OfflineTask& task = res.task;
  const std::optional<long> total = seq->size() ? std::optional<long>(o.max_frames >= 0 ? std::min(*seq->size(), o.max_frames) : *seq->size())
                                                : std::nullopt;
  const control::WorldModelParams wp = SequenceFrontEndParams(o.working_width, task, total && *total == 1);
  control::WorldModel world(calib, task.T_W_C, wp);
  control::WorldMailbox mailbox;
  const std::unique_ptr<control::SimulatedRcmArm> psm =
      MakeSimulatedPsm(o.arm_file, o.tool_file, task.trocar_W, task.task.goal_W, task.tip0_W, o.latency_s,
                       "offline task '" + task.name + "' (" + task.source + ")");
  control::SimulatedRcmArm& arm = *psm;
  const control::TaskControllerParams tp = TaskParamsFor(task.task, task.shaft_radius_m, wp.map.resolution_m);
  control::TaskController controller(tp, &arm, &mailbox);
  // Inputs are all read and valid: only now is anything written.
  if (!fs::exists(run_file)) {
    fs::create_directories(out);
    WriteText(run_file, json{{"options", fp}, {"task", TaskJson(res.task)}}.dump(2) + "\n");
  }
  fs::create_directories(frames_dir);
  fs::create_directories(state_dir);
  const Checkpoint ck = ReadCheckpoint(state_dir);
  // Frame folders past the checkpoint were written by a run that stopped before checkpointing
  // them: they are redone.
  for (const auto& e : fs::directory_iterator(frames_dir)) {
    const std::string n = e.path().filename().string();
    const bool numbered = e.is_directory() && !n.empty() && std::all_of(n.begin(), n.end(), ::isdigit);
    if ((numbered && std::stol(n) > ck.last_frame) || n.ends_with(".partial")) {
      fs::remove_all(e.path());
    }
  }

  mapping::DepthMapSpec map_spec = tp.map;  // the controller's map of the commanded tool's RCM
  map_spec.rcm_W = task.trocar_W;
  map_spec.axis_W = (task.task.goal_W - task.trocar_W).normalized();
  map_spec.r_tool_m = task.shaft_radius_m;

  ClosedLoopResult& loop = res.loop;
  loop.goal_W = task.task.goal_W;
  loop.approach_W = controller.approach_W();
  loop.push_W = controller.push_W();
  loop.safe_W = task.task.safe_W;
  const double t0 = pending.front().stamp_s;
  const double period = pending.size() > 1 && pending[1].stamp_s > t0 ? pending[1].stamp_s - t0 : 0.05;
  const datasets::TaskSpec& ts = task.task;
  double duration = o.start_delay_s + ts.appro_s + ts.push_s + ts.hold_s + ts.release_s + ts.depart_s + 15.0;
  if (total) duration = std::max(duration, static_cast<double>(*total) * period);

  bool ended = false, imported = false;
  std::shared_ptr<const control::WorldSnapshot> last;
  mapping::RaycastScene loader(wp.scene);  // scenes of resumed frames, from their .bt snapshots
  Truth truth;
  std::vector<json> accuracy;
  long since_checkpoint = 0, last_processed = -1;

  auto process = [&](const datasets::StereoFrame& f, double t, FrameRecord* rec) {
    const fs::path dir = frames_dir / FrameName(f.index);
    const double stamp = f.stamp_s - t0;
    if (f.index <= ck.last_frame) {  // finished by an earlier run: load it
      if (!fs::is_directory(dir)) {
        throw InputError(dir.string() + ": missing, but " + (state_dir / "checkpoint.json").string() +
                         " says it is done; rerun with --restart");
      }
      const json fj = ReadJson(dir / "frame.json");
      const Reader r{dir / "frame.json"};
      std::ifstream bt(dir / "tissue_map.bt", std::ios::binary);
      const mapping::TissueMap m = mapping::TissueMap::ReadBinary(bt);
      auto w = std::make_shared<control::WorldSnapshot>();
      std::vector<Capsule> caps;
      for (const json& tj : r.At(fj, "tracks")) {
        w->instruments.push_back(TrackFromJson(tj, r));
        caps.push_back(w->instruments.back().capsule());
      }
      loader.SetVoxels(m.OccupiedVoxels());
      loader.SetCapsules(caps);
      loader.Commit();
      w->scene = loader.Snapshot();
      w->stamp_s = stamp;
      w->version = r.U64(fj, "version");
      mailbox.Publish(w);
      const json& tm = r.At(fj, "timings_ms");
      rec->perception.timings = {r.Num(tm, "depth"), r.Num(tm, "segment"), r.Num(tm, "integrate"), r.Num(tm, "scene"),
                                 r.Num(tm, "total")};
      rec->perception.tissue_points = static_cast<std::size_t>(r.Num(fj, "tissue_points"));
      rec->perception.voxels_flipped = static_cast<std::size_t>(r.Num(fj, "voxels_flipped"));
      rec->perception.chunks_rebuilt = static_cast<std::size_t>(r.Num(fj, "chunks_rebuilt"));
      rec->perception.instruments_detected = static_cast<int>(r.Num(fj, "instruments_detected"));
      accuracy.push_back(r.At(fj, "accuracy"));
      if (fs::exists(dir / "overlay.png")) loop.kept_frames.emplace_back(t, cv::imread((dir / "overlay.png").string()));
      ++res.frames_resumed;
      last = w;
      return;
    }
    if (!imported && ck.last_frame >= 0) world.ImportState(StateFromCheckpoint(state_dir, ck.j));
    imported = true;
    const Capsule rod{{task.trocar_W, rec->tip_W}, task.shaft_radius_m};
    // The recorded commanded instrument, where the recording has its pose (its arm's kinematics;
    // a rendered recording's ground truth stands for them), is kept out of the map: it is the
    // tool being replanned, not tissue in the replan's way.
    std::vector<Capsule> known;
    for (const datasets::InstrumentPose& p : f.instruments) {
      if (p.label == task.commanded_label) known.push_back({{task.T_W_C * p.rcm_C, task.T_W_C * p.tip_C}, p.radius_m});
    }
    rec->perception = world.Process(f.left, f.right, stamp, rod, &mailbox, known);
    last = mailbox.Latest();
    const json acc = Accuracy(f, world.last_depth(), world.last_segmentation().labels);
    accuracy.push_back(acc);
    const mapping::DepthMap dm = last->scene->ComputeDepthMap(map_spec);
    cv::Mat overlay;
    if (o.overlay_every > 0 && f.index % o.overlay_every == 0) {
      overlay = OverlayFrame(f.left, world.last_segmentation().labels, rec->state, t);
      loop.kept_frames.emplace_back(t, overlay);
    }
    // The frame's folder, written whole under a temporary name and renamed.
    const fs::path tmp = frames_dir / (FrameName(f.index) + ".partial");
    fs::remove_all(tmp);
    fs::create_directories(tmp);
    const control::WorldModelTimings& tm = rec->perception.timings;
    json tracks = json::array();
    for (const auto& tr : last->instruments) tracks.push_back(TrackJson(tr));
    const json fj = {{"index", f.index}, {"stamp_s", f.stamp_s}, {"source", f.source}, {"version", last->version},
                     {"timings_ms", {{"depth", tm.depth_ms}, {"segment", tm.segment_ms}, {"integrate", tm.integrate_ms},
                                     {"scene", tm.scene_ms}, {"total", tm.total_ms}}},
                     {"tissue_points", rec->perception.tissue_points}, {"voxels_flipped", rec->perception.voxels_flipped},
                     {"chunks_rebuilt", rec->perception.chunks_rebuilt},
                     {"instruments_detected", rec->perception.instruments_detected},
                     {"commanded_detected", rec->perception.commanded_detected}, {"tracks", tracks},
                     {"accuracy", acc}};
    const cv::Mat& z = world.last_depth().depth_m;
    datasets::WriteFloatTiff(tmp / "depth.tiff", z.rows, z.cols, std::span<const float>(z.ptr<float>(0), z.total()));
    datasets::WriteImage(tmp / "labels.png", world.last_segmentation().labels);
    {
      std::ofstream bt(tmp / "tissue_map.bt", std::ios::binary);
      world.tissue_map().WriteBinary(bt);
      if (!bt) throw Error((tmp / "tissue_map.bt").string() + ": cannot write");
    }
    datasets::WriteFloatTiff(tmp / "rcm_depth_map.tiff", dm.rows(), dm.cols(), dm.data());
    datasets::WriteColourPng(tmp / "rcm_depth_map.png", dm.rows(), dm.cols(), dm.data(), 0.0f,
                             static_cast<float>(map_spec.r_max_m));
    if (!overlay.empty()) datasets::WriteImage(tmp / "overlay.png", overlay);
    {
      std::ofstream jf(tmp / "frame.json");
      jf << fj.dump(2) << "\n";
      if (!jf) throw Error((tmp / "frame.json").string() + ": cannot write");
    }
    fs::remove_all(dir);
    fs::rename(tmp, dir);
    ++res.frames_processed;
    last_processed = f.index;
    if (++since_checkpoint >= o.checkpoint_every) {
      WriteCheckpoint(state_dir, f.index, world.ExportState());
      since_checkpoint = 0;
    }
  };

  control::Scheduler sched;
  sched.AddLoop("perception", period, [&](double t) {
    control::CartesianState m;
    arm.measured_cp(t, &m);
    bool any = false;
    while (!pending.empty() && pending.front().stamp_s - t0 <= t + 1e-9) {
      const datasets::StereoFrame f = std::move(pending.front());
      pending.pop_front();
      if (!ended) {
        datasets::StereoFrame next;
        if (NextFrame(seq.get(), o.max_frames, &res, &next)) pending.push_back(std::move(next));
        else ended = true;
      }
      truth = TruthOf(f, calib, task);
      FrameRecord rec;
      rec.t_s = t;
      rec.state = controller.state();
      rec.tip_W = m.T_W_tip.translation();
      process(f, t, &rec);
      loop.frames.push_back(std::move(rec));
      any = true;
      if (progress) progress(res.frames_read, total);
    }
    if (!any) {
      if (!pending.empty() || !last) return;
      // After the last frame the scene is held as it was last seen (a recording ends; the task
      // goes on against its last view), republished so that the planners' maps stay fresh.
      auto w = std::make_shared<control::WorldSnapshot>(*last);
      w->stamp_s = t;
      w->version = last->version + 1;
      last = w;
      mailbox.Publish(w);
      FrameRecord rec;
      rec.t_s = t;
      rec.state = controller.state();
      rec.tip_W = m.T_W_tip.translation();
      rec.perceived = false;
      loop.frames.push_back(std::move(rec));
    }
    // Clearances of the commanded tool (outside its cannula) to the truth where the sequence has
    // it, else to what was perceived.
    FrameRecord& rec = loop.frames.back();
    const std::optional<Capsule> rod = ClipFromRcm({{task.trocar_W, rec.tip_W}, task.shaft_radius_m}, task.trocar_W, kCannulaM);
    if (rod) {
      if (truth.tissue) {
        double best = INFINITY;
        for (const Vec3& p : truth.tissue_W) best = std::min(best, (ClosestPointOnSegment(rod->axis, p) - p).norm());
        rec.clearance_tissue_m = best - rod->radius_m;
      } else if (const auto d = last->scene->DistanceToTissue(*rod, 0.25)) {
        rec.clearance_tissue_m = d->distance_m;
      }
      if (truth.instruments) {
        for (const Capsule& c : truth.others_W) rec.clearance_instruments_m = std::min(rec.clearance_instruments_m, Distance(*rod, c).distance_m);
        rec.other_tips_W = truth.other_tips_W;
      } else {
        for (const auto& tr : last->instruments) {
          rec.clearance_instruments_m = std::min(rec.clearance_instruments_m, Distance(*rod, tr.capsule()).distance_m);
          rec.other_tips_W.push_back(tr.tip_W);
        }
      }
    }
  }, {.source_driven = true});  // every recorded frame is processed: it never loses one
  AddPlannerLoops(&sched, &controller, o.start_delay_s, false);
  sched.Run(control::ClockMode::kSimulated, duration, [&] { return controller.finished(); });
  // The frames processed since the last checkpoint (checkpoint_every > 1) are checkpointed too.
  if (since_checkpoint > 0) WriteCheckpoint(state_dir, last_processed, world.ExportState());
  // A rerun that found every frame done has the final map in the checkpoint.
  if (!imported && ck.last_frame >= 0) world.ImportState(StateFromCheckpoint(state_dir, ck.j));
  CollectRunResult(sched, controller, world, wall0, &loop);
  res.clearance_reference = truth.tissue ? "ground truth" : "perceived map and tracks";
  // Accuracy over the frames that have ground truth.
  std::vector<double> p50, iou, cov;
  for (const json& a : accuracy) {
    if (a.contains("depth_abs_error_m")) p50.push_back(Finite(a["depth_abs_error_m"]["p50"]));
    if (a.contains("depth_coverage")) cov.push_back(Finite(a["depth_coverage"]));
    if (a.contains("instrument_iou") && a["instrument_iou"].is_number()) iou.push_back(a["instrument_iou"].get<double>());
  }
  auto median = [](std::vector<double> v) -> json {
    v.erase(std::remove_if(v.begin(), v.end(), [](double x) { return !std::isfinite(x); }), v.end());
    if (v.empty()) return nullptr;
    std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
    return v[v.size() / 2];
  };
  res.accuracy = {{"frames_with_ground_truth", p50.size()}, {"depth_abs_error_m_median_of_p50", median(p50)},
                  {"depth_coverage_median", median(cov)}, {"instrument_iou_median", median(iou)}};
  return res;
}

nlohmann::json WriteOfflineOutputs(const OfflineOptions& o, const OfflineResult& r) {
  ClosedLoopOptions c;
  c.scenario.name = r.task.name;
  const json extra = {{"sequence", o.sequence.string()},
                      {"task_source", r.task.source},
                      {"frames_read", r.frames_read},
                      {"frames_processed", r.frames_processed},
                      {"frames_resumed", r.frames_resumed},
                      {"frames_skipped", r.frames_skipped},
                      {"problems", r.problems},
                      {"clearance_reference", r.clearance_reference},
                      {"accuracy", r.accuracy}};
  std::string html = "<h2>Sequence</h2>\n<p>" + o.sequence.string() + ": " + std::to_string(r.frames_read) +
                     " frames read (" + std::to_string(r.frames_processed) + " processed in this run, " +
                     std::to_string(r.frames_resumed) + " from an earlier run, " + std::to_string(r.frames_skipped) +
                     " skipped). Task: " + r.task.source + ". Clearances against the " + r.clearance_reference +
                     ". Every frame's depth, labels, instruments, map snapshot and RCM depth map are in frames/NNNNNN/.</p>\n";
  return WriteClosedLoopOutputs(o.out, c, r.loop, "sim (offline)", extra, html);
}

}  // namespace trocar::cli
