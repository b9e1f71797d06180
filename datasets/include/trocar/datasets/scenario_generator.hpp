#pragma once
// Random variants of a scenario for closed-loop benchmarks (`trocar sim scenarios`): where the goal
// lies on the target organ, the safe pose, organ sizes and positions, breathing, the sensor seed,
// and what the other instruments do around the commanded tool's paths. Deterministic in the seed
// (its own uniform variates from a 64-bit Mersenne Twister, not the standard library's
// distributions, whose output differs between library versions). docs/datasets.md.

#include <cstdint>
#include <string>
#include <vector>

#include "trocar/datasets/synthetic_scene.hpp"

namespace trocar::datasets {

/// Ranges of the perturbations (defaults: docs/datasets.md, "Generated scenarios").
struct ScenarioGeneratorParams {
  double goal_max_off_top_rad = 0.5236;   ///< Goal up to 30° of polar angle from the organ's top.
  double safe_max_offset_m = 0.012;       ///< Safe pose moved within a ball of this radius.
  double organ_scale = 0.12;              ///< Organ semi-axes scaled by 1 ± this (one factor per organ).
  double organ_shift_m = 0.004;           ///< Organ centres moved by up to this in x and y.
  double breathing_min = 0.5, breathing_max = 2.0;    ///< Breathing amplitude factor.
  double period_min_s = 3.0, period_max_s = 6.0;      ///< Breathing period.
  double instrument_max_speed_mps = 0.08;  ///< The other instruments' tips never move faster.
  double two_instruments_probability = 0.3;
  /// The commanded tool's rod from its trocar to the approach pose keeps this surface gap from every
  /// organ's mean surface plus that organ's relief and breathing amplitude (a goal it cannot reach
  /// straight through its trocar is drawn again). The approach pose lies approach_standoff_m above
  /// the goal or, where the rod is too close to an organ there, higher, up to
  /// max_approach_standoff_m: the closed loop's own rule (TaskControllerParams::approach_rod_gap_m,
  /// runtime's TaskParamsFor: the DS margin 2 mm + 6 mm of slack + a 2 mm voxel).
  double rod_gap_m = 0.010;
  double approach_standoff_m = 0.014;
  double max_approach_standoff_m = 0.03;
  /// The shaft (trocar → goal) arrives at most this far off the surface normal (the default
  /// scenario's goal: 68°; beyond about 80° the push would slide along the surface).
  double max_shaft_to_normal_rad = 1.3963;
};

/// One generated scene and what was drawn for it (one line each, for the file's header).
struct GeneratedScenario {
  Scenario scenario;
  std::vector<std::string> drawn;
};

/// Scene `index` of the family `seed` from `base` (its commanded instrument, target organ, other
/// instruments' trocars and endoscope kept). The same (base, seed, index) gives the same scene
/// whatever else is generated. Throws trocar::ConfigError when `base` has no target organ or
/// commanded instrument, or no admissible goal is found on the organ.
[[nodiscard]] GeneratedScenario GenerateScenario(const Scenario& base, std::uint64_t seed, int index,
                                                 const ScenarioGeneratorParams& params = {});

}  // namespace trocar::datasets
