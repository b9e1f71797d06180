// The world model's state: exported after a frame and imported into a fresh model, the next frames
// give what the original gives (maps, scenes, tracks); the commanded tool is recognised by its
// trocar alone.
#include "trocar/control/world_model.hpp"

#include <gtest/gtest.h>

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
