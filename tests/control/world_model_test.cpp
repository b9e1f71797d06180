// The world model's state: exported after a frame and imported into a fresh model, the next frames
// give what the original gives (maps, scenes, tracks); the commanded tool is recognised by its
// trocar alone.
#include "trocar/control/world_model.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "trocar/common/labels.hpp"
#include "trocar/datasets/synthetic_scene.hpp"

namespace trocar::control {
namespace {

WorldModelParams Params(const datasets::Scenario& sc) {
  WorldModelParams wp;
  wp.depth.rectifier.working_width_px = 320;
  wp.depth.check_every_n_frames = 2;  // the self-check's schedule is part of the state
  wp.map.occupancy_threshold = 0.75;
  wp.scene.view_origin_W = sc.instruments[0].trocar_W;
  return wp;
}

// A rod nowhere near any instrument: only the trocar rule can recognise the commanded tool.
Capsule FarRod() { return {{Vec3(1, 1, 1), Vec3(1.1, 1, 1)}, 0.004}; }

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

// In the bladder scenario the segmentation finds the surgeon's instrument (the assistant's stays
// too close to the tissue to separate): named as the commanded tool by its trocar alone, every one
// of its detections is dropped; another trocar (the assistant's, 7–10 cm off its axis) drops none.
TEST(WorldModel, RecognisesTheCommandedToolByItsTrocar) {
  const datasets::Scenario sc = datasets::DefaultScenario();
  datasets::SyntheticRenderer renderer(sc);
  Vec3 surgeon = Vec3::Zero(), assistant = Vec3::Zero();
  for (const auto& ins : sc.instruments) (ins.name == sc.task.commanded_instrument ? assistant : surgeon) = ins.trocar_W;
  WorldModelParams named = Params(sc), other = Params(sc), none = Params(sc);
  named.commanded_trocar_W = surgeon;
  other.commanded_trocar_W = assistant;
  const auto& calib = renderer.calibration();
  WorldModel a(calib, renderer.T_W_C(), named), b(calib, renderer.T_W_C(), other), c(calib, renderer.T_W_C(), none);
  WorldMailbox ma, mb, mc;
  int dropped = 0, detected = 0;
  for (int i = 0; i < 12; ++i) {
    const datasets::StereoFrame f = renderer.Render(i, 1.0 * i);
    const WorldModelReport ra = a.Process(f.left, f.right, f.stamp_s, FarRod(), &ma);
    const WorldModelReport rb = b.Process(f.left, f.right, f.stamp_s, FarRod(), &mb);
    const WorldModelReport rc = c.Process(f.left, f.right, f.stamp_s, FarRod(), &mc);
    EXPECT_EQ(rb.commanded_detected, 0) << i;
    EXPECT_EQ(rc.commanded_detected, 0) << i;
    EXPECT_EQ(ra.commanded_detected, ra.instruments_detected) << i;
    EXPECT_TRUE(ma.Latest()->instruments.empty()) << i;
    EXPECT_EQ(mb.Latest()->instruments.size(), mc.Latest()->instruments.size()) << i;
    dropped += ra.commanded_detected;
    detected += rc.instruments_detected;
  }
  EXPECT_GE(detected, 6);  // the surgeon's instrument is in most frames
  EXPECT_EQ(dropped, detected);
}

}  // namespace
}  // namespace trocar::control

namespace trocar::control {
namespace {

// Distance from p to segment ab, by dense sampling (the oracle of the classification test).
double SampledDistance(const Segment& s, const Vec3& p) {
  double best = INFINITY;
  for (int i = 0; i <= 2000; ++i) best = std::min(best, (s.a + (s.b - s.a) * (i / 2000.0) - p).norm());
  return best;
}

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
    const Vec3 rcm(0.1 * unit(rng), 0.1 * unit(rng), 0.1);
    const Vec3 tip = rcm + Vec3(0.05 * unit(rng), 0.05 * unit(rng), -0.12 - 0.04 * u01(rng));
    const Capsule rod{{rcm, tip}, 0.0025};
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

}  // namespace
}  // namespace trocar::control
