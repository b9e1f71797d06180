#include "trocar/runtime/motion_quality.hpp"

#include <algorithm>
#include <cmath>

namespace trocar::runtime {
namespace {

using control::TaskState;
using control::TrajectorySample;

// The samples of the moving task: from the first non-Idle sample on, finite positions only.
std::vector<TrajectorySample> Moving(const std::vector<TrajectorySample>& s) {
  std::vector<TrajectorySample> out;
  bool started = false;
  for (const TrajectorySample& x : s) {
    started = started || x.state != TaskState::kIdle;
    if (started && x.tip_W.allFinite()) out.push_back(x);
  }
  return out;
}

}  // namespace

DerivativePeaks MeasureDerivatives(const std::vector<TrajectorySample>& all) {
  const std::vector<TrajectorySample> s = Moving(all);
  DerivativePeaks d;
  const std::size_t n = s.size();
  for (std::size_t k = 1; k < n; ++k) d.path_m += (s[k].tip_W - s[k - 1].tip_W).norm();
  // Velocities at the midpoints of consecutive samples, accelerations between those, jerks between
  // accelerations: every difference at the samples' own spacing (the 20 Hz measurements are
  // stamped by the arm).
  std::vector<Vec3> v, a;
  std::vector<double> tv, ta;
  for (std::size_t k = 1; k < n; ++k) {
    const double dt = s[k].t_s - s[k - 1].t_s;
    if (!(dt > 0.0)) continue;
    v.push_back((s[k].tip_W - s[k - 1].tip_W) / dt);
    tv.push_back(0.5 * (s[k].t_s + s[k - 1].t_s));
    d.speed_mps = std::max(d.speed_mps, v.back().norm());
  }
  for (std::size_t k = 1; k < v.size(); ++k) {
    const double dt = tv[k] - tv[k - 1];
    a.push_back((v[k] - v[k - 1]) / dt);
    ta.push_back(0.5 * (tv[k] + tv[k - 1]));
    d.acceleration_mps2 = std::max(d.acceleration_mps2, a.back().norm());
  }
  for (std::size_t k = 1; k < a.size(); ++k) {
    d.jerk_mps3 = std::max(d.jerk_mps3, ((a[k] - a[k - 1]) / (ta[k] - ta[k - 1])).norm());
  }
  return d;
}

MotionQuality MeasureMotion(const std::vector<TrajectorySample>& planned, const std::vector<TrajectorySample>& executed,
                            const Vec3& start_W, const Vec3& approach_W, const Vec3& push_W, const Vec3& safe_W) {
  MotionQuality q;
  q.nominal_path_m = (approach_W - start_W).norm() + 2.0 * (push_W - approach_W).norm() + (safe_W - approach_W).norm();
  q.reference = MeasureDerivatives(planned);
  q.executed = MeasureDerivatives(executed);
  if (q.nominal_path_m > 0.0) {
    q.reference_path_ratio = q.reference.path_m / q.nominal_path_m;
    q.executed_path_ratio = q.executed.path_m / q.nominal_path_m;
  }
  const std::vector<TrajectorySample> s = Moving(planned);
  for (std::size_t k = 1; k < s.size(); ++k) {
    const double dt = s[k].t_s - s[k - 1].t_s;
    if (!(dt > 0.0)) continue;
    q.time_in_state_s[static_cast<std::size_t>(s[k].state)] += dt;
    if (control::IsContactState(s[k].state)) {
      q.contact_peak_speed_mps = std::max(q.contact_peak_speed_mps, (s[k].tip_W - s[k - 1].tip_W).norm() / dt);
    }
  }
  // Chatter: mean velocities over consecutive 50 ms windows.
  constexpr double kWindowS = 0.05, kMinSpeed = 0.002;
  int reversals = 0;
  Vec3 previous = Vec3::Zero();
  bool have_previous = false;
  std::size_t i = 0;
  while (i + 1 < s.size()) {
    std::size_t j = i + 1;
    while (j + 1 < s.size() && s[j].t_s - s[i].t_s < kWindowS) ++j;
    const double dt = s[j].t_s - s[i].t_s;
    if (dt > 0.0) {
      const Vec3 v = (s[j].tip_W - s[i].tip_W) / dt;
      if (v.norm() > kMinSpeed) {
        if (have_previous && v.dot(previous) < 0.0) ++reversals;
        previous = v;
        have_previous = true;
      }
    }
    i = j;
  }
  const double moving_s = s.size() > 1 ? s.back().t_s - s.front().t_s : 0.0;
  q.chatter_per_s = moving_s > 0.0 ? reversals / moving_s : 0.0;
  return q;
}

}  // namespace trocar::runtime
