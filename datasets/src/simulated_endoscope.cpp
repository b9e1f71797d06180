#include "trocar/datasets/simulated_endoscope.hpp"

#include <algorithm>
#include <cmath>

#include "trocar/common/labels.hpp"
#include "trocar/common/segment.hpp"
#include "trocar/common/status.hpp"

namespace trocar::datasets {
namespace {

// True surface gap between the commanded tool's capsules and the tissue triangles (exact
// segment–triangle distances; a triangle whose first vertex is farther than the best gap plus
// its longest edge cannot be nearer).
double TissueGap(const std::vector<Capsule>& tool, const std::vector<SyntheticRenderer::LabelledTriangle>& tris) {
  double best = INFINITY;
  for (const Capsule& c : tool) {
    double best_axis = INFINITY;
    for (const auto& t : tris) {
      const double edge = std::max({(t.b - t.a).norm(), (t.c - t.b).norm(), (t.a - t.c).norm()});
      if ((ClosestPointOnSegment(c.axis, t.a) - t.a).norm() - edge > best_axis) continue;
      best_axis = std::min(best_axis, SegmentTriangleDistance(c.axis, t.a, t.b, t.c));
    }
    best = std::min(best, best_axis - c.radius_m);
  }
  return best;
}

}  // namespace

std::size_t CommandedIndex(const Scenario& sc, const std::string& who) {
  for (std::size_t i = 0; i < sc.instruments.size(); ++i) {
    if (sc.instruments[i].name == sc.task.commanded_instrument) return i;
  }
  throw ConfigError(who + ": task.commanded_instrument: '" + sc.task.commanded_instrument + "' names no instrument");
}

Scenario RenderedScenario(Scenario sc, int w, const std::optional<Vec3>& goal_W) {
  if (goal_W) sc.task.goal_W = *goal_W;
  if (w <= 0) throw ConfigError("endoscope width: " + std::to_string(w) + " px, must be > 0");
  if (w != sc.endoscope.width) {
    sc.endoscope.height = static_cast<int>(std::lround(double(sc.endoscope.height) * w / sc.endoscope.width));
    sc.endoscope.width = w;
  }
  sc.Validate();
  return sc;
}

SimulatedEndoscope::SimulatedEndoscope(const Scenario& sc)
    : sc_(sc), ci_(CommandedIndex(sc, "scenario")), renderer_(sc) {}

Vec3 SimulatedEndoscope::first_tip_W() const { return renderer_.ScriptedStates(0.0)[ci_].tip_W; }

SimulatedEndoscope::Shot SimulatedEndoscope::Capture(long index, double t, const Vec3& tip, std::size_t ji,
                                                     const std::optional<Vec3>& jump_tip_W) {
  std::vector<InstrumentState> states = renderer_.ScriptedStates(t);
  states[ci_].tip_W = tip;
  states[ci_].wrist.reset();  // the arm keeps the wrist straight
  if (jump_tip_W && ji < states.size()) {
    states[ji].tip_W = *jump_tip_W;
    states[ji].wrist.reset();
  }
  Shot shot;
  shot.frame = renderer_.Render(index, t, &states);
  EndoscopeTruth& truth = shot.truth;
  truth.commanded_tip_W = tip;
  std::vector<Capsule> mine, others;
  for (const auto& cap : renderer_.Capsules()) {
    (cap.label == kLabelFirstInstrument + ci_ ? mine : others).push_back(cap.capsule);
  }
  for (std::size_t i = 0; i < states.size(); ++i) {
    if (i != ci_) truth.other_tips_W.push_back(states[i].tip_W);
  }
  for (const Capsule& a : mine) {
    for (const Capsule& b : others) truth.clearance_instruments_m = std::min(truth.clearance_instruments_m, Distance(a, b).distance_m);
  }
  std::vector<Capsule> inside;
  for (const Capsule& a : mine) {
    if (const auto clipped = ClipFromRcm(a, tool().trocar_W, kCannulaM)) inside.push_back(*clipped);
  }
  truth.clearance_tissue_m = TissueGap(inside, renderer_.Triangles());
  return shot;
}

}  // namespace trocar::datasets
