#pragma once
// The scenario's endoscope as a closed loop's camera: the synthetic scene rendered with the
// commanded instrument wherever its arm says it is, and the true clearances of that instant.

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "trocar/common/types.hpp"
#include "trocar/datasets/synthetic_scene.hpp"

namespace trocar::datasets {

/// The index of the scenario's commanded instrument (task.commanded_instrument). Throws
/// ConfigError naming `who` when it names none.
std::size_t CommandedIndex(const Scenario& sc, const std::string& who);

/// The scenario as a closed loop renders it: the endoscope at `width` px (its height scaled), the
/// task's goal overridden by `goal_W` if given; validated (throws ConfigError naming the field).
Scenario RenderedScenario(Scenario sc, int width, const std::optional<Vec3>& goal_W = std::nullopt);

/// What the simulator knows of one rendered instant (W).
struct EndoscopeTruth {
  Vec3 commanded_tip_W = Vec3::Zero();
  std::vector<Vec3> other_tips_W;
  /// True surface gap, commanded tool ↔ the other instruments (capsules) [m].
  double clearance_instruments_m = INFINITY;
  /// True surface gap, commanded tool outside its cannula (kCannulaM) ↔ the tissue triangles [m].
  double clearance_tissue_m = INFINITY;
};

/// Renders the scenario with the commanded instrument at the arm's measured tip (its wrist
/// straight) and measures the true clearances of that instant. `sc` as rendered (its endoscope
/// size set).
class SimulatedEndoscope {
 public:
  /// Throws ConfigError when the scenario's commanded instrument names no instrument.
  explicit SimulatedEndoscope(const Scenario& sc);
  struct Shot {
    StereoFrame frame;
    EndoscopeTruth truth;
  };
  /// Frame `index` at time `t_s` (the scenario's scripted motion) with the commanded tip at
  /// `commanded_tip_W`; `jump_tip_W` (if given) overrides instrument `jump_index`'s tip.
  Shot Capture(long index, double t_s, const Vec3& commanded_tip_W, std::size_t jump_index = SIZE_MAX,
               const std::optional<Vec3>& jump_tip_W = std::nullopt);
  [[nodiscard]] const SyntheticRenderer& renderer() const { return renderer_; }
  [[nodiscard]] const Scenario& scenario() const { return sc_; }
  [[nodiscard]] std::size_t commanded() const { return ci_; }
  [[nodiscard]] const InstrumentSpec& tool() const { return sc_.instruments[ci_]; }
  /// The commanded instrument's first tip (its scripted tip at t = 0).
  [[nodiscard]] Vec3 first_tip_W() const;

 private:
  Scenario sc_;
  std::size_t ci_ = 0;
  SyntheticRenderer renderer_;
};

}  // namespace trocar::datasets
