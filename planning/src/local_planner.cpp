#include "trocar/planning/local_planner.hpp"

#include <algorithm>
#include <cmath>

#include "trocar/common/assert.hpp"

namespace trocar::planning {

LocalPlanner::LocalPlanner(const LocalPlannerParams& params) : params_(params), ds_(params.ds) {
  if (params.jerk_limits) shaper_.emplace(*params.jerk_limits);
  TROCAR_PARAM_UNLESS(params.min_segment_duration_s > 0.0 && std::isfinite(params.min_segment_duration_s),
                      "LocalPlannerParams.min_segment_duration_s", params.min_segment_duration_s, "must be > 0");
  if (const auto& e = params.retract_escape) {
    TROCAR_PARAM_UNLESS(e->stall_s > 0.0 && std::isfinite(e->stall_s), "RetractEscape.stall_s", e->stall_s, "must be > 0");
    TROCAR_PARAM_UNLESS(e->stall_progress_m > 0.0 && std::isfinite(e->stall_progress_m), "RetractEscape.stall_progress_m",
                        e->stall_progress_m, "must be > 0");
    TROCAR_PARAM_UNLESS(e->stall_distance_m >= 0.0 && std::isfinite(e->stall_distance_m), "RetractEscape.stall_distance_m",
                        e->stall_distance_m, "must be >= 0");
    TROCAR_PARAM_UNLESS(e->min_insertion_m > 0.0 && std::isfinite(e->min_insertion_m), "RetractEscape.min_insertion_m",
                        e->min_insertion_m, "must be > 0");
    TROCAR_PARAM_UNLESS(e->retract_speed_mps > 0.0 && std::isfinite(e->retract_speed_mps), "RetractEscape.retract_speed_mps",
                        e->retract_speed_mps, "must be > 0");
    TROCAR_PARAM_UNLESS(e->path_clearance_m >= 0.0 && std::isfinite(e->path_clearance_m), "RetractEscape.path_clearance_m",
                        e->path_clearance_m, "must be >= 0");
  }
}

void LocalPlanner::Reset(double t_s, const Vec3& tip, const Vec3& nominal_velocity,
                         const ControlPointTarget& target) noexcept {
  t_ = t_s;
  tip_ = tip;
  target_ = target;
  escape_ = Escape::kNone;
  RestartProgress();
  Rebuild(nominal_velocity);
}

void LocalPlanner::SetTarget(const ControlPointTarget& target) noexcept {
  const Vec3 v = segment_.Velocity(t_);
  target_ = target;
  if (escape_ != Escape::kNone) {
    escape_ = Escape::kNone;
    RestartProgress();
  }
  Rebuild(v);
}

bool LocalPlanner::StraightPathClear(const Vec3& rcm, const Vec3& from, const Vec3& to,
                                     std::span<const DsObstacle> obstacles, double clearance_m) const noexcept {
  const DsParams& P = params_.ds;
  const int n = std::max(1, static_cast<int>(std::ceil((to - from).norm() / 0.001)));
  for (int i = 0; i <= n; ++i) {
    const Vec3 tip = from + (to - from) * (static_cast<double>(i) / n);
    for (const DsObstacle& o : obstacles) {
      // Beyond Γ = 1 (eq. (10): the axes the radii plus the margin apart) by the clearance.
      const CapsuleDistance cd = Distance({{rcm, tip}, P.tool_radius_m}, o.capsule);
      if (!(cd.axes.distance_m() > P.tool_radius_m + o.capsule.radius_m + P.safety_margin_m + clearance_m)) return false;
    }
  }
  return true;
}

void LocalPlanner::Unstall(const Vec3& rcm, std::span<const DsObstacle> obstacles) noexcept {
  const LocalPlannerParams::RetractEscape& e = *params_.retract_escape;
  const auto go_to = [&](const Vec3& p) {
    target_ = {t_ + std::max(params_.min_segment_duration_s, (p - tip_).norm() / e.retract_speed_mps), p, Vec3::Zero()};
    Rebuild(Vec3::Zero());
  };
  if (escape_ == Escape::kRetracting || escape_ == Escape::kPivoting) {
    if ((tip_ - target_.position).norm() <= 0.5 * e.stall_progress_m) {
      const bool retracted = escape_ == Escape::kRetracting;
      escape_ = retracted ? Escape::kPivoting : Escape::kInserting;
      RestartProgress();
      go_to(retracted ? pivot_to_ : resume_.position);
      return;
    }
  }
  const ControlPointTarget& goal = escape_ == Escape::kNone ? target_ : resume_;
  if (escape_ == Escape::kInserting && (tip_ - goal.position).norm() <= e.stall_distance_m) {  // back on course
    escape_ = Escape::kNone;
    target_ = resume_;
    RestartProgress();
    return;
  }
  // Progress towards what the tip steers to now (a manoeuvre's waypoint, or the control point).
  const double d = (tip_ - target_.position).norm();
  if (d < best_distance_m_ - e.stall_progress_m) {
    best_distance_m_ = d;
    best_at_s_ = t_;
    return;
  }
  if (t_ < target_.time_s || d <= 0.5 * e.stall_progress_m || (escape_ == Escape::kNone && d <= e.stall_distance_m) ||
      t_ - best_at_s_ < e.stall_s) {
    return;
  }
  // Stalled (on the way in too): withdraw along the shaft to insertion l, pivot at that insertion
  // to the control point's direction, insert along it. The deepest l whose pivot and insertion
  // paths are clear.
  const Vec3 axis = tip_ - rcm, to_goal = goal.position - rcm;
  const double length = axis.norm(), goal_length = to_goal.norm();
  best_at_s_ = t_;  // nothing clears it now: look again after another stall_s
  if (!(length > e.min_insertion_m) || !(goal_length > e.min_insertion_m)) return;
  for (double l = std::min(length, goal_length) - 0.005; l >= e.min_insertion_m; l -= 0.005) {
    const Vec3 out = rcm + axis * (l / length), over = rcm + to_goal * (l / goal_length);
    if (!StraightPathClear(rcm, out, over, obstacles, e.path_clearance_m) ||
        !StraightPathClear(rcm, over, goal.position, obstacles, 0.0)) {  // the target's own rod: admissible is enough
      continue;
    }
    if (escape_ == Escape::kNone) resume_ = target_;
    escape_ = Escape::kRetracting;
    pivot_to_ = over;
    ++retractions_;
    go_to(out);
    return;
  }
}

void LocalPlanner::Rebuild(const Vec3& nominal_velocity) noexcept {
  const double t1 = std::max(target_.time_s, t_ + params_.min_segment_duration_s);
  // t1 > t_ by construction, so the constructor's check cannot fire.
  segment_ = HermiteSegment(t_, tip_, nominal_velocity, t1, target_.position, target_.velocity);
}

Status LocalPlanner::Step(const Vec3& rcm, std::span<const DsObstacle> obstacles, double dt_s,
                          DsOutput* out) noexcept {
  DsInput in;
  in.rcm = rcm;
  in.tip = tip_;
  in.desired_tip_velocity = segment_.Velocity(t_);
  in.obstacles = obstacles;
  in.dt_s = dt_s;
  in.shaper = shaper_ ? &*shaper_ : nullptr;
  const Vec3 v_before = shaper_ ? shaper_->velocity() : Vec3::Zero();
  const Status status = ds_.Update(in, out);
  if (status == Status::kInvalidInput) return status;
  const Vec3 nominal_next = segment_.Velocity(t_ + dt_s);
  t_ += dt_s;
  tip_ = out->next_tip;
  if (depth_limit_) {
    const double depth = (limit_point_ - tip_).dot(limit_normal_);
    if (depth > limit_depth_m_) {
      tip_ += (depth - limit_depth_m_) * limit_normal_;
      if (shaper_) shaper_->Override((tip_ - in.tip) / dt_s, v_before, dt_s);  // the velocity that was realised
    }
  }
  Rebuild(nominal_next);
  if (params_.retract_escape) Unstall(rcm, obstacles);
  return status;
}

void LocalPlanner::SetDepthLimit(const Vec3& surface_point, const Vec3& outward_normal, double max_depth_m) noexcept {
  const double n = outward_normal.norm();
  if (!(n > 0.0) || !std::isfinite(max_depth_m)) return;  // no limit from a degenerate plane
  depth_limit_ = true;
  limit_point_ = surface_point;
  limit_normal_ = outward_normal / n;
  limit_depth_m_ = max_depth_m;
}

}  // namespace trocar::planning
