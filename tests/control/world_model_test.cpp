// The world model's state: exported after a frame and imported into a fresh model, the next frames
// give what the original gives (maps, scenes, tracks); the commanded tool is recognised by its
// trocar alone.
#include "trocar/control/world_model.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <optional>
#include <random>
#include <string>

#include "trocar/common/assert.hpp"
#include "trocar/common/labels.hpp"
#include "trocar/datasets/synthetic_scene.hpp"
#include "trocar/mapping/tissue_map.hpp"


namespace trocar::control {
namespace {

// The loops' front end at 320 px; the commanded (assistant's) instrument is recognised by its
// trocar, as when its arm is not in the loop (the tests pass a far rod), so that the tracks are the
// surgeon's instrument alone.
WorldModelParams Params(const datasets::Scenario& sc) {
  WorldModelParams wp;
  wp.depth.rectifier.working_width_px = 320;
  wp.depth.check_every_n_frames = 2;  // the self-check's schedule is part of the state
  wp.map.occupancy_threshold = 0.75;
  wp.scene.view_origin_W = sc.instruments[0].trocar_W;
  for (const auto& ins : sc.instruments)
    if (ins.name == sc.task.commanded_instrument) wp.commanded_trocar_W = ins.trocar_W;
  return wp;
}

// Which of the frame's true instruments a detection is: the one whose shaft line passes nearest
// to the detection's two ends (frame C).
std::size_t TrueInstrumentOf(const perception::InstrumentDetection& d, const datasets::StereoFrame& f) {
  std::size_t best = 0;
  double best_gap = INFINITY;
  for (std::size_t i = 0; i < f.instruments.size(); ++i) {
    const Vec3 a = f.instruments[i].rcm_C, u = (f.instruments[i].wrist_C - a).normalized();
    const auto off = [&](const Vec3& p) { return ((p - a) - (p - a).dot(u) * u).norm(); };
    const double gap = off(d.tip_C) + off(d.base_C);
    if (gap < best_gap) best_gap = gap, best = i;
  }
  return best;
}

// A rod nowhere near any instrument: only the trocar rule can recognise the commanded tool.
Capsule FarRod() { return {{Vec3(1, 1, 1), Vec3(1.1, 1, 1)}, 0.004}; }

// The scenario's (last) instrument other than the commanded one: the surgeon's in the default.
std::size_t OtherInstrument(const datasets::Scenario& sc) {
  std::size_t other = 0;
  for (std::size_t i = 0; i < sc.instruments.size(); ++i)
    if (sc.instruments[i].name != sc.task.commanded_instrument) other = i;
  return other;
}

// Distance from p to segment ab, by dense sampling (the oracle of the classification tests).
double SampledDistance(const Segment& s, const Vec3& p) {
  double best = INFINITY;
  for (int i = 0; i <= 2000; ++i) best = std::min(best, (s.a + (s.b - s.a) * (i / 2000.0) - p).norm());
  return best;
}

// A random commanded rod of the classification property tests: its RCM within 10 cm of the
// axis 10 cm above the scene, its tip 12–16 cm below, radius 2.5 mm.
Capsule RandomRod(std::mt19937& rng) {
  std::uniform_real_distribution<double> unit(-1.0, 1.0), u01(0.0, 1.0);
  const Vec3 rcm(0.1 * unit(rng), 0.1 * unit(rng), 0.1);
  const Vec3 tip = rcm + Vec3(0.05 * unit(rng), 0.05 * unit(rng), -0.12 - 0.04 * u01(rng));
  return {{rcm, tip}, 0.0025};
}

TEST(WorldModel, ImportedStateContinuesExactlyAsTheOriginal) {
  const datasets::Scenario sc = datasets::DefaultScenario();
  datasets::SyntheticRenderer renderer(sc);
  const WorldModelParams wp = Params(sc);
  WorldModel a(renderer.calibration(), renderer.T_W_C(), wp);
  WorldMailbox ma, mb;
  std::vector<datasets::StereoFrame> frames;
  // Frames 1.5 s apart: the surgeon's instrument moves, tracks are born and its trocar estimated.
  for (int i = 0; i < 7; ++i) frames.push_back(renderer.Render(i, 0.25 * i));
  for (int i = 0; i < 4; ++i) a.Process(frames[i].left, frames[i].right, frames[i].stamp_s, FarRod(), &ma);
  const WorldModelState s = a.ExportState();
  EXPECT_FALSE(s.map_ot.empty());
  WorldModel b(renderer.calibration(), renderer.T_W_C(), wp);
  b.ImportState(s);
  mapping::DepthMapSpec spec;
  spec.rcm_W = sc.instruments[0].trocar_W;
  spec.axis_W = (sc.task.goal_W - spec.rcm_W).normalized();
  spec.theta_max_rad = 1.0;
  spec.n_theta = 20;
  spec.n_phi = 60;
  spec.r_tool_m = 0.004;
  for (int i = 4; i < 7; ++i) {
    const WorldModelReport ra = a.Process(frames[i].left, frames[i].right, frames[i].stamp_s, FarRod(), &ma);
    const WorldModelReport rb = b.Process(frames[i].left, frames[i].right, frames[i].stamp_s, FarRod(), &mb);
    EXPECT_EQ(ra.tissue_points, rb.tissue_points) << i;
    EXPECT_EQ(ra.voxels_flipped, rb.voxels_flipped) << i;
    EXPECT_EQ(ra.instruments_detected, rb.instruments_detected) << i;
    const auto wa = ma.Latest(), wb = mb.Latest();
    EXPECT_EQ(wa->version, wb->version) << i;
    ASSERT_EQ(wa->instruments.size(), wb->instruments.size()) << i;
    for (std::size_t k = 0; k < wa->instruments.size(); ++k) {
      EXPECT_EQ(wa->instruments[k].id, wb->instruments[k].id);
      EXPECT_EQ((wa->instruments[k].rcm_W - wb->instruments[k].rcm_W).norm(), 0.0);
      EXPECT_EQ((wa->instruments[k].tip_velocity_W - wb->instruments[k].tip_velocity_W).norm(), 0.0);
    }
    const mapping::DepthMap da = wa->scene->ComputeDepthMap(spec), db = wb->scene->ComputeDepthMap(spec);
    ASSERT_EQ(da.data().size(), db.data().size());
    for (std::size_t k = 0; k < da.data().size(); ++k) ASSERT_EQ(da.data()[k], db.data()[k]) << "frame " << i << " cell " << k;
  }
  const WorldModelState ea = a.ExportState(), eb = b.ExportState();
  EXPECT_EQ(ea.map_ot, eb.map_ot);
  EXPECT_EQ(ea.depth.frames, eb.depth.frames);
  EXPECT_EQ(ea.depth.corrections.size(), eb.depth.corrections.size());
  EXPECT_EQ(ea.rcm_next_id, eb.rcm_next_id);
}

// In the bladder scenario the segmentation finds the surgeon's instrument in most frames and the
// assistant's, close to the tissue, in some. Named as the commanded tool by its trocar alone,
// every detection of an instrument is dropped, and none of the other's (the trocars are 7–10 cm
// off each other's axes); with no trocar named none is. Truth: which instrument's shaft line a
// detection lies along (TrueInstrumentOf).
TEST(WorldModel, RecognisesTheCommandedToolByItsTrocar) {
  const datasets::Scenario sc = datasets::DefaultScenario();
  datasets::SyntheticRenderer renderer(sc);
  const std::size_t surgeon = OtherInstrument(sc);
  WorldModelParams named = Params(sc), other = Params(sc), none = Params(sc);
  named.commanded_trocar_W = sc.instruments[surgeon].trocar_W;
  none.commanded_trocar_W.reset();  // `other` names the assistant's, as Params does
  const auto& calib = renderer.calibration();
  WorldModel a(calib, renderer.T_W_C(), named), b(calib, renderer.T_W_C(), other), c(calib, renderer.T_W_C(), none);
  WorldMailbox ma, mb, mc;
  int surgeons = 0, assistants = 0;
  for (int i = 0; i < 12; ++i) {
    const datasets::StereoFrame f = renderer.Render(i, 1.0 * i);
    const WorldModelReport ra = a.Process(f.left, f.right, f.stamp_s, FarRod(), &ma);
    const WorldModelReport rb = b.Process(f.left, f.right, f.stamp_s, FarRod(), &mb);
    const WorldModelReport rc = c.Process(f.left, f.right, f.stamp_s, FarRod(), &mc);
    int of_surgeon = 0;
    for (const auto& d : c.last_segmentation().instruments) {
      const std::size_t k = TrueInstrumentOf(d, f);
      ASSERT_LT(k, sc.instruments.size());
      of_surgeon += f.instruments[k].label == kLabelFirstInstrument + static_cast<int>(surgeon);
    }
    EXPECT_EQ(rc.commanded_detected, 0) << i;
    EXPECT_EQ(ra.instruments_detected, rc.instruments_detected) << i;  // the same detections
    EXPECT_EQ(ra.commanded_detected, of_surgeon) << i;
    EXPECT_EQ(rb.commanded_detected, rc.instruments_detected - of_surgeon) << i;
    surgeons += of_surgeon;
    assistants += rc.instruments_detected - of_surgeon;
  }
  std::printf("[trocar rule] 12 frames: %d detections of the surgeon's instrument, %d of the assistant's\n", surgeons,
              assistants);
  EXPECT_GE(surgeons, 6);  // the surgeon's instrument is in most frames
}

// The track of the surgeon's instrument (bladder scenario, 12 frames 0.5 s apart) reaches its
// jaws: the scripted tip (the end of the jaws, 1.9 cm past the shaft's wrist end) lies within
// 5 mm of the track's capsule in every frame it is measured and within 4 mm (the label margin,
// 2 mm, plus 2 mm of depth error) in at least 80 % of them. The capsule of the fitted shaft alone
// measured 6.7 mm at worst, and beyond 4 mm in 8 of 10 frames. Oracle: the point's distance to
// the capsule by dense sampling of its axis.
TEST(WorldModel, AnInstrumentsTrackReachesItsJaws) {
  const datasets::Scenario sc = datasets::DefaultScenario();
  datasets::SyntheticRenderer renderer(sc);
  const std::size_t surgeon = OtherInstrument(sc);
  WorldModel wm(renderer.calibration(), renderer.T_W_C(), Params(sc));
  WorldMailbox mb;
  int measured = 0, close = 0;
  double worst = 0.0;
  for (int i = 0; i < 12; ++i) {
    const double t = 0.5 * i;
    const datasets::StereoFrame f = renderer.Render(i, t);
    (void)wm.Process(f.left, f.right, f.stamp_s, FarRod(), &mb);
    const Vec3 jaws = renderer.ScriptedStates(t)[surgeon].tip_W;
    for (const mapping::InstrumentTrack& tr : mb.Latest()->instruments) {
      if (tr.lost_s > 0.0) continue;
      const double d = std::max(0.0, SampledDistance({tr.rcm_W, tr.tip_W}, jaws) - tr.radius_m);
      SCOPED_TRACE(testing::Message() << "frame " << i << " t " << t);
      EXPECT_LE(d, 0.005);
      worst = std::max(worst, d);
      ++measured;
      close += d <= 0.004;
    }
  }
  EXPECT_GE(measured, 6);
  EXPECT_GE(close, 0.8 * measured);
  std::printf("[jaws] %d measured tracks: the jaws' tip within %.2f mm of the track's capsule, within 4 mm in %d\n", measured,
              1e3 * worst, close);
}

// A track's velocity against the truth: the surgeon's instrument of the bladder scenario at
// 20 Hz while it crosses the view (3.1 cm/s until 2.5 s, then 0.8 cm/s, turning at 2.5 s), the
// track's tip velocity against the scripted jaws' velocity (central differences of the scripted
// tip, 1 ms). Every estimate stays within the instruments' speed bound (track_max_speed_mps),
// and its RMS error is at most half that of the raw difference of consecutive track tips (what
// the velocity was before; the scripted velocity is piecewise constant, so the low-pass's lag
// costs only around the turn).
TEST(WorldModel, ATracksVelocityIsTheInstrumentsWithinItsSpeedBound) {
  const datasets::Scenario sc = datasets::DefaultScenario();
  datasets::SyntheticRenderer renderer(sc);
  const std::size_t surgeon = OtherInstrument(sc);
  WorldModelParams wp = Params(sc);
  wp.track_velocity_time_constant_s = 0.15;
  wp.track_max_speed_mps = 0.08;
  WorldModel wm(renderer.calibration(), renderer.T_W_C(), wp);
  WorldMailbox mb;
  double sq_filtered = 0.0, sq_raw = 0.0, fastest = 0.0, raw_fastest = 0.0;
  int n = 0, last_id = -1;
  Vec3 last_tip = Vec3::Zero();
  double last_t = 0.0;
  for (int i = 0; i < 60; ++i) {
    const double t = 1.5 + 0.05 * i;
    const datasets::StereoFrame f = renderer.Render(i, t);
    (void)wm.Process(f.left, f.right, f.stamp_s, FarRod(), &mb);
    const Vec3 truth = (renderer.ScriptedStates(t + 1e-3)[surgeon].tip_W - renderer.ScriptedStates(t - 1e-3)[surgeon].tip_W) / 2e-3;
    const mapping::InstrumentTrack* tr = nullptr;
    for (const mapping::InstrumentTrack& x : mb.Latest()->instruments) {
      if (x.lost_s == 0.0 && x.stamp_s == f.stamp_s) tr = &x;
    }
    if (tr == nullptr) {
      last_id = -1;
      continue;
    }
    fastest = std::max(fastest, tr->tip_velocity_W.norm());
    EXPECT_LE(tr->tip_velocity_W.norm(), wp.track_max_speed_mps + 1e-12) << "t " << t;
    // The visible end (a partial sighting's growth beyond it is no motion).
    const Vec3 known_tip = tr->seen_tip_W;
    if (tr->id == last_id) {
      const Vec3 raw = (known_tip - last_tip) / (t - last_t);
      raw_fastest = std::max(raw_fastest, raw.norm());
      sq_raw += (raw - truth).squaredNorm();
      sq_filtered += (tr->tip_velocity_W - truth).squaredNorm();
      ++n;
    }
    last_id = tr->id, last_tip = known_tip, last_t = t;
  }
  ASSERT_GE(n, 30);
  const double rms = std::sqrt(sq_filtered / n), rms_raw = std::sqrt(sq_raw / n);
  std::printf("[track velocity] %d frames: RMS error %.1f mm/s (raw tip difference %.1f mm/s), fastest %.1f mm/s (raw %.1f)\n", n,
              1e3 * rms, 1e3 * rms_raw, 1e3 * fastest, 1e3 * raw_fastest);
  EXPECT_LE(rms, 0.5 * rms_raw);
}

// TrackVelocity itself: the first-order law (one step of gain dt / (τ + dt) from the previous
// velocity towards the raw difference), the bound, and what it does with bad stamps and tips;
// InnovationMargin likewise; bad parameters are refused.
TEST(WorldModel, TrackVelocityLowPassesAndBoundsTheTipDifference) {
  WorldModelParams p;
  p.track_velocity_time_constant_s = 0.15;
  p.track_max_speed_mps = 0.08;
  mapping::InstrumentTrack prev;
  prev.tip_W = Vec3(0.01, 0.0, 0.05);
  prev.stamp_s = 1.0;
  prev.tip_velocity_W = Vec3(0.01, 0.0, 0.0);
  // A 1 mm step in 50 ms (raw 0.02 m/s along y): the gain is 0.05 / 0.2 = 0.25.
  const Vec3 v = TrackVelocity(prev, prev.tip_W + Vec3(0.0, 0.001, 0.0), 1.05, p);
  EXPECT_NEAR((v - Vec3(0.0075, 0.005, 0.0)).norm(), 0.0, 1e-12);
  // A 2 cm jump in one frame (raw 0.4 m/s): the result keeps the bound.
  const Vec3 jump = TrackVelocity(prev, prev.tip_W + Vec3(0.02, 0.0, 0.0), 1.05, p);
  EXPECT_NEAR(jump.norm(), 0.08, 1e-12);
  EXPECT_GT(jump.x(), 0.0);
  // τ = 0: the raw difference, clipped.
  p.track_velocity_time_constant_s = 0.0;
  EXPECT_NEAR((TrackVelocity(prev, prev.tip_W + Vec3(0.0, 0.001, 0.0), 1.05, p) - Vec3(0.0, 0.02, 0.0)).norm(), 0.0, 1e-12);
  // Not later, or a non-finite tip: the previous velocity.
  EXPECT_EQ(TrackVelocity(prev, prev.tip_W, 1.0, p), prev.tip_velocity_W);
  EXPECT_EQ(TrackVelocity(prev, Vec3::Constant(NAN), 1.05, p), prev.tip_velocity_W);
  // The innovation margin: the distance from the previous tip moved on by its velocity, times
  // the gain, at most max_growth_m; none for a bad stamp or tip.
  p.track_innovation_gain = 1.0;
  p.tracks.max_growth_m = 0.01;
  const Vec3 predicted = prev.tip_W + prev.tip_velocity_W * 0.05;
  EXPECT_NEAR(InnovationMargin(prev, predicted + Vec3(0.0, 0.003, 0.004), 1.05, p), 0.005, 1e-12);
  EXPECT_NEAR(InnovationMargin(prev, predicted, 1.05, p), 0.0, 1e-12);
  EXPECT_NEAR(InnovationMargin(prev, predicted + Vec3(0.05, 0.0, 0.0), 1.05, p), 0.01, 1e-12);
  EXPECT_EQ(InnovationMargin(prev, predicted, 1.0, p), 0.0);
  EXPECT_EQ(InnovationMargin(prev, Vec3::Constant(NAN), 1.05, p), 0.0);
  p.track_innovation_gain = 0.0;
  EXPECT_EQ(InnovationMargin(prev, predicted + Vec3(0.0, 0.003, 0.004), 1.05, p), 0.0);
  WorldModelParams bad;
  bad.track_velocity_time_constant_s = -0.1;
  const datasets::Scenario sc = datasets::DefaultScenario();
  datasets::SyntheticRenderer renderer(sc);
  EXPECT_THROW(WorldModel(renderer.calibration(), renderer.T_W_C(), bad), ConfigError);
  bad = WorldModelParams{};
  bad.track_max_speed_mps = 0.0;
  EXPECT_THROW(WorldModel(renderer.calibration(), renderer.T_W_C(), bad), ConfigError);
  bad = WorldModelParams{};
  bad.track_innovation_gain = NAN;
  EXPECT_THROW(WorldModel(renderer.calibration(), renderer.T_W_C(), bad), ConfigError);
}

// The surgeon's instrument of the bladder scenario, tracked at 20 Hz, then hidden from the
// tracker (handed in as a known instrument, so its detections are not tracks: as when perception
// loses it behind the commanded tool) while the camera still sees it: its track is kept, lost,
// its capsule grown at lost_speed_mps, never dropped (the depth there is consistent with it).
// Then the instrument is taken out of the scene (rendered without it): the camera sees the
// tissue through where it was, and the track is dropped within a few frames.
TEST(WorldModel, ALostInstrumentIsKeptUntilTheCameraSeesThroughIt) {
  const datasets::Scenario sc = datasets::DefaultScenario();
  std::size_t surgeon = 0, commanded = 0;
  for (std::size_t i = 0; i < sc.instruments.size(); ++i) {
    (sc.instruments[i].name == sc.task.commanded_instrument ? commanded : surgeon) = i;
  }
  datasets::Scenario without = sc;
  without.instruments.erase(without.instruments.begin() + static_cast<std::ptrdiff_t>(surgeon));
  datasets::SyntheticRenderer renderer(sc), empty(without);
  // The true rod (trocar → tip, W) of scenario instrument `i` in frame `f`.
  const auto rod = [&](const datasets::StereoFrame& f, std::size_t i) {
    for (const datasets::InstrumentPose& ip : f.instruments) {
      if (ip.label == kLabelFirstInstrument + static_cast<int>(i)) {
        return Capsule{{renderer.T_W_C() * ip.rcm_C, renderer.T_W_C() * ip.tip_C}, ip.radius_m};
      }
    }
    ADD_FAILURE() << "instrument " << i << " not in frame " << f.index;
    return FarRod();
  };
  const WorldModelParams wp = Params(sc);
  WorldModel m(renderer.calibration(), renderer.T_W_C(), wp);
  WorldMailbox mb;
  const double t0 = 5.0, dt = 0.05;  // the surgeon's instrument in view, 1.3–1.7 cm from the commanded tip
  int k = 0;
  for (; k < 12; ++k) {
    const datasets::StereoFrame f = renderer.Render(k, t0 + k * dt);
    m.Process(f.left, f.right, f.stamp_s, rod(f, commanded), &mb);
  }
  ASSERT_EQ(mb.Latest()->instruments.size(), 1u) << "the surgeon's instrument is tracked";
  const int id = mb.Latest()->instruments[0].id;
  const double measured_radius = mb.Latest()->instruments[0].radius_m;
  const double last_seen = mb.Latest()->instruments[0].stamp_s;
  // Hidden from the tracker for 1 s.
  for (int j = 0; j < 20; ++j, ++k) {
    const double t = t0 + k * dt;
    const datasets::StereoFrame f = renderer.Render(k, t);
    const std::vector<Capsule> known{rod(f, surgeon)};
    const WorldModelReport r = m.Process(f.left, f.right, t, rod(f, commanded), &mb, known);
    ASSERT_EQ(mb.Latest()->instruments.size(), 1u) << "kept at " << t;
    const mapping::InstrumentTrack& tr = mb.Latest()->instruments[0];
    EXPECT_EQ(tr.id, id);
    EXPECT_TRUE(r.dropped_tracks.empty()) << t;
    const double unseen = t - last_seen;
    if (unseen > wp.tracks.timeout_s) {
      EXPECT_EQ(r.lost_tracks, 1) << t;
      EXPECT_NEAR(tr.lost_s, unseen, 1e-9);
      EXPECT_NEAR(tr.radius_m, measured_radius + std::min(wp.tracks.lost_speed_mps * unseen, wp.tracks.max_growth_m), 1e-9);
    }
  }
  // Gone: the tissue is seen through its rod.
  int dropped_at = -1;
  for (int j = 0; j < 6 && dropped_at < 0; ++j, ++k) {
    const double t = t0 + k * dt;
    const datasets::StereoFrame f = empty.Render(k, t);
    const WorldModelReport r = m.Process(f.left, f.right, t, rod(f, commanded < surgeon ? commanded : commanded - 1), &mb);
    if (!r.dropped_tracks.empty()) {
      EXPECT_EQ(r.dropped_tracks[0], id);
      dropped_at = j;
    }
  }
  EXPECT_GE(dropped_at, 0) << "never seen through";
  EXPECT_TRUE(mb.Latest()->instruments.empty());
}

// The organised cloud of a depth image through the pinhole K = [300 0 160; 0 300 128; 0 0 1] of the
// SeeRod tests (SeeRod reads z and, for the ignored capsules, the point).
cv::Mat CloudOfDepth(const cv::Mat& z) {
  cv::Mat pts(z.size(), CV_32FC3);
  for (int r = 0; r < z.rows; ++r) {
    for (int u = 0; u < z.cols; ++u) {
      const float d = z.at<float>(r, u);
      pts.at<cv::Vec3f>(r, u) = cv::Vec3f(static_cast<float>((u - 160.0) / 300.0 * d), static_cast<float>((r - 128.0) / 300.0 * d), d);
    }
  }
  return pts;
}

// SeeRod against a fronto-parallel plane at a known depth (pinhole and distorted cameras): a rod
// in front of it is seen through, one in it is consistent, one behind it is hidden; points outside
// the image or behind the camera are not counted.
TEST(WorldModel, SeeRodClassifiesAgainstTheDepthImage) {
  CameraIntrinsics cam;
  cam.K << 300.0, 0.0, 160.0, 0.0, 300.0, 128.0, 0.0, 0.0, 1.0;
  const auto cloud = [](const cv::Mat& z) { return CloudOfDepth(z); };
  for (const bool distorted : {false, true}) {
    cam.distortion = distorted ? std::vector<double>{-0.2, 0.05, 0.001, -0.001, 0.0} : std::vector<double>{};
    const cv::Mat plane_z(256, 320, CV_32F, cv::Scalar(0.08f));
    const cv::Mat plane = cloud(plane_z);
    const Pose3 T_W_C = Pose3::Identity();
    // A 2 cm rod across the middle of the view, 1 mm radius; samples every 4 mm: 6 points.
    const auto rod = [](double z) { return Capsule{{Vec3(-0.01, 0.0, z), Vec3(0.01, 0.0, z)}, 0.001}; };
    RodVisibility v = SeeRod(rod(0.05), plane, cam, T_W_C, 0.004, 0.003, 0.0);
    EXPECT_EQ(v.in_view, 6);
    EXPECT_EQ(v.seen_through, 6);
    v = SeeRod(rod(0.081), plane, cam, T_W_C, 0.004, 0.003, 0.0);
    EXPECT_EQ(v.consistent, 6);
    v = SeeRod(rod(0.1), plane, cam, T_W_C, 0.004, 0.003, 0.0);
    EXPECT_EQ(v.hidden, 6);
    // Unknown depth is not counted; nor are points behind the camera or out of the image.
    cv::Mat holes = plane.clone();
    holes.setTo(cv::Scalar::all(NAN));
    EXPECT_EQ(SeeRod(rod(0.05), holes, cam, T_W_C, 0.004, 0.003, 0.0).in_view, 0);
    EXPECT_EQ(SeeRod({{Vec3(0, 0, -0.05), Vec3(0, 0, -0.02)}, 0.001}, plane, cam, T_W_C, 0.004, 0.003, 0.0).in_view, 0);
    EXPECT_EQ(SeeRod({{Vec3(1.0, 0, 0.05), Vec3(1.02, 0, 0.05)}, 0.001}, plane, cam, T_W_C, 0.004, 0.003, 0.0).in_view, 0);
    if (distorted) continue;
    // An instrument 4 mm beside the rod (a band at the rod's depth, rows above it): within a 6 mm
    // lateral tolerance it makes every point consistent; 10 mm beside it does not.
    for (const double offset : {0.004, 0.010}) {
      cv::Mat beside_z = plane_z.clone();
      const int row = static_cast<int>(std::lround(128.0 - 300.0 * offset / 0.05));
      beside_z.rowRange(row - 6, row + 7).setTo(0.05f);
      const RodVisibility b = SeeRod(rod(0.05), cloud(beside_z), cam, T_W_C, 0.004, 0.003, 0.006);
      EXPECT_EQ(offset < 0.006 ? b.consistent : b.seen_through, 6) << offset;
    }
    // The rod's place taken by the commanded tool (a surface at the rod's depth): consistent,
    // unless the commanded tool is ignored; then the plane behind shows through round it.
    cv::Mat tool_z = plane_z.clone();
    tool_z.rowRange(120, 137).setTo(0.05f);
    const Capsule tool{{Vec3(-0.05, 0.0, 0.05), Vec3(0.05, 0.0, 0.05)}, 0.0015};
    EXPECT_EQ(SeeRod(rod(0.05), cloud(tool_z), cam, T_W_C, 0.004, 0.003, 0.006).consistent, 6);
    EXPECT_EQ(SeeRod(rod(0.05), cloud(tool_z), cam, T_W_C, 0.004, 0.003, 0.006, std::span(&tool, 1)).seen_through, 6);
  }
}

// SightingEndHidden against a fronto-parallel plane 8 cm away: a shaft ending 5 cm from the camera
// in the middle of the view with nothing in front of its continuation is seen whole; its
// continuation behind a nearer band (an occluder, 4 cm away) or out of the image, or over unknown
// depth, is hidden. Then a shaft ending 1.2 cm before the image's right border, pointing there:
// hidden at once (the probe leaves the image) — and pointing away from the border, seen whole.
TEST(WorldModel, ASightingsEndIsHiddenWhereItsContinuationIsNotSeenThrough) {
  CameraIntrinsics cam;
  cam.K << 300.0, 0.0, 160.0, 0.0, 300.0, 128.0, 0.0, 0.0, 1.0;
  const auto cloud = [](const cv::Mat& z) { return CloudOfDepth(z); };
  const WorldModelParams p;
  const Pose3 T_W_C = Pose3::Identity();
  const cv::Mat plane_z(256, 320, CV_32F, cv::Scalar(0.08f));
  const Vec3 end(0.0, 0.0, 0.05), along_x(1.0, 0.0, 0.0);
  EXPECT_FALSE(SightingEndHidden(end, along_x, cloud(plane_z), cam, T_W_C, p));
  // An occluder over the continuation (columns from 1 cm past the end, at 4 cm: nearer).
  cv::Mat occluded = plane_z.clone();
  const int from = static_cast<int>(std::lround(160.0 + 300.0 * 0.01 / 0.05));
  occluded.colRange(from, 320).setTo(0.04f);
  EXPECT_TRUE(SightingEndHidden(end, along_x, cloud(occluded), cam, T_W_C, p));
  // Something behind the shaft's depth there (tissue 2 cm further): still seen through.
  cv::Mat behind = plane_z.clone();
  behind.colRange(from, 320).setTo(0.07f);
  EXPECT_FALSE(SightingEndHidden(end, along_x, cloud(behind), cam, T_W_C, p));
  // Unknown depth over the continuation: not seen through.
  cv::Mat unknown = plane_z.clone();
  unknown.colRange(from, 320).setTo(NAN);
  EXPECT_TRUE(SightingEndHidden(end, along_x, cloud(unknown), cam, T_W_C, p));
  // Near the border: the image ends 160 / 300 × 5 cm = 2.67 cm right of the axis.
  const Vec3 near_border(0.0147, 0.0, 0.05);
  EXPECT_TRUE(SightingEndHidden(near_border, along_x, cloud(plane_z), cam, T_W_C, p));
  EXPECT_FALSE(SightingEndHidden(near_border, -along_x, cloud(plane_z), cam, T_W_C, p));
  // A degenerate direction says nothing: hidden.
  EXPECT_TRUE(SightingEndHidden(end, Vec3::Zero(), cloud(plane_z), cam, T_W_C, p));
}

// CarryHiddenTip over 2,000 seeded cases: a partial sighting ends up on its own measured axis
// (its rcm and direction kept) as far along as the deeper of its visible end and the held tip,
// plus the growth the time allows (lost_speed_mps × the time since the tip was seen, at most
// partial_max_extension_m), and records the last whole tip and its time; a carried tip is kept
// with its own time, whatever the rcm estimate did since (it slides along the line); a whole
// sighting is left as it was.
TEST(WorldModel, APartialSightingKeepsTheTipOfTheLastWholeOne) {
  std::mt19937 rng(20261218);
  std::uniform_real_distribution<double> U(-1.0, 1.0), depth(0.05, 0.2), dt(0.0, 0.5);
  const WorldModelParams p;
  int carried = 0, left = 0;
  for (int k = 0; k < 2000; ++k) {
    const Vec3 trocar(0.1 * U(rng), 0.1 * U(rng), 0.1 + 0.05 * U(rng));
    const Vec3 u = Vec3(U(rng), U(rng), U(rng)).normalized();
    mapping::InstrumentTrack held, fresh;
    held.stamp_s = 3.0;
    held.rcm_W = trocar;
    fresh.rcm_W = trocar + u * (0.03 * U(rng));  // the estimate slid along the line
    const double d_held = depth(rng), d_seen = depth(rng);
    const Vec3 whole_tip = trocar + u * d_held;
    const bool carry_state = k % 3 == 0;
    held.tip_W = whole_tip;
    if (carry_state) {
      held.tip_hidden = true;
      held.hidden_tip_W = whole_tip;
      held.hidden_since_s = 2.5;
      held.tip_W = trocar + u * (d_held + 0.004);  // its extended tip
    }
    fresh.stamp_s = held.stamp_s + dt(rng);
    fresh.tip_W = fresh.rcm_W + u * d_seen;
    const bool partial = k % 5 != 0;
    mapping::InstrumentTrack out = fresh;
    CarryHiddenTip(held, partial, fresh.stamp_s, p, &out);
    const double along = (whole_tip - fresh.rcm_W).dot(u);
    const double since = carry_state ? 2.5 : held.stamp_s;
    if (partial) {
      ++carried;
      const double reach = std::max(along, d_seen);
      const double grown = std::min(p.tracks.lost_speed_mps * (fresh.stamp_s - since), p.partial_max_extension_m);
      EXPECT_NEAR((out.tip_W - (fresh.rcm_W + u * (reach + grown))).norm(), 0.0, 1e-12) << k;
      EXPECT_TRUE(out.tip_hidden);
      EXPECT_NEAR((out.hidden_tip_W - whole_tip).norm(), 0.0, 1e-15) << k;
      EXPECT_EQ(out.hidden_since_s, since);
      EXPECT_EQ(out.rcm_W, fresh.rcm_W);
    } else {
      ++left;
      EXPECT_EQ(out.tip_W, fresh.tip_W) << k;
      EXPECT_FALSE(out.tip_hidden);
    }
  }
  EXPECT_GT(carried, 1500);
  EXPECT_GT(left, 300);
}

// The surgeon's instrument of the bladder scenario pivots about its trocar at constant insertion
// from a pose A seen whole (1 s) to a pose B whose tip end is hidden (a 0.75 s move, at most
// 8 cm/s, then held 0.7 s): the nearest such pair on a sphere of insertion round the trocar
// (12–20 cm), with a fifth of the shaft still in view at B, both tips above the tissue and 5 cm or
// more from the lens (searched through the renderer's own camera). `what`: "out of view" (B's
// last 1.5 cm beyond the image border) or "behind the tool" (its last 1 cm behind the commanded
// rod in the image, the rod 8 mm across; the tool held at its t = 3 s pose, half way along its
// approach, and the shaft 5 mm or more from it). Returns, of the frames at B, how many have the
// true tip inside a track.
struct HiddenTipRun {
  int checked = 0, covered = 0;
  double move_m = 0.0;
};
HiddenTipRun RunHiddenTip(const std::string& what) {
  datasets::Scenario sc = datasets::DefaultScenario();
  std::size_t surgeon = 0, commanded = 0;
  for (std::size_t i = 0; i < sc.instruments.size(); ++i) {
    (sc.instruments[i].name == sc.task.commanded_instrument ? commanded : surgeon) = i;
  }
  auto& cmd = sc.instruments[commanded];
  const Vec3 cmd_tip(0.0245, -0.013, 0.048);  // half way along its approach (t = 3 s)
  const bool behind = what == "behind the tool";
  if (behind) cmd.keys = {{0.0, cmd_tip, 0.0}};  // else the scenario's own approach
  const Capsule rod_W{{cmd.trocar_W, cmd_tip}, cmd.shaft_radius_m};
  datasets::SyntheticRenderer probe(sc);
  const StereoCalibration& cal = probe.calibration();
  const Pose3 T_C_W = probe.T_W_C().inverse();
  const Vec3 eye_W = probe.T_W_C().translation();
  const auto pixel = [&](const Vec3& p_W) {
    const Vec3 p = T_C_W * p_W;
    return Vec3(cal.left.K(0, 0) * p.x() / p.z() + cal.left.K(0, 2), cal.left.K(1, 1) * p.y() / p.z() + cal.left.K(1, 2), p.z());
  };
  const auto outside_by = [&](const Vec3& p_W) {  // pixels beyond the nearest border (< 0: inside)
    const Vec3 px = pixel(p_W);
    if (px.z() <= 0.01) return 1e9;
    return std::max({-px.x(), px.x() - cal.width, -px.y(), px.y() - cal.height});
  };
  const auto behind_rod = [&](const Vec3& p_W) {  // the line of sight meets the commanded rod first
    for (int k = 1; k < 100; ++k) {
      const Vec3 y = eye_W + (p_W - eye_W) * (k / 100.0);
      if ((ClosestPointOnSegment(rod_W.axis, y) - y).norm() < rod_W.radius_m) return true;
    }
    return false;
  };
  const double tail_m = behind ? 0.01 : 0.015;  // a rod 8 mm across hides ~1 cm of a crossing shaft
  const auto hidden = [&](const Vec3& p) { return behind ? outside_by(p) < 0.0 && behind_rod(p) : outside_by(p) >= 0.0; };
  const Vec3 trocar = sc.instruments[surgeon].trocar_W;
  const double r = sc.instruments[surgeon].shaft_radius_m;
  std::optional<Vec3> A, B;
  for (double depth = 0.12; depth <= 0.2001; depth += 0.01) {
    std::vector<Vec3> whole, partial;
    for (int i = 0; i <= 90; ++i) {
      for (int j = 0; j < 180; ++j) {
        const double th = i * M_PI / 90.0, ph = j * M_PI / 90.0;
        const Vec3 tip = trocar + depth * Vec3(std::sin(th) * std::cos(ph), std::sin(th) * std::sin(ph), std::cos(th));
        if (tip.z() < 0.03 || pixel(tip).z() < 0.05 || (behind && Distance({{trocar, tip}, r}, rod_W).distance_m < 0.005)) continue;
        int seen = 0, last_seen = -1;
        for (int k = 0; k <= 50; ++k) {
          const Vec3 q = trocar + (tip - trocar) * (k / 50.0);
          if (outside_by(q) < 0.0 && !(behind && behind_rod(q))) ++seen, last_seen = k;
        }
        if (outside_by(tip) < -60.0 && last_seen == 50) whole.push_back(tip);
        bool tail_hidden = true;
        for (int k = 0; k <= 5; ++k) tail_hidden = tail_hidden && hidden(tip + (trocar - tip).normalized() * (tail_m * k / 5.0));
        if (tail_hidden && seen >= 10) partial.push_back(tip);
      }
    }
    for (const Vec3& a : whole) {
      for (const Vec3& b : partial) {
        if (!A || (b - a).norm() < (*B - *A).norm()) A = a, B = b;
      }
    }
  }
  HiddenTipRun run;
  if (!A || !B) {
    ADD_FAILURE() << "no pair of poses for " << what;
    return run;
  }
  run.move_m = (*B - *A).norm();
  EXPECT_LT(run.move_m, 0.06) << what;
  std::printf("[tip %s] from (%.4f %.4f %.4f) to (%.4f %.4f %.4f), %.1f cm\n", what.c_str(), A->x(), A->y(), A->z(), B->x(), B->y(),
              B->z(), 100.0 * run.move_m);
  sc.instruments[surgeon].keys = {{0.0, *A, 0.3}, {1.0, *A, 0.3}, {1.75, *B, 0.3}, {3.0, *B, 0.3}};
  datasets::SyntheticRenderer renderer(sc);
  WorldModel m(renderer.calibration(), renderer.T_W_C(), Params(sc));
  WorldMailbox mb;
  const auto gap_of = [](const Capsule& c, const Vec3& p) { return Distance(c, Capsule{{p, p}, 0.0}).distance_m; };
  for (int k = 0; k < 50; ++k) {  // 2.5 s at 20 Hz
    const datasets::StereoFrame f = renderer.Render(k, 0.05 * k);
    Vec3 tip_surgeon = Vec3::Zero();
    Capsule rod_commanded = rod_W;
    for (const datasets::InstrumentPose& ip : f.instruments) {
      const Capsule c{{renderer.T_W_C() * ip.rcm_C, renderer.T_W_C() * ip.tip_C}, ip.radius_m};
      if (ip.label == kLabelFirstInstrument + static_cast<int>(surgeon)) tip_surgeon = c.axis.b;
      if (ip.label == kLabelFirstInstrument + static_cast<int>(commanded)) rod_commanded = c;
    }
    m.Process(f.left, f.right, f.stamp_s, rod_commanded, &mb);
    double gap = INFINITY;
    for (const mapping::InstrumentTrack& tr : mb.Latest()->instruments) gap = std::min(gap, gap_of(tr.capsule(), tip_surgeon));
    if (k == 19) {
      EXPECT_LE(gap, 0.0) << what << ": the whole sighting reaches the tip";
    }
    if (k < 36) continue;  // from the first frame at B (1.75 s) on
    ++run.checked;
    run.covered += gap <= 0.0;
  }
  std::printf("[tip %s] the true tip inside a track in %d of %d frames\n", what.c_str(), run.covered, run.checked);
  return run;
}

// Out of view, the commanded tool on its scenario approach. Here the fit's ends come out swapped,
// and the trocar tracker's estimate of the near-still shaft lies at its visible end: taken for the
// trocar (without WorldModelParams::min_trocar_behind_base_m), the track was a few-millimetre
// capsule there and covered the tip in none of the 14 frames.
TEST(WorldModel, AnInstrumentWhoseTipLeavesTheViewStaysCovered) {
  const HiddenTipRun run = RunHiddenTip("out of view");
  EXPECT_EQ(run.checked, 14);
  EXPECT_EQ(run.covered, run.checked);
}

// Behind the commanded tool, held still half way along its approach: the partial sighting keeps
// the tip of the whole one (without CarryHiddenTip: covered in none of the 14 frames, the track
// ending at the tool's silhouette 5 mm short of the true tip).
TEST(WorldModel, AnInstrumentWhoseTipPassesBehindTheToolStaysCovered) {
  const HiddenTipRun run = RunHiddenTip("behind the tool");
  EXPECT_EQ(run.checked, 14);
  EXPECT_EQ(run.covered, run.checked);
}

// Ghost voxels (issue 21): an occupied voxel whose centre lies more than one voxel plus half its
// diagonal in front of every true surface within one voxel of its line of sight (the rendered
// ground-truth depth of that frame, over the voxel's footprint in the image widened by a voxel on
// each side). Voxels outside the view or where the truth has no depth are not assessed. And the
// map's completeness: of the true tissue surface (every 4th pixel of tissue in the truth), the
// fraction with an occupied voxel within one voxel (the 27 around its point).
// The ray of pixel (r, c) of a pinhole camera K in its frame C, scaled to z = 1.
Vec3 RayOfPixel(const Mat3& K, int r, int c) { return {(c - K(0, 2)) / K(0, 0), (r - K(1, 2)) / K(1, 1), 1.0}; }

struct MapAgainstTruth {
  long assessed = 0, ghosts = 0, surface = 0, covered = 0;
  [[nodiscard]] double ghost_fraction() const { return double(ghosts) / double(std::max(1L, assessed)); }
  [[nodiscard]] double completeness() const { return double(covered) / double(std::max(1L, surface)); }
};

MapAgainstTruth CompareWithTruth(const mapping::TissueMap& map, const datasets::StereoFrame& f, const Mat3& K,
                                 const Pose3& T_W_C) {
  MapAgainstTruth m;
  const double res = map.resolution_m();
  const Pose3 T_C_W = T_W_C.inverse();
  const cv::Mat& gt = f.depth_m;
  for (const mapping::VoxelBox& b : map.OccupiedVoxels()) {
    const Vec3 p = T_C_W * b.centre_W;
    if (!(p.z() > 0.0)) continue;
    const double u = K(0, 0) * p.x() / p.z() + K(0, 2), v = K(1, 1) * p.y() / p.z() + K(1, 2);
    const int h = static_cast<int>(std::ceil(K(0, 0) * res / p.z())) + 1;
    const int u0 = static_cast<int>(std::lround(u)), v0 = static_cast<int>(std::lround(v));
    if (u0 < 0 || v0 < 0 || u0 >= gt.cols || v0 >= gt.rows) continue;
    float nearest = INFINITY;
    for (int r = std::max(0, v0 - h); r <= std::min(gt.rows - 1, v0 + h); ++r)
      for (int c = std::max(0, u0 - h); c <= std::min(gt.cols - 1, u0 + h); ++c) {
        const float z = gt.at<float>(r, c);
        if (std::isfinite(z)) nearest = std::min(nearest, z);
      }
    if (!std::isfinite(nearest)) continue;
    ++m.assessed;
    const bool ghost = p.z() < nearest - (1.0 + 0.5 * std::sqrt(3.0)) * res;
    m.ghosts += ghost;
  }
  for (int r = 0; r < gt.rows; r += 4)
    for (int c = 0; c < gt.cols; c += 4) {
      const float z = gt.at<float>(r, c);
      if (f.labels.at<std::uint16_t>(r, c) < kLabelTissue || !std::isfinite(z)) continue;
      const Vec3 p_W = T_W_C * (double(z) * RayOfPixel(K, r, c));
      ++m.surface;
      bool hit = false;
      for (int dx = -1; dx <= 1 && !hit; ++dx)
        for (int dy = -1; dy <= 1 && !hit; ++dy)
          for (int dz = -1; dz <= 1 && !hit; ++dz) hit = map.IsOccupied(p_W + res * Vec3(dx, dy, dz));
      m.covered += hit;
    }
  return m;
}

// The measure itself: a map of the truth's own surface has no ghosts and (nearly) all of it;
// 200 voxels put 1–3 cm in front of that surface (where no nearer surface lies beside it) are 200
// ghosts.
TEST(WorldModel, GhostVoxelsAreCountedAgainstTheRenderedTruth) {
  const datasets::Scenario sc = datasets::DefaultScenario();
  datasets::SyntheticRenderer renderer(sc);
  const datasets::StereoFrame f = renderer.Render(0, 1.0);
  const Mat3& K = renderer.calibration().left.K;
  const Pose3& T_W_C = renderer.T_W_C();
  std::vector<Vec3> surface, ghosts;
  std::mt19937 rng(21);
  std::uniform_real_distribution<double> gap(0.01, 0.03);
  for (int r = 0; r < f.depth_m.rows; ++r)
    for (int c = 0; c < f.depth_m.cols; ++c) {
      const float z = f.depth_m.at<float>(r, c);
      if (!std::isfinite(z)) continue;
      const Vec3 ray = RayOfPixel(K, r, c);
      surface.push_back(T_W_C * (z * ray));
      // Ghosts on a 30-px grid (distinct voxels), 3 mm nearer than every surface within 32 px (a voxel's
      // centre projects up to f·½√3·res/z from its point, ~9 px at 5 cm, and the measure's window
      // reaches ~12 px beyond), inside the image.
      if (r % 30 != 2 || c % 30 != 2 || ghosts.size() >= 200) continue;
      if (r < 32 || c < 32 || r >= f.depth_m.rows - 32 || c >= f.depth_m.cols - 32) continue;
      double nearest = z;
      for (int dr = r - 32; dr <= r + 32; ++dr)
        for (int dc = c - 32; dc <= c + 32; ++dc)
          if (std::isfinite(f.depth_m.at<float>(dr, dc))) nearest = std::min(nearest, double(f.depth_m.at<float>(dr, dc)));
      const double g = gap(rng);
      if (nearest > z - g + 0.003) ghosts.push_back(T_W_C * ((z - g) * ray));
    }
  ASSERT_EQ(ghosts.size(), 200u);
  mapping::TissueMap map;
  map.MarkOccupied(surface);
  const MapAgainstTruth clean = CompareWithTruth(map, f, K, T_W_C);
  EXPECT_EQ(clean.ghosts, 0);
  EXPECT_GT(clean.completeness(), 0.99);
  map.MarkOccupied(ghosts);
  EXPECT_EQ(CompareWithTruth(map, f, K, T_W_C).ghosts, 200);
}

// The map's own part in the ghosts: fed the rendered truth's depth (tissue pixels, the default
// scenario's breathing, 100 frames at 20 Hz, the loops' map settings) it keeps no ghosts — what
// breathing leaves behind is carved within a frame or two — and the whole surface; fed the truth
// with independent relative depth noise it thickens in front of the surface, steeply in the noise:
// σ 0.5 % of depth (0.85 mm at the wall's 17 cm, most of the view) leaves ghosts on ≤ 0.5 % of
// its voxels, 1 % on several per cent (a 1 mm voxel is finer than such depth). Every 20 frames.
TEST(WorldModel, TheMapOfTheTrueDepthHasNoGhostsAndNoisyDepthThickensIt) {
  const datasets::Scenario sc = datasets::DefaultScenario();
  datasets::SyntheticRenderer renderer(sc);
  mapping::TissueMapParams mp;
  mp.occupancy_threshold = 0.75;
  const std::array<double, 3> sigma{0.0, 0.005, 0.01};
  std::vector<mapping::TissueMap> maps;
  for (std::size_t k = 0; k < sigma.size(); ++k) maps.emplace_back(mp);
  std::array<double, 3> worst{};
  std::mt19937 rng(2121);
  std::normal_distribution<double> noise(0.0, 1.0);
  const Mat3& K = renderer.calibration().left.K;
  for (int i = 0; i < 100; ++i) {
    const datasets::StereoFrame f = renderer.Render(i, i / sc.fps);
    for (std::size_t k = 0; k < sigma.size(); ++k) {
      std::vector<Vec3> points;
      for (int r = 0; r < f.depth_m.rows; ++r)
        for (int c = 0; c < f.depth_m.cols; ++c) {
          const float z = f.depth_m.at<float>(r, c);
          if (!std::isfinite(z) || f.labels.at<std::uint16_t>(r, c) < kLabelTissue) continue;
          const double zn = z * (1.0 + sigma[k] * noise(rng));
          points.push_back(renderer.T_W_C() * (zn * RayOfPixel(K, r, c)));
        }
      (void)maps[k].Integrate(points, {}, renderer.T_W_C().translation());
      if ((i + 1) % 20 != 0) continue;
      const MapAgainstTruth m = CompareWithTruth(maps[k], f, K, renderer.T_W_C());
      worst[k] = std::max(worst[k], m.ghost_fraction());
      if (sigma[k] == 0.0) {
        EXPECT_GT(m.completeness(), 0.99) << "frame " << i;
      }
    }
  }
  std::printf("[ghosts] the truth's depth into the map, worst over 100 frames: %.3f %% ghosts; with %.1f %% noise "
              "%.3f %%; with %.1f %% noise %.3f %%\n", 100 * worst[0], 100 * sigma[1], 100 * worst[1], 100 * sigma[2],
              100 * worst[2]);
  EXPECT_LE(worst[0], 0.0005);
  EXPECT_LE(worst[1], 0.005);
  EXPECT_GT(worst[2], worst[1]);
}

// Fusion over frames (issue 21): 100 rendered frames of the bladder scenario at 20 Hz with every
// degradation of a real endoscope (specular highlights, vignetting, defocus, a right-camera gain,
// smoke) through the world model at the loops' settings (640 px, two hits to occupy); every 20
// frames the map against that frame's truth. The target is 0.5 % ghosts; measured at
// 320 px / 2 mm and 640 px / 1 mm: 8.0 / 9.3 % before the pixel-locking correction, 4.7 / 6.6 %
// with it, 3.8 / 6.5 % with confidence-weighted hits as well (docs/mapping.md, "Ghost voxels"):
// the wall's depth error, about 1.5 % at 17 cm, is beyond what the map absorbs (the test above).
// Regression bounds above these figures.
TEST(WorldModel, FusedMapGhostVoxelsUnderDegradations) {
  datasets::Scenario sc = datasets::DefaultScenario();
  sc.endoscope.degradations = {4.0, 0.4, 1.0, Vec3(0.8, 0.9, 1.1), 2.0, 0.6};
  datasets::SyntheticRenderer renderer(sc);
  struct Setting {
    const char* name;
    int width_px;
    double voxel_m, max_ghosts;
  };
  // The live loops' resolution (320 px, 2 mm: docs/control.md) and offline's (640 px, 1 mm), with
  // the pixel-locking correction and the confidence-weighted hits (every loop's front end:
  // runtime::FrontEndOptions::refined_depth).
  for (const Setting& st : {Setting{"320 px", 320, 0.002, 0.05}, Setting{"640 px", 640, 0.001, 0.08}}) {
    WorldModelParams wp;
    wp.depth.rectifier.working_width_px = st.width_px;
    wp.map.resolution_m = st.voxel_m;
    wp.map.occupancy_threshold = 0.75;
    wp.scene.view_origin_W = sc.instruments[0].trocar_W;
    WorldModel wm(renderer.calibration(), renderer.T_W_C(), wp);
    WorldMailbox mb;
    double worst_ghosts = 0.0, least_complete = 1.0;
    for (int i = 0; i < 100; ++i) {
      const datasets::StereoFrame f = renderer.Render(i, i / sc.fps);
      (void)wm.Process(f.left, f.right, f.stamp_s, FarRod(), &mb);
      if ((i + 1) % 20 != 0) continue;
      const MapAgainstTruth m = CompareWithTruth(wm.tissue_map(), f, renderer.calibration().left.K, renderer.T_W_C());
      worst_ghosts = std::max(worst_ghosts, m.ghost_fraction());
      least_complete = std::min(least_complete, m.completeness());
    }
    std::printf("[ghosts] %s, %.0f mm voxels, 100 degraded frames: ghosts on at most %.3f %% of the occupied "
                "voxels, surface completeness at least %.1f %%\n", st.name, 1e3 * st.voxel_m,
                100.0 * worst_ghosts, 100.0 * least_complete);
    EXPECT_LE(worst_ghosts, st.max_ghosts) << st.name;
    EXPECT_GE(least_complete, 0.9) << st.name;
  }
}

}  // namespace
}  // namespace trocar::control

namespace trocar::control {
namespace {

// Case (property, 3,000 seeded random sightings around random rods): a sighting whose whole
// visible axis lies within contact distance of the commanded rod (r_cmd + r_det + tolerance,
// measured by sampling the sighting) is the commanded tool whatever its fitted direction (up to
// 0.5 rad off); one lying alongside within commanded_distance_m but more than commanded_angle_rad
// off, farther than contact, is another instrument; so is one with an end beyond
// commanded_distance_m + r_cmd.
// An overlapping sighting where another instrument's track ends stays another instrument.
TEST(WorldModel, ASightingOverlappingTheCommandedRodIsTheCommandedTool) {
  std::mt19937 rng(4242);
  std::uniform_real_distribution<double> unit(-1.0, 1.0), u01(0.0, 1.0);
  const WorldModelParams p;
  int overlap = 0, beside = 0, far = 0;
  for (int i = 0; i < 3000; ++i) {
    const Capsule rod = RandomRod(rng);
    const Vec3 rcm = rod.axis.a, tip = rod.axis.b;
    const Vec3 u = (tip - rcm).normalized();
    const Vec3 across = u.unitOrthogonal();
    const Vec3 across2 = u.cross(across);
    const double r_det = 0.002 + 0.002 * u01(rng);
    const double contact = rod.radius_m + r_det + p.commanded_overlap_tolerance_m;
    // A visible piece of 1.5–5 cm ending 0–3 cm behind the tip, tilted about its middle.
    const double len = 0.015 + 0.035 * u01(rng), back = 0.03 * u01(rng);
    const Vec3 mid = tip - (back + 0.5 * len) * u;
    const int kind = i % 3;
    const double tilt = kind == 1 ? p.commanded_angle_rad + 0.02 + 0.3 * u01(rng) : 0.5 * u01(rng);
    const double phi = 2 * M_PI * u01(rng);
    const Vec3 side = std::cos(phi) * across + std::sin(phi) * across2;
    const Vec3 dir = (std::cos(tilt) * u + std::sin(tilt) * side.cross(u).normalized()).normalized();
    double offset = 0.0;
    if (kind == 0) offset = std::max(0.0, contact - 0.5 * len * std::sin(tilt)) * u01(rng);  // the ends stay within contact
    if (kind == 1) offset = contact + 0.001 + (p.commanded_distance_m - contact) * u01(rng);
    if (kind == 2) offset = p.commanded_distance_m + rod.radius_m + 0.001 + 0.02 * u01(rng);
    const Vec3 c = mid + offset * side;
    const ShaftSighting s{c + 0.5 * len * dir, c - 0.5 * len * dir, dir, r_det};
    const double d_tip = SampledDistance(rod.axis, s.tip_W), d_base = SampledDistance(rod.axis, s.base_W);
    const double worst = std::max(d_tip, d_base);
    const bool commanded = IsCommandedOrKnown(s, rod, {}, p);
    SCOPED_TRACE(testing::Message() << "case " << i << " kind " << kind << " worst " << worst << " tilt " << tilt);
    if (worst <= contact - 1e-6) {
      ++overlap;
      EXPECT_TRUE(commanded);
      // ... unless another instrument's track ends there: one drifting into the shaft stays an
      // obstacle (unless it also lies along the rod, where the angle test takes it for the tool).
      mapping::InstrumentTrack track;
      track.tip_W = s.tip_W + 0.5 * p.commanded_distance_m * side;
      if (tilt > p.commanded_angle_rad) {
        EXPECT_FALSE(IsCommandedOrKnown(s, rod, {}, p, std::span<const mapping::InstrumentTrack>(&track, 1)));
      }
    } else if (kind == 1 && worst > contact + 1e-6 && tilt > p.commanded_angle_rad) {
      // Beside the tool, its axis measurably not the tool's: the angle to the rod is the tilt,
      // whatever the offset (the offset is perpendicular to both).
      ++beside;
      EXPECT_FALSE(commanded);
    } else if (worst > p.commanded_distance_m + rod.radius_m + 1e-6) {
      ++far;
      EXPECT_FALSE(commanded);
    }
  }
  EXPECT_GT(overlap, 500);
  EXPECT_GT(beside, 300);
  EXPECT_GT(far, 500);
}

// Case (property, 1,000 seeded sightings): a fit along the commanded rod (within
// commanded_angle_rad) whose tip end reaches past the rod's kinematic tip, by up to the
// segmenter's tip extension (it takes in metal pixels that far beyond a shaft: the tool's wrist
// and jaws, or an instrument's beside them), is the commanded tool, lying within
// commanded_distance_m of the rod so extended; unless another instrument's track ends where it
// was seen. One reaching farther than the extension plus commanded_distance_m + r is not.
TEST(WorldModel, AFitAlongTheRodReachingPastItsTipIsTheCommandedTool) {
  std::mt19937 rng(777);
  std::uniform_real_distribution<double> unit(-1.0, 1.0), u01(0.0, 1.0);
  const WorldModelParams p;
  const double ext = p.segmentation.tip_extension_m;
  int within = 0, beyond = 0;
  for (int i = 0; i < 1000; ++i) {
    const Capsule rod = RandomRod(rng);
    const Vec3 rcm = rod.axis.a, tip = rod.axis.b;
    const Vec3 u = (tip - rcm).normalized();
    const Vec3 side = u.unitOrthogonal();
    const double tilt = 0.9 * p.commanded_angle_rad * u01(rng);
    const Vec3 dir = (std::cos(tilt) * u + std::sin(tilt) * side).normalized();
    // From 3 cm behind the tip along the tilted direction to `past` beyond it (along u).
    const bool far = i % 2 == 1;
    const double past = far ? ext + p.commanded_distance_m + rod.radius_m + 0.002 + 0.02 * u01(rng) : ext * u01(rng);
    const Vec3 base = tip - 0.03 * u;
    const Vec3 end = base + dir * ((0.03 + past) / std::cos(tilt));
    const ShaftSighting s{end, base, dir, 0.003};
    // The oracle: the ends' sampled distances from the rod extended by the tip extension.
    const Segment reach{rcm, tip + ext * u};
    const double worst = std::max(SampledDistance(reach, s.tip_W), SampledDistance(reach, s.base_W));
    SCOPED_TRACE(testing::Message() << "case " << i << " past " << past << " tilt " << tilt << " worst " << worst);
    if (!far && worst <= p.commanded_distance_m + rod.radius_m - 1e-6) {
      ++within;
      EXPECT_TRUE(IsCommandedOrKnown(s, rod, {}, p));
      mapping::InstrumentTrack track;  // another instrument's tip where this fit ends
      track.tip_W = s.tip_W + 0.5 * p.commanded_distance_m * side;
      if (SampledDistance(rod.axis, s.tip_W) > rod.radius_m + s.radius_m + p.commanded_overlap_tolerance_m &&
          SampledDistance(rod.axis, s.tip_W) > p.commanded_distance_m + rod.radius_m) {
        EXPECT_FALSE(IsCommandedOrKnown(s, rod, {}, p, std::span<const mapping::InstrumentTrack>(&track, 1)));
      }
    } else if (far) {
      ++beyond;
      EXPECT_GT(worst, p.commanded_distance_m + rod.radius_m);
      EXPECT_FALSE(IsCommandedOrKnown(s, rod, {}, p));
    }
  }
  EXPECT_GT(within, 400);
  EXPECT_EQ(beyond, 500);
}

}  // namespace
}  // namespace trocar::control
