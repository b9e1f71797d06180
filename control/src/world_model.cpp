#include "trocar/control/world_model.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <sstream>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "trocar/common/assert.hpp"
#include "trocar/common/labels.hpp"

namespace trocar::control {
namespace {

using Clock = std::chrono::steady_clock;
double Ms(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double, std::milli>(b - a).count(); }

// Distance from p to the capsule's surface (negative inside).
double CapsuleGap(const Capsule& c, const Vec3& p) {
  return (ClosestPointOnSegment(c.axis, p) - p).norm() - c.radius_m;
}

}  // namespace

RodVisibility SeeRod(const Capsule& rod_W, const cv::Mat& points_C, const CameraIntrinsics& camera, const Pose3& T_W_C,
                     double step_m, double tolerance_m, double lateral_m, std::span<const Capsule> ignore_W) {
  RodVisibility v;
  const Pose3 T_C_W = T_W_C.inverse();
  std::vector<Capsule> ignore_C;
  ignore_C.reserve(ignore_W.size());
  for (const Capsule& c : ignore_W) ignore_C.push_back({{T_C_W * c.axis.a, T_C_W * c.axis.b}, c.radius_m + tolerance_m});
  const Vec3 a = T_C_W * rod_W.axis.a, b = T_C_W * rod_W.axis.b;
  const int n = std::max(1, static_cast<int>(std::ceil((b - a).norm() / step_m)));
  std::vector<cv::Point3d> pts;
  pts.reserve(static_cast<std::size_t>(n) + 1);
  for (int k = 0; k <= n; ++k) {
    const Vec3 q = a + (b - a) * (static_cast<double>(k) / n);
    if (q.z() > 0.01) pts.emplace_back(q.x(), q.y(), q.z());  // in front of the camera
  }
  if (pts.empty()) return v;
  cv::Matx33d K;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) K(r, c) = camera.K(r, c);
  }
  std::vector<cv::Point2d> px;
  cv::projectPoints(pts, cv::Vec3d::all(0.0), cv::Vec3d::all(0.0), K, camera.distortion, px);
  for (std::size_t i = 0; i < pts.size(); ++i) {
    const int u0 = static_cast<int>(std::lround(px[i].x)), r0 = static_cast<int>(std::lround(px[i].y));
    if (u0 < 0 || r0 < 0 || u0 >= points_C.cols || r0 >= points_C.rows) continue;
    // The window the rod could cover: its radius plus the lateral tolerance, seen at its depth.
    const int h = static_cast<int>(std::ceil(camera.K(0, 0) * (rod_W.radius_m + lateral_m) / pts[i].z));
    const double z_rod = pts[i].z;
    int known = 0, consistent = 0, hidden = 0;
    for (int r = std::max(0, r0 - h); r <= std::min(points_C.rows - 1, r0 + h); ++r) {
      const auto* row = points_C.ptr<cv::Vec3f>(r);
      for (int u = std::max(0, u0 - h); u <= std::min(points_C.cols - 1, u0 + h); ++u) {
        const float z = row[u][2];
        if (!std::isfinite(z)) continue;
        const Vec3 q(row[u][0], row[u][1], z);
        if (std::any_of(ignore_C.begin(), ignore_C.end(), [&](const Capsule& c) { return CapsuleGap(c, q) < 0.0; })) continue;
        ++known;
        if (z < z_rod - rod_W.radius_m - tolerance_m) {
          ++hidden;
        } else if (z <= z_rod + rod_W.radius_m + tolerance_m) {
          ++consistent;
        }
      }
    }
    if (known == 0) continue;
    ++v.in_view;
    if (consistent > 0) {
      ++v.consistent;
    } else if (hidden > 0) {
      ++v.hidden;
    } else {
      ++v.seen_through;
    }
  }
  return v;
}

Vec3 TrackVelocity(const mapping::InstrumentTrack& previous, const Vec3& tip_W, double stamp_s, const WorldModelParams& p) noexcept {
  const double dt = stamp_s - previous.stamp_s;
  const Vec3 v_prev = previous.tip_velocity_W.allFinite() ? previous.tip_velocity_W : Vec3::Zero();
  if (!(dt > 0.0) || !tip_W.allFinite() || !previous.tip_W.allFinite()) return v_prev;
  // A first-order low-pass of the finite difference (time constant τ: gain dt / (τ + dt) per
  // measurement), then clipped to the instruments' speed bound.
  const Vec3 raw = (tip_W - previous.tip_W) / dt;
  const double gain = dt / (p.track_velocity_time_constant_s + dt);
  Vec3 v = v_prev + gain * (raw - v_prev);
  const double speed = v.norm(), bound = p.track_max_speed_mps;
  if (speed > bound) v *= bound / speed;
  return v;
}

double InnovationMargin(const mapping::InstrumentTrack& previous, const Vec3& tip_W, double stamp_s,
                        const WorldModelParams& p) noexcept {
  const double dt = stamp_s - previous.stamp_s;
  if (!(dt > 0.0) || !tip_W.allFinite() || !previous.tip_W.allFinite()) return 0.0;
  const Vec3 v = previous.tip_velocity_W.allFinite() ? previous.tip_velocity_W : Vec3::Zero();
  return std::min(p.track_innovation_gain * (tip_W - (previous.tip_W + v * dt)).norm(), p.tracks.max_growth_m);
}

bool SightingEndHidden(const Vec3& end_W, const Vec3& dir_W, const cv::Mat& points_C, const CameraIntrinsics& camera,
                       const Pose3& T_W_C, const WorldModelParams& p) {
  const double n = dir_W.norm();
  if (!(n > 0.0) || !end_W.allFinite()) return true;
  constexpr double kStep = 0.004;
  const Vec3 u = dir_W / n, a = end_W + u * p.partial_probe_gap_m;
  // The probe's own radius: the window round each point where a surface at the shaft's depth or
  // nearer would hide it (1 mm: the axis line, not the shaft's width, which the end's pixels have).
  const RodVisibility v = SeeRod({{a, a + u * p.partial_probe_m}, 0.001}, points_C, camera, T_W_C, kStep,
                                 p.seen_through_tolerance_m, 0.0);
  const int samples = std::max(1, static_cast<int>(std::ceil(p.partial_probe_m / kStep))) + 1;
  return !(v.seen_through >= p.seen_through_min_samples && v.seen_through >= p.seen_through_fraction * samples);
}

void CarryHiddenTip(const mapping::InstrumentTrack& held, bool partial, double stamp_s, const WorldModelParams& p,
                    mapping::InstrumentTrack* fresh) noexcept {
  if (!partial) return;
  const Vec3 axis = fresh->tip_W - fresh->rcm_W;
  const double seen = axis.norm();
  if (!(seen > 0.0) || !axis.allFinite()) return;
  const bool carried = held.tip_hidden;
  const Vec3 hidden_tip = carried ? held.hidden_tip_W : held.tip_W;
  const double since = carried ? held.hidden_since_s : held.stamp_s;
  // Along the measured axis: the rcm estimate moves along its line as the trocar tracker
  // converges, and a rigid shaft's hidden tip lies on its current axis. The deeper of that tip
  // and what is seen now, and beyond it how far the instrument could have gone since its end was
  // last seen (it may be inserting, or pivoting its tip further behind the occluder).
  const double depth = (hidden_tip - fresh->rcm_W).dot(axis / seen);
  if (!std::isfinite(depth)) return;
  const double reach = std::max(depth, seen);
  const double grown = std::min(p.tracks.lost_speed_mps * std::max(stamp_s - since, 0.0), p.partial_max_extension_m);
  fresh->tip_hidden = true;
  fresh->hidden_tip_W = hidden_tip;  // the last whole sighting's, not this one's (no ratchet)
  fresh->hidden_since_s = since;
  fresh->tip_W = fresh->rcm_W + axis * ((reach + grown) / seen);
}

bool IsCommandedOrKnown(const ShaftSighting& d, const Capsule& commanded_rod_W, std::span<const Capsule> known_W,
                        const WorldModelParams& p, std::span<const mapping::InstrumentTrack> tracks) noexcept {
  const Vec3 u = d.dir_W.normalized();
  const auto angle_to = [&](const Segment& axis) {
    return std::acos(std::clamp(std::abs(u.dot((axis.b - axis.a).normalized())), 0.0, 1.0));
  };
  // The larger of the two visible ends' distances from an axis: the whole visible segment lies
  // within it (a segment's distance from a line is largest at an end).
  const auto ends_within = [&](const Segment& axis) {
    return std::max(CapsuleGap({axis, 0.0}, d.tip_W), CapsuleGap({axis, 0.0}, d.base_W));
  };
  const double near = ends_within(commanded_rod_W.axis);
  // Overlaps the rod, and no other instrument's track is where it was seen (an instrument that
  // drifts into the shaft must not vanish into the commanded tool).
  const bool tracked_there = std::any_of(tracks.begin(), tracks.end(), [&](const mapping::InstrumentTrack& t) {
    return (t.tip_W - d.tip_W).norm() <= p.commanded_distance_m || (t.tip_W - d.base_W).norm() <= p.commanded_distance_m;
  });
  if (near <= commanded_rod_W.radius_m + d.radius_m + p.commanded_overlap_tolerance_m && !tracked_there) return true;
  // Along the rod: within commanded_distance_m of it, or, where no other instrument's track is, of
  // the rod continued past its tip by the segmenter's tip extension (it labels metal pixels that far
  // beyond a fitted shaft's end as the tool: a fit that took in the jaws of an instrument beside the
  // tip ended 1.8 cm past it and became a track overlapping the tool, a DS emergency with the true
  // instrument 7 mm away).
  if (angle_to(commanded_rod_W.axis) <= p.commanded_angle_rad) {
    const double along = p.commanded_distance_m + commanded_rod_W.radius_m;
    if (near <= along) return true;
    const Vec3 rod = commanded_rod_W.axis.b - commanded_rod_W.axis.a;
    if (!tracked_there && rod.norm() > 0.0 &&
        ends_within({commanded_rod_W.axis.a, commanded_rod_W.axis.b + rod.normalized() * p.segmentation.tip_extension_m}) <= along)
      return true;
  }
  if (p.commanded_trocar_W) {
    const Vec3 to_trocar = *p.commanded_trocar_W - d.base_W;
    const double along = -to_trocar.dot(u);  // behind the base
    if (along > 0.0 && (to_trocar + along * u).norm() <= p.commanded_trocar_distance_m + along * std::tan(p.commanded_trocar_angle_rad))
      return true;
  }
  for (const Capsule& k : known_W) {
    if (ends_within(k.axis) <= p.commanded_distance_m + k.radius_m && angle_to(k.axis) <= p.commanded_angle_rad) return true;
  }
  return false;
}

WorldModel::WorldModel(const StereoCalibration& calib, const Pose3& T_W_C, const WorldModelParams& p)
    : params_(p), T_W_C_(T_W_C), depth_(calib, p.depth), segmenter_(p.segmentation), rcm_tracker_(p.rcm_tracker),
      map_(p.map), scene_(p.scene), tracks_(p.tracks) {
  if (!(p.commanded_distance_m > 0.0) || !(p.commanded_angle_rad > 0.0) || !(p.unseen_shaft_m >= 0.0) ||
      !(p.instrument_clearance_m >= 0.0) || !(p.commanded_overlap_tolerance_m >= 0.0) || p.instrument_dilation_px < 0 ||
      !(p.max_depth_spread > 0.0) || !(p.commanded_trocar_distance_m > 0.0) ||
      !(p.commanded_trocar_angle_rad >= 0.0 && p.commanded_trocar_angle_rad < M_PI / 2) ||
      !(p.seen_through_tolerance_m >= 0.0) || !(p.seen_through_lateral_m >= 0.0) || p.seen_through_min_samples < 1 ||
      !(p.seen_through_fraction > 0.0 && p.seen_through_fraction <= 1.0)) {
    throw ConfigError("world model: commanded_distance_m and commanded_angle_rad must be > 0, unseen_shaft_m, "
                     "instrument_clearance_m and commanded_overlap_tolerance_m >= 0, max_depth_spread and commanded_trocar_distance_m > 0, commanded_trocar_angle_rad in [0, pi/2), "
                     "seen_through_tolerance_m and seen_through_lateral_m >= 0, seen_through_min_samples >= 1, seen_through_fraction in (0, 1]");
  }
  TROCAR_PARAM_UNLESS(p.track_velocity_time_constant_s >= 0.0 && std::isfinite(p.track_velocity_time_constant_s),
                      "WorldModelParams.track_velocity_time_constant_s", p.track_velocity_time_constant_s, "must be >= 0");
  TROCAR_PARAM_UNLESS(p.track_max_speed_mps > 0.0, "WorldModelParams.track_max_speed_mps", p.track_max_speed_mps,
                      "must be > 0 (infinity: unbounded)");
  TROCAR_PARAM_UNLESS(p.track_innovation_gain >= 0.0 && std::isfinite(p.track_innovation_gain),
                      "WorldModelParams.track_innovation_gain", p.track_innovation_gain, "must be >= 0");
  TROCAR_PARAM_UNLESS(p.min_trocar_behind_base_m >= 0.0 && std::isfinite(p.min_trocar_behind_base_m),
                      "WorldModelParams.min_trocar_behind_base_m", p.min_trocar_behind_base_m, "must be >= 0");
  TROCAR_PARAM_UNLESS(p.partial_probe_m > 0.0 && std::isfinite(p.partial_probe_m), "WorldModelParams.partial_probe_m",
                      p.partial_probe_m, "must be > 0");
  TROCAR_PARAM_UNLESS(p.partial_probe_gap_m > 0.0 && std::isfinite(p.partial_probe_gap_m),
                      "WorldModelParams.partial_probe_gap_m", p.partial_probe_gap_m, "must be > 0");
  TROCAR_PARAM_UNLESS(p.partial_max_extension_m >= 0.0 && std::isfinite(p.partial_max_extension_m),
                      "WorldModelParams.partial_max_extension_m", p.partial_max_extension_m, "must be >= 0");
}

void WorldModel::RunSelfCheck() {
  std::optional<perception::SelfCheckJob> job;
  {
    std::lock_guard<std::mutex> lock(check_mu_);
    if (!check_job_) {
      want_check_job_ = true;
      return;
    }
    job = std::move(check_job_);
    check_job_.reset();
  }
  perception::SelfCheckResult r = perception::StereoDepth::RunSelfCheck(*job);
  std::lock_guard<std::mutex> lock(check_mu_);
  check_result_ = std::move(r);
}

WorldModelState WorldModel::ExportState() const {
  WorldModelState s;
  std::ostringstream ot;
  map_.WriteFull(ot);
  s.map_ot = ot.str();
  s.depth = depth_.state();
  s.rcm_tracks = rcm_tracker_.tracks();
  s.rcm_next_id = rcm_tracker_.next_id();
  s.tracks = tracks_.measured();  // a lost track is predicted again from its last measurement
  s.version = version_;
  return s;
}

void WorldModel::ImportState(const WorldModelState& s) {
  std::istringstream ot(s.map_ot);
  map_ = mapping::TissueMap::ReadFull(ot, params_.map);
  depth_.Restore(s.depth);
  rcm_tracker_.Restore(s.rcm_tracks, s.rcm_next_id);
  tracks_ = mapping::InstrumentTracks(params_.tracks);
  for (const mapping::InstrumentTrack& t : s.tracks) tracks_.Update(t);
  version_ = s.version;
  scene_ = mapping::RaycastScene(params_.scene);
  scene_built_ = false;
}

void WorldModel::DropLostTracksSeenThrough(const Capsule& commanded_rod_W, WorldModelReport* rep) {
  // A lost track goes when it is seen again under another id, or when the camera sees through
  // both where it was last measured and where it is predicted.
  const auto seen_through = [&](const mapping::InstrumentTrack& t) {
    // The commanded tool's own surface says nothing of where the lost one is (two shafts cannot
    // overlap): those pixels are skipped.
    const RodVisibility v = SeeRod({{t.rcm_W, t.tip_W}, t.radius_m}, depth_frame_.points_C, depth_frame_.camera, T_W_C_,
                                   0.004, params_.seen_through_tolerance_m, params_.seen_through_lateral_m,
                                   std::span(&commanded_rod_W, 1));
    return v.seen_through >= params_.seen_through_min_samples &&
           v.seen_through >= params_.seen_through_fraction * (v.seen_through + v.consistent);
  };
  for (std::size_t i = tracks_.tracks().size(); i-- > 0;) {
    const mapping::InstrumentTrack& t = tracks_.tracks()[i];
    if (t.lost_s <= 0.0) continue;
    ++rep->lost_tracks;
    // Seen again under another id (the trocar tracker re-associates a shaft only within 1 cm of
    // its last axis): a fresh track whose tip lies inside the lost one's grown capsule is it. A
    // partial sighting of it takes over the tip it had (CarryHiddenTip).
    const auto again = std::find_if(tracks_.tracks().begin(), tracks_.tracks().end(), [&](const mapping::InstrumentTrack& f) {
      return f.lost_s <= 0.0 && CapsuleGap(t.capsule(), f.tip_W) <= 0.0;
    });
    const bool seen_again = again != tracks_.tracks().end();
    if (seen_again) {
      mapping::InstrumentTrack f = *again;
      const bool partial = f.tip_hidden ||
                           SightingEndHidden(f.tip_W, f.tip_W - f.rcm_W, depth_frame_.points_C, depth_frame_.camera, T_W_C_, params_);
      CarryHiddenTip(tracks_.measured()[i], partial, f.stamp_s, params_, &f);
      if (f.tip_hidden != again->tip_hidden) tracks_.Update(f);
    }
    mapping::InstrumentTrack predicted_core = t;
    predicted_core.radius_m = tracks_.measured()[i].radius_m;
    if (seen_again || (seen_through(predicted_core) && seen_through(tracks_.measured()[i]))) {
      rep->dropped_tracks.push_back(t.id);
      tracks_.Drop(t.id);
      --rep->lost_tracks;
    }
  }
}

mapping::InstrumentTrack WorldModel::MeasuredTrack(const perception::InstrumentDetection& d, int id, double stamp_s) const {
  mapping::InstrumentTrack tr;
  tr.id = id;
  tr.radius_m = d.radius_m;
  tr.stamp_s = stamp_s;
  Vec3 tip_W = T_W_C_ * d.end_C;  // the capsule takes in the wrist and jaws beyond the fitted shaft
  Vec3 base_W = T_W_C_ * d.base_C;
  Vec3 dir = (T_W_C_.linear() * d.axis_dir_C).normalized();
  const perception::RcmEstimate* trocar = nullptr;
  for (const auto& t : rcm_tracker_.tracks()) {
    if (t.id == id && t.rcm.valid) trocar = &t.rcm;
  }
  // The trocar estimate counts where it lies behind one visible end by min_trocar_behind_base_m
  // or more (not along the visible shaft), and it says which end is the base: the segmenter takes
  // the end nearer the image border, and a shaft that crosses the view has both there.
  std::optional<Vec3> trocar_W;
  if (trocar != nullptr) {
    const Vec3 T = T_W_C_ * trocar->point;
    const double along = (T - base_W).dot(dir), length = (tip_W - base_W).dot(dir);
    if (along <= -params_.min_trocar_behind_base_m) {
      trocar_W = T;
    } else if (along >= length + params_.min_trocar_behind_base_m) {
      trocar_W = T;
      tip_W = base_W;
      base_W = T_W_C_ * d.tip_C;
      dir = -dir;
    }
  }
  tr.tip_W = tip_W;
  tr.seen_tip_W = tip_W;
  tr.rcm_W = trocar_W ? *trocar_W : base_W - params_.unseen_shaft_m * dir;
  const bool partial = SightingEndHidden(tr.tip_W, dir, depth_frame_.points_C, depth_frame_.camera, T_W_C_, params_);
  for (const mapping::InstrumentTrack& prev : tracks_.measured()) {
    if (prev.id == id && stamp_s > prev.stamp_s) {
      CarryHiddenTip(prev, partial, stamp_s, params_, &tr);
      // Velocity and innovation of the visible end, not of the growth a hidden tip is given
      // (that is no motion: it would read as the speed bound).
      mapping::InstrumentTrack seen = prev;
      seen.tip_W = prev.seen_tip_W;
      tr.tip_velocity_W = TrackVelocity(seen, tr.seen_tip_W, stamp_s, params_);
      tr.radius_m += InnovationMargin(seen, tr.seen_tip_W, stamp_s, params_);
    }
  }
  return tr;
}

WorldModelReport WorldModel::Process(const cv::Mat& left, const cv::Mat& right, double stamp_s,
                                     const Capsule& commanded_rod_W, WorldMailbox* out,
                                     std::span<const Capsule> known_W) {
  WorldModelReport rep;
  const auto t0 = Clock::now();
  {
    std::lock_guard<std::mutex> lock(check_mu_);
    if (check_result_) {
      depth_.ApplySelfCheck(*check_result_);
      check_result_.reset();
    }
  }
  depth_frame_ = depth_.Process(left, right);
  {
    std::lock_guard<std::mutex> lock(check_mu_);
    if (want_check_job_) {
      check_job_.emplace(depth_.MakeSelfCheckJob());
      want_check_job_ = false;
    }
  }
  const auto t1 = Clock::now();
  // The commanded tool (and any instrument whose arm gives its pose) left out when the segmenter
  // judges its colour blobs, so that an instrument touching it in the image is not dropped with
  // it; then fitted and recognised (WorldModelParams::segmentation.fit_known_tools) or not.
  std::vector<Capsule> known_C;
  known_C.reserve(1 + known_W.size());
  const Pose3 T_C_W = T_W_C_.inverse();
  known_C.push_back({{T_C_W * commanded_rod_W.axis.a, T_C_W * commanded_rod_W.axis.b}, commanded_rod_W.radius_m});
  for (const Capsule& k : known_W) known_C.push_back({{T_C_W * k.axis.a, T_C_W * k.axis.b}, k.radius_m});
  seg_ = segmenter_.Segment(depth_frame_.points_C, depth_frame_.colour, known_C);
  const auto t2 = Clock::now();
  rep.timings.depth_ms = Ms(t0, t1);
  rep.timings.segment_ms = Ms(t1, t2);

  // Instruments: the commanded tool is recognised by its known rod and dropped; the others are
  // tracked (their trocars from the axes over frames).
  std::vector<perception::InstrumentDetection> others;
  std::vector<Capsule> exclusion{{commanded_rod_W.axis, commanded_rod_W.radius_m}};
  exclusion.insert(exclusion.end(), known_W.begin(), known_W.end());
  for (const perception::InstrumentDetection& d : seg_.instruments) {
    ++rep.instruments_detected;
    const ShaftSighting seen{T_W_C_ * d.tip_C, T_W_C_ * d.base_C, T_W_C_.linear() * d.axis_dir_C, d.radius_m};
    if (IsCommandedOrKnown(seen, commanded_rod_W, known_W, params_, tracks_.measured())) {
      ++rep.commanded_detected;
      continue;
    }
    others.push_back(d);
  }
  const std::vector<int> ids = rcm_tracker_.Add(&others);
  for (std::size_t i = 0; i < others.size(); ++i) tracks_.Update(MeasuredTrack(others[i], ids[i], stamp_s));
  // The instruments not seen: predicted and grown, until seen again or seen through.
  tracks_.Coast(stamp_s);
  DropLostTracksSeenThrough(commanded_rod_W, &rep);
  tracks_.Expire(stamp_s, &rep.expired_tracks);
  rep.tracks = static_cast<int>(tracks_.tracks().size());
  std::vector<Capsule> capsules;
  tracks_.Capsules(&capsules);
  exclusion.insert(exclusion.end(), capsules.begin(), capsules.end());

  // Tissue points in W; instrument pixels and points hugging an instrument are left out.
  cv::Mat instrument = (seg_.labels >= kLabelFirstInstrument) & (seg_.labels < kLabelTissue);
  if (params_.instrument_dilation_px > 0) {
    const int k = 2 * params_.instrument_dilation_px + 1;
    cv::dilate(instrument, instrument, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(k, k)));
  }
  // Depth discontinuities: the spread of z over each 3 × 3 neighbourhood (unknown pixels ignored).
  cv::Mat z = depth_frame_.depth_m.clone(), z_lo = z.clone();
  cv::patchNaNs(z, 0.0);
  cv::patchNaNs(z_lo, 1e3);
  cv::Mat z_max, z_min;
  cv::dilate(z, z_max, cv::Mat());
  cv::erode(z_lo, z_min, cv::Mat());
  const cv::Mat& pts = depth_frame_.points_C;
  const bool weigh = params_.weigh_map_by_confidence && !depth_frame_.confidence.empty();
  points_W_.clear();
  labels_.clear();
  weights_.clear();
  points_W_.reserve(pts.total());
  labels_.reserve(pts.total());
  if (weigh) weights_.reserve(pts.total());
  for (int r = 0; r < pts.rows; ++r) {
    const auto* row = pts.ptr<cv::Vec3f>(r);
    const auto* lab = seg_.labels.ptr<std::uint16_t>(r);
    const auto* near_instrument = instrument.ptr<std::uint8_t>(r);
    const auto* hi = z_max.ptr<float>(r);
    const auto* lo = z_min.ptr<float>(r);
    const float* conf = weigh ? depth_frame_.confidence.ptr<float>(r) : nullptr;
    for (int c = 0; c < pts.cols; ++c) {
      const cv::Vec3f& q = row[c];
      if (!std::isfinite(q[0]) || !std::isfinite(q[2])) continue;
      if (hi[c] - lo[c] > params_.max_depth_spread * q[2]) continue;  // a flying pixel
      const Vec3 p = T_W_C_ * Vec3(q[0], q[1], q[2]);
      mapping::PointLabel l = lab[c] >= kLabelTissue && near_instrument[c] == 0 ? mapping::PointLabel::kTissue
                                                                                : mapping::PointLabel::kInstrument;
      if (l == mapping::PointLabel::kTissue) {
        for (const Capsule& e : exclusion) {
          if (CapsuleGap(e, p) < params_.instrument_clearance_m) {
            l = mapping::PointLabel::kInstrument;
            break;
          }
        }
      }
      rep.tissue_points += l == mapping::PointLabel::kTissue;
      points_W_.push_back(p);
      labels_.push_back(l);
      if (weigh) weights_.push_back(conf[c]);
    }
  }
  changes_.clear();
  const auto t3 = Clock::now();
  map_.Integrate(points_W_, labels_, T_W_C_.translation(), &changes_, weights_);
  const auto t4 = Clock::now();
  rep.voxels_flipped = changes_.size();
  if (!scene_built_) {
    scene_.SetVoxels(map_.OccupiedVoxels());
    scene_.SetCapsules(capsules);
    scene_.Commit();
    scene_built_ = true;
    rep.chunks_rebuilt = scene_.num_chunks();
  } else {
    rep.chunks_rebuilt = scene_.ApplyVoxelChanges(changes_, map_.resolution_m());
    scene_.UpdateCapsules(capsules);
  }
  auto w = std::make_shared<WorldSnapshot>();
  w->scene = scene_.Snapshot();
  w->instruments = tracks_.tracks();
  w->stamp_s = stamp_s;
  w->version = ++version_;
  out->Publish(std::move(w));
  const auto t5 = Clock::now();
  rep.timings.integrate_ms = Ms(t3, t4);
  rep.timings.scene_ms = Ms(t4, t5);
  rep.timings.total_ms = Ms(t0, t5);
  return rep;
}

}  // namespace trocar::control
