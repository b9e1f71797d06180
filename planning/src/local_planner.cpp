#include "trocar/planning/local_planner.hpp"

#include <algorithm>
#include <cmath>

#include "trocar/common/assert.hpp"

namespace trocar::planning {

LocalPlanner::LocalPlanner(const LocalPlannerParams& params) : params_(params), ds_(params.ds) {
  if (params.jerk_limits) shaper_.emplace(*params.jerk_limits);
  TROCAR_PARAM_UNLESS(params.min_segment_duration_s > 0.0 && std::isfinite(params.min_segment_duration_s),
                      "LocalPlannerParams.min_segment_duration_s", params.min_segment_duration_s, "must be > 0");
}

void LocalPlanner::Reset(double t_s, const Vec3& tip, const Vec3& nominal_velocity,
                         const ControlPointTarget& target) noexcept {
  t_ = t_s;
  tip_ = tip;
  target_ = target;
  Rebuild(nominal_velocity);
}

void LocalPlanner::SetTarget(const ControlPointTarget& target) noexcept {
  const Vec3 v = segment_.Velocity(t_);
  target_ = target;
  Rebuild(v);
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
