// The default scenario: the paper's case study (§IV-D), the bladder-pushing phase of a robotic
// assisted radical prostatectomy. datasets/scenarios/bladder_pushing.yaml holds the same values
// (a test checks that they agree).
#include <cmath>

#include "trocar/datasets/synthetic_scene.hpp"

namespace trocar::datasets {
namespace {

/// The point where the ray from the wall's centre along `dir` meets the wall ellipsoid.
Vec3 OnWall(const OrganSpec& wall, const Vec3& dir) {
  const Vec3 d = dir.normalized();
  const double s = 1.0 / d.cwiseQuotient(wall.radii_m).norm();
  return wall.centre_W + s * d;
}

}  // namespace

Scenario DefaultScenario() {
  Scenario s;
  s.name = "bladder_pushing";
  s.seed = 7;
  s.fps = 20.0;
  s.breathing_period_s = 4.0;
  // World W: origin near the bladder dome, z anterior (towards the abdominal wall), y cranial.
  s.wall = {"abdominal_wall", Vec3(0.0, 0.0, 0.03), Vec3(0.13, 0.13, 0.12), Vec3(0.78, 0.42, 0.40), 0.004, 0.0015};
  s.organs = {
      {"bladder", Vec3(0.0, 0.0, -0.005), Vec3(0.032, 0.028, 0.024), Vec3(0.80, 0.50, 0.52), 0.0015, 0.0015},
      {"rectum", Vec3(-0.035, 0.05, -0.030), Vec3(0.028, 0.035, 0.022), Vec3(0.72, 0.36, 0.30), 0.002, 0.001},
      {"prostate_fat", Vec3(0.032, 0.05, -0.028), Vec3(0.026, 0.024, 0.020), Vec3(0.86, 0.72, 0.46), 0.002, 0.001},
      {"bowel", Vec3(0.0, 0.085, -0.01), Vec3(0.05, 0.03, 0.025), Vec3(0.82, 0.52, 0.45), 0.003, 0.002},
  };
  // Stereo endoscope through the umbilical port, 11 cm above the bladder dome, looking caudally down.
  s.endoscope.position_W = Vec3(0.0, -0.045, 0.10);
  s.endoscope.look_at_W = Vec3(0.0, 0.012, 0.0);
  s.endoscope.up_W = Vec3(0.0, 1.0, 0.0);
  s.endoscope.width = 640;
  s.endoscope.height = 512;

  // The goal on top of the bladder dome, and the task timings.
  const Vec3 goal(0.004, 0.004, 0.0194);
  s.task.commanded_instrument = "assistant";
  s.task.target_organ = "bladder";
  s.task.goal_W = goal;
  s.task.goal_normal_W = Vec3(0.0, 0.0, 1.0);
  s.task.push_depth_m = 0.008;
  s.task.hold_s = 2.0;
  s.task.safe_W = Vec3(0.045, -0.03, 0.065);
  s.task.appro_s = 6.0;
  s.task.push_s = 2.0;
  s.task.release_s = 2.0;
  s.task.depart_s = 6.0;

  // The assistant's (commanded) instrument through a right lateral port; scripted here along
  // the task (the closed loop replaces this script by the planner's motion).
  InstrumentSpec assistant;
  assistant.name = "assistant";
  assistant.trocar_W = OnWall(s.wall, Vec3(0.85, -0.45, 0.3));
  const Vec3 above = goal + 0.012 * s.task.goal_normal_W;
  const Vec3 pushed = goal - s.task.push_depth_m * s.task.goal_normal_W;
  assistant.keys = {{0.0, s.task.safe_W, 0.0},  {6.0, above, 0.0},  {7.0, goal, 0.0},    {8.0, pushed, 0.0},
                    {10.0, pushed, 0.0},        {12.0, above, 0.0}, {18.0, s.task.safe_W, 0.0}};
  // The surgeon's instrument through a left lateral port: crosses the assistant's path during the
  // approach, then follows it for a while (paper Figs. 5–8), then withdraws.
  InstrumentSpec surgeon;
  surgeon.name = "surgeon";
  surgeon.trocar_W = OnWall(s.wall, Vec3(-0.85, -0.4, 0.35));
  surgeon.keys = {{0.0, Vec3(-0.045, 0.01, 0.05), 0.4},  {2.5, Vec3(0.03, -0.012, 0.052), 0.2},
                  {4.0, Vec3(0.028, -0.002, 0.045), 0.0}, {6.0, Vec3(0.018, 0.0, 0.040), 0.3},
                  {9.0, Vec3(-0.02, 0.02, 0.05), 0.6},    {18.0, Vec3(-0.05, 0.02, 0.055), 0.2}};
  s.instruments = {assistant, surgeon};
  return s;
}

}  // namespace trocar::datasets
