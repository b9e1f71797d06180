#include "trocar/runtime/offline.hpp"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string_view>

#include "trocar/runtime/run_record.hpp"
#include "trocar/runtime/psm.hpp"
#include "trocar/runtime/sequences.hpp"
#include "trocar/runtime/sources.hpp"
#include "trocar/common/labels.hpp"
#include "trocar/datasets/frame_io.hpp"
#include "trocar/datasets/all_or_nothing.hpp"
#include "trocar/datasets/image_io.hpp"
#include "trocar/datasets/key_reader.hpp"
#include "trocar/datasets/sequence.hpp"

namespace trocar::runtime {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using control::TaskState;

// Version of the folder layout below; a folder of another version is not resumed.
constexpr int kLayoutVersion = 2;  // 2: maps carry their size and checksum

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

// trocar's own state files, read strictly: their errors name the file and the key, and say how to
// get out of a folder a run cannot resume from.
datasets::InputDocument ReadState(const fs::path& p) {
  datasets::InputDocument doc = [&] {
    try {
      return datasets::LoadJsonInput(p);
    } catch (const ConfigError& e) {
      throw ConfigError(std::string(e.what()) + "; rerun with --restart");
    }
  }();
  doc.hint = "rerun with --restart";
  return doc;
}

json TaskJson(const CommandedTask& t) {
  const datasets::TaskSpec& k = t.task;
  return {{"name", t.name}, {"source", t.source}, {"T_W_C", PoseJson(t.T_W_C)}, {"trocar_W", V(t.trocar_W)},
          {"tip0_W", V(t.tip0_W)}, {"shaft_radius_m", t.shaft_radius_m}, {"commanded_label", t.commanded_label},
          {"goal_W", V(k.goal_W)}, {"goal_normal_W", V(k.goal_normal_W)}, {"push_depth_m", k.push_depth_m},
          {"hold_s", k.hold_s}, {"safe_W", V(k.safe_W)}, {"appro_s", k.appro_s}, {"push_s", k.push_s},
          {"release_s", k.release_s}, {"depart_s", k.depart_s}, {"free_speed_mps", k.free_speed_mps},
          {"contact_speed_mps", k.contact_speed_mps},
          {"max_acceleration_mps2", k.max_acceleration_mps2 ? json(*k.max_acceleration_mps2) : json(nullptr)},
          {"max_jerk_mps3", k.max_jerk_mps3 ? json(*k.max_jerk_mps3) : json(nullptr)}};
}

CommandedTask TaskFromJson(const datasets::KeyNode& j) {
  CommandedTask t;
  t.name = j["name"].String();
  t.source = j["source"].String();
  t.T_W_C = j["T_W_C"].Pose();
  t.trocar_W = j["trocar_W"].Vector3();
  t.tip0_W = j["tip0_W"].Vector3();
  t.shaft_radius_m = j["shaft_radius_m"].Number();
  t.commanded_label = static_cast<int>(j["commanded_label"].Integer());
  t.task.goal_W = j["goal_W"].Vector3();
  t.task.goal_normal_W = j["goal_normal_W"].Vector3();
  t.task.push_depth_m = j["push_depth_m"].Number();
  t.task.hold_s = j["hold_s"].Number();
  t.task.safe_W = j["safe_W"].Vector3();
  t.task.appro_s = j["appro_s"].Number();
  t.task.push_s = j["push_s"].Number();
  t.task.release_s = j["release_s"].Number();
  t.task.depart_s = j["depart_s"].Number();
  t.task.free_speed_mps = j.Number("free_speed_mps", t.task.free_speed_mps);  // (runs before the limits)
  t.task.contact_speed_mps = j.Number("contact_speed_mps", t.task.contact_speed_mps);
  if (j.Has("max_acceleration_mps2")) t.task.max_acceleration_mps2 = j["max_acceleration_mps2"].Number();
  if (j.Has("max_jerk_mps3")) t.task.max_jerk_mps3 = j["max_jerk_mps3"].Number();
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

// ---- The front end's checkpoint: state/checkpoint.json (the commit point) and state/map_N.ot.

json TrackJson(const mapping::InstrumentTrack& t) {
  return {{"id", t.id}, {"rcm_W", V(t.rcm_W)}, {"tip_W", V(t.tip_W)}, {"radius_m", t.radius_m},
          {"tip_velocity_W", V(t.tip_velocity_W)}, {"stamp_s", t.stamp_s}, {"lost_s", t.lost_s},
          {"tip_hidden", t.tip_hidden}, {"hidden_tip_W", V(t.hidden_tip_W)}, {"hidden_since_s", t.hidden_since_s},
          {"seen_tip_W", V(t.seen_tip_W)}};
}
mapping::InstrumentTrack TrackFromJson(const datasets::KeyNode& j) {
  mapping::InstrumentTrack t;
  t.id = static_cast<int>(j["id"].Integer());
  t.rcm_W = j["rcm_W"].Vector3();
  t.tip_W = j["tip_W"].Vector3();
  t.radius_m = j["radius_m"].Number();
  t.tip_velocity_W = j["tip_velocity_W"].Vector3();
  t.stamp_s = j["stamp_s"].Number();
  t.lost_s = j.Has("lost_s") ? j["lost_s"].Number() : 0.0;  // written since lost tracks are kept
  if (j.Has("tip_hidden")) {  // written since partial sightings
    t.tip_hidden = j["tip_hidden"].Bool();
    t.hidden_tip_W = j["hidden_tip_W"].Vector3();
    t.hidden_since_s = j["hidden_since_s"].Number();
  }
  t.seen_tip_W = j.Has("seen_tip_W") ? j["seen_tip_W"].Vector3() : t.tip_W;  // written since hidden tips grow
  return t;
}

void WriteText(const fs::path& p, const std::string& text) { datasets::WriteAllOrNothing({{p, datasets::TextFile(text)}}); }

// A map file's integrity record: its size and FNV-1a 64-bit hash (enough to catch a cut or changed
// file; not a defence against tampering).
json Integrity(std::string_view bytes) {
  std::uint64_t h = 14695981039346656037ull;
  for (const char c : bytes) {
    h ^= static_cast<unsigned char>(c);
    h *= 1099511628211ull;
  }
  char hex[17];
  std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(h));
  return {{"bytes", bytes.size()}, {"fnv1a64", hex}};
}

// The bytes of a map file, verified against the record its index wrote (`index` names that file).
std::string ReadVerified(const fs::path& p, const datasets::KeyNode& record, const std::string& index) {
  std::ifstream f(p, std::ios::binary);
  if (!f) throw ConfigError(p.string() + ": missing (named by " + index + "); rerun with --restart");
  std::stringstream ss;
  ss << f.rdbuf();
  std::string bytes = ss.str();
  const json got = Integrity(bytes);
  const std::uint64_t want_bytes = record["bytes"].Unsigned();
  const std::string want_hash = record["fnv1a64"].String();
  if (got["bytes"].get<std::uint64_t>() != want_bytes || got["fnv1a64"].get<std::string>() != want_hash) {
    throw ConfigError(p.string() + ": " + std::to_string(bytes.size()) + " bytes, hash " +
                      got["fnv1a64"].get<std::string>() + ", but " + index + " recorded " +
                      std::to_string(want_bytes) + " bytes, hash " + want_hash +
                      " (cut or changed since it was written); rerun with --restart");
  }
  return bytes;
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
  json extrinsics = nullptr;  // the self-check's refined extrinsics, when it made any
  if (s.depth.extrinsics) {
    const Mat3& R = s.depth.extrinsics->R_right_left;
    extrinsics = {{"R_right_left", {V(R.row(0).transpose()), V(R.row(1).transpose()), V(R.row(2).transpose())}},
                  {"t_right_left_m", V(s.depth.extrinsics->t_right_left_m)}};
  }
  const json ck = {{"last_frame", frame}, {"map", map_name}, {"map_integrity", Integrity(s.map_ot)},
                   {"depth_frames", s.depth.frames}, {"extrinsics", extrinsics},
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
  datasets::InputDocument doc;
};

Checkpoint ReadCheckpoint(const fs::path& state_dir) {
  Checkpoint ck;
  const fs::path p = state_dir / "checkpoint.json";
  if (!fs::exists(p)) return ck;
  ck.doc = ReadState(p);
  ck.last_frame = static_cast<long>(datasets::KeyNode(ck.doc)["last_frame"].Integer());
  return ck;
}

control::WorldModelState StateFromCheckpoint(const fs::path& state_dir, const datasets::InputDocument& doc) {
  const datasets::KeyNode j(doc);
  control::WorldModelState s;
  s.depth.frames = static_cast<long>(j["depth_frames"].Integer());
  if (j.Has("extrinsics")) {
    const datasets::KeyNode e = j["extrinsics"];
    perception::StereoExtrinsics x;
    for (int r = 0; r < 3; ++r) x.R_right_left.row(r) = e["R_right_left"].At(static_cast<std::size_t>(r)).Vector3().transpose();
    x.t_right_left_m = e["t_right_left_m"].Vector3(1.0);
    if (!((x.R_right_left.transpose() * x.R_right_left - Mat3::Identity()).norm() < 1e-6 &&
          x.R_right_left.determinant() > 0.0))
      e["R_right_left"].Fail("is not a rotation");
    if (!(x.t_right_left_m.norm() > 0.0)) e["t_right_left_m"].Fail("is a zero baseline");
    s.depth.extrinsics = x;
  }
  const datasets::KeyNode corrections = j["corrections"];
  for (std::size_t i = 0; i < corrections.Size(); ++i) {
    const Vec3 v = corrections.At(i).Vector3();  // [shift, slope_x, slope_y]
    s.depth.corrections.push_back({v[0], v[1], v[2]});
  }
  s.rcm_next_id = static_cast<int>(j["rcm_next_id"].Integer());
  const datasets::KeyNode rcm_tracks = j["rcm_tracks"];
  for (std::size_t i = 0; i < rcm_tracks.Size(); ++i) {
    const datasets::KeyNode t = rcm_tracks.At(i);
    perception::RcmTracker::Track tr;
    tr.id = static_cast<int>(t["id"].Integer());
    tr.missed = static_cast<int>(t["missed"].Integer());
    for (std::size_t k = 0; k < t["points"].Size(); ++k) tr.points.push_back(t["points"].At(k).Vector3());
    for (std::size_t k = 0; k < t["dirs"].Size(); ++k) tr.dirs.push_back(t["dirs"].At(k).Vector3());
    const datasets::KeyNode e = t["rcm"];
    tr.rcm.valid = e["valid"].Bool();
    tr.rcm.point = e["point"].Vector3();
    tr.rcm.rms_distance_m = e["rms_distance_m"].Number();
    tr.rcm.min_eigenvalue = e["min_eigenvalue"].Number();
    tr.rcm.lines = static_cast<int>(e["lines"].Integer());
    s.rcm_tracks.push_back(std::move(tr));
  }
  for (std::size_t i = 0; i < j["tracks"].Size(); ++i) s.tracks.push_back(TrackFromJson(j["tracks"].At(i)));
  s.version = j["version"].Unsigned();
  s.map_ot = ReadVerified(state_dir / j["map"].String(), j["map_integrity"], doc.file);  // the keys first
  return s;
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

}  // namespace

control::WorldModelState ReadOfflineCheckpoint(const fs::path& state_dir) {
  const Checkpoint ck = ReadCheckpoint(state_dir);
  if (ck.last_frame < 0) throw ConfigError((state_dir / "checkpoint.json").string() + ": missing");
  return StateFromCheckpoint(state_dir, ck.doc);
}

namespace {

double Finite(const json& j) { return j.is_number() ? j.get<double>() : NAN; }

}  // namespace

OfflineResult RunOffline(const OfflineOptions& o, const std::function<void(long, std::optional<long>)>& progress) {
  if (o.working_width <= 0 || o.overlay_every < 0 || o.checkpoint_every <= 0) {
    throw ConfigError("offline: --working-width and --checkpoint-every must be > 0, --overlay-every >= 0");
  }
  datasets::OpenOptions oo;
  oo.calibration = o.calibration;
  SequenceSourceOptions so;
  so.mode = SequenceMode::kEveryFrame;
  so.max_frames = o.max_frames;
  SequenceSource source([&] { return OpenAnySequence(o.sequence, oo, {o.left_topic, o.right_topic}); }, so,
                        o.sequence.string());
  const StereoCalibration& calib = source.calibration();
  const fs::path out = o.out, frames_dir = out / "frames", state_dir = out / "state", run_file = out / "run.json";
  if (o.restart) {
    fs::remove_all(frames_dir);
    fs::remove_all(state_dir);
    fs::remove(run_file);
  }
  OfflineResult res;
  const json fp = Fingerprint(o);
  if (fs::exists(run_file)) {
    const datasets::InputDocument run_doc = ReadState(run_file);
    const datasets::KeyNode run(run_doc);
    const json& was = run["options"].json();
    for (const auto& [key, value] : fp.items()) {
      if (!was.contains(key) || was[key] != value) {
        throw ConfigError(run_file.string() + ": this folder holds a run with " + key + " = " +
                         (was.contains(key) ? was[key].dump() : std::string("(none)")) + ", not " + value.dump() +
                         ": rerun with --restart to start it over, or choose another --out");
      }
    }
    res.task = TaskFromJson(run["task"]);
  } else {
    res.task = TaskForSequence(o.task_file, o.sequence, o.working_width, calib, source.first_frame());
  }
  const CommandedTask& task = res.task;
  source.SetTask(task);
  const std::optional<long> total = source.size();
  FrontEndOptions fe;
  fe.working_width = o.working_width;
  fe.map_resolution_m = mapping::TissueMapParams{}.resolution_m;  // 1 mm: offline has the time
  fe.self_check_loop = false;  // every 30th frame, in the frame path
  fe.single_frame = total && *total == 1;
  fe.commanded_by_trocar = true;
  const control::WorldModelParams wp = FrontEndParams(fe, task);
  const std::unique_ptr<control::SimulatedRcmArm> psm =
      MakeSimulatedPsm(o.arm_file, o.tool_file, task.trocar_W, task.task.goal_W, task.tip0_W, o.latency_s,
                       "offline task '" + task.name + "' (" + task.source + ")");
  const control::TaskControllerParams tp = TaskParamsFor(task, wp.map.resolution_m);
  LoopSettings ls;
  ls.start_delay_s = o.start_delay_s;
  ls.keep_frame_every = o.overlay_every;
  ls.self_check_period_s = 0.0;
  ClosedLoop loop(task, wp, tp, &source, psm.get(), ls);
  control::WorldModel& world = *loop.world();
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
  const mapping::DepthMapSpec map_spec = CommandedDepthMapSpec(tp, task);

  bool imported = false;
  mapping::RaycastScene loader(wp.scene);  // scenes of resumed frames, from their .bt snapshots
  std::vector<json> accuracy;
  long since_checkpoint = 0, last_processed = -1;
  LoopHooks hooks;
  // A frame finished by an earlier run is loaded from its folder, not perceived again.
  hooks.restore = [&](const SourceFrame& sf, FrameRecord* rec) -> LoopHooks::Restored {
    const datasets::StereoFrame& f = sf.frame;
    if (f.index > ck.last_frame) {
      if (!imported && ck.last_frame >= 0) world.ImportState(StateFromCheckpoint(state_dir, ck.doc));
      imported = true;
      return {};
    }
    const fs::path dir = frames_dir / FrameName(f.index);
    if (!fs::is_directory(dir)) {
      throw ConfigError(dir.string() + ": missing, but " + (state_dir / "checkpoint.json").string() +
                       " says it is done; rerun with --restart");
    }
    const datasets::InputDocument frame_doc = ReadState(dir / "frame.json");
    const datasets::KeyNode fj(frame_doc);
    std::istringstream bt(ReadVerified(dir / "tissue_map.bt", fj["map_integrity"], frame_doc.file));
    const mapping::TissueMap m = mapping::TissueMap::ReadBinary(bt, (dir / "tissue_map.bt").string());
    auto w = std::make_shared<control::WorldSnapshot>();
    std::vector<Capsule> caps;
    for (std::size_t i = 0; i < fj["tracks"].Size(); ++i) {
      w->instruments.push_back(TrackFromJson(fj["tracks"].At(i)));
      caps.push_back(w->instruments.back().capsule());
      ++rec->perception.tracks;
      rec->perception.lost_tracks += w->instruments.back().lost_s > 0.0 ? 1 : 0;
    }
    loader.SetVoxels(m.OccupiedVoxels());
    loader.SetCapsules(caps);
    loader.Commit();
    w->scene = loader.Snapshot();
    w->stamp_s = sf.t_s;
    w->version = fj["version"].Unsigned();
    const datasets::KeyNode tm = fj["timings_ms"];
    rec->perception.timings = {tm["depth"].Number(), tm["segment"].Number(), tm["integrate"].Number(), tm["scene"].Number(),
                               tm["total"].Number()};
    rec->perception.tissue_points = static_cast<std::size_t>(fj["tissue_points"].Integer());
    rec->perception.voxels_flipped = static_cast<std::size_t>(fj["voxels_flipped"].Integer());
    rec->perception.chunks_rebuilt = static_cast<std::size_t>(fj["chunks_rebuilt"].Integer());
    rec->perception.instruments_detected = static_cast<int>(fj["instruments_detected"].Integer());
    accuracy.push_back(fj["accuracy"].json());
    ++res.frames_resumed;
    LoopHooks::Restored restored;
    restored.world = std::move(w);
    if (fs::exists(dir / "overlay.png")) restored.overlay = cv::imread((dir / "overlay.png").string());
    return restored;
  };
  // A perceived frame's folder, written whole under a temporary name and renamed; the front end
  // checkpointed every checkpoint_every frames.
  hooks.perceived = [&](const SourceFrame& sf, const FrameRecord& rec, const control::WorldSnapshot& w,
                        const cv::Mat& overlay) {
    const datasets::StereoFrame& f = sf.frame;
    const json acc = Accuracy(f, world.last_depth(), world.last_segmentation().labels);
    accuracy.push_back(acc);
    const mapping::DepthMap dm = w.scene->ComputeDepthMap(map_spec);
    const fs::path dir = frames_dir / FrameName(f.index), tmp = frames_dir / (FrameName(f.index) + ".partial");
    fs::remove_all(tmp);
    fs::create_directories(tmp);
    const control::WorldModelTimings& tm = rec.perception.timings;
    json tracks = json::array();
    for (const auto& tr : w.instruments) tracks.push_back(TrackJson(tr));
    json fj = {{"index", f.index}, {"stamp_s", f.stamp_s}, {"source", f.source}, {"version", w.version},
                     {"timings_ms", {{"depth", tm.depth_ms}, {"segment", tm.segment_ms}, {"integrate", tm.integrate_ms},
                                     {"scene", tm.scene_ms}, {"total", tm.total_ms}}},
                     {"tissue_points", rec.perception.tissue_points}, {"voxels_flipped", rec.perception.voxels_flipped},
                     {"chunks_rebuilt", rec.perception.chunks_rebuilt},
                     {"instruments_detected", rec.perception.instruments_detected},
                     {"commanded_detected", rec.perception.commanded_detected}, {"tracks", tracks},
                     {"accuracy", acc}};
    std::ostringstream bt;
    world.tissue_map().WriteBinary(bt);
    const std::string bt_bytes = bt.str();
    fj["map_integrity"] = Integrity(bt_bytes);
    const cv::Mat& z = world.last_depth().depth_m;
    datasets::WriteFloatTiff(tmp / "depth.tiff", z.rows, z.cols, std::span<const float>(z.ptr<float>(0), z.total()));
    datasets::WriteImage(tmp / "labels.png", world.last_segmentation().labels);
    WriteText(tmp / "tissue_map.bt", bt_bytes);
    datasets::WriteFloatTiff(tmp / "rcm_depth_map.tiff", dm.rows(), dm.cols(), dm.data());
    datasets::WriteColourPng(tmp / "rcm_depth_map.png", dm.rows(), dm.cols(), dm.data(), 0.0f,
                             static_cast<float>(map_spec.r_max_m));
    if (!overlay.empty()) datasets::WriteImage(tmp / "overlay.png", overlay);
    WriteText(tmp / "frame.json", fj.dump(2) + "\n");
    fs::remove_all(dir);
    fs::rename(tmp, dir);
    ++res.frames_processed;
    last_processed = f.index;
    if (++since_checkpoint >= o.checkpoint_every) {
      WriteCheckpoint(state_dir, f.index, world.ExportState());
      since_checkpoint = 0;
    }
  };
  hooks.progress = [&](double, double) {
    if (progress) progress(source.frames_read(), total);
  };
  hooks.finished = [&] {
    // The frames processed since the last checkpoint (checkpoint_every > 1) are checkpointed too.
    if (since_checkpoint > 0) WriteCheckpoint(state_dir, last_processed, world.ExportState());
    // A rerun that found every frame done has the final map in the checkpoint.
    if (!imported && ck.last_frame >= 0) world.ImportState(StateFromCheckpoint(state_dir, ck.doc));
  };
  res.loop = loop.Run(hooks);
  res.frames_read = source.frames_read();
  res.frames_skipped = source.frames_skipped();
  res.problems = source.problems();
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
  const json extra = {{"sequence", o.sequence.string()},
                      {"task_source", r.task.source},
                      {"frames_read", r.frames_read},
                      {"frames_processed", r.frames_processed},
                      {"frames_resumed", r.frames_resumed},
                      {"frames_skipped", r.frames_skipped},
                      {"problems", r.problems},
                      {"accuracy", r.accuracy}};
  std::string html = "<h2>Sequence</h2>\n<p>" + o.sequence.string() + ": " + std::to_string(r.frames_read) +
                     " frames read (" + std::to_string(r.frames_processed) + " processed in this run, " +
                     std::to_string(r.frames_resumed) + " from an earlier run, " + std::to_string(r.frames_skipped) +
                     " skipped). Task: " + r.task.source + ". Clearances against the " + r.loop.clearance_reference +
                     ". Every frame's depth, labels, instruments, map snapshot and RCM depth map are in frames/NNNNNN/.</p>\n";
  return WriteRunRecord(o.out, r.loop, "sim (offline)", extra, html);
}

}  // namespace trocar::runtime
