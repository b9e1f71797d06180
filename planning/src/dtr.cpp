#include "trocar/planning/dtr.hpp"

#include <algorithm>
#include <cmath>

#include "trocar/common/assert.hpp"
#include "trocar/mapping/depth_map.hpp"

namespace trocar::planning {

// ---- initial cubic ----

InitialCubic::InitialCubic(const Vec3& tip, const TrajectoryGoal& goal, const Vec3& start_dir) {
  const Vec3 G = goal.position_W;
  const double L = (G - tip).norm();
  TROCAR_THROW_UNLESS(L > 0.0, "the tip is at the goal: tip=", tip.transpose());
  TROCAR_THROW_UNLESS(goal.arrival_direction_W.norm() > 0.0, "zero arrival direction");
  const Vec3 T = L * goal.arrival_direction_W.normalized();  // p'(1)
  c_[0] = tip;
  if (goal.on_surface) {
    // p(1) = G, p'(1) = T, p''(1) = 2 c2 + 6 c3 = 0  ⇒  c2 = −3 c3, c1 = T + 3 c3, c3 = (G − tip) − T.
    c_[3] = (G - tip) - T;
    c_[2] = -3.0 * c_[3];
    c_[1] = T + 3.0 * c_[3];
  } else {
    const Vec3 S = start_dir.norm() > 0.0 ? Vec3(L * start_dir.normalized()) : Vec3(G - tip);
    c_[1] = S;
    c_[2] = 3.0 * (G - tip) - 2.0 * S - T;
    c_[3] = 2.0 * (tip - G) + S + T;
  }
}

Vec3 InitialCubic::Position(double t) const { return c_[0] + t * (c_[1] + t * (c_[2] + t * c_[3])); }
Vec3 InitialCubic::Derivative(double t) const { return c_[1] + t * (2.0 * c_[2] + 3.0 * t * c_[3]); }
Vec3 InitialCubic::SecondDerivative(double t) const { return 2.0 * c_[2] + 6.0 * t * c_[3]; }

namespace {
constexpr int kArcSamples = 4096;
}

double InitialCubic::Length() const {
  double L = 0.0;
  Vec3 prev = Position(0.0);
  for (int i = 1; i <= kArcSamples; ++i) {
    const Vec3 p = Position(static_cast<double>(i) / kArcSamples);
    L += (p - prev).norm();
    prev = p;
  }
  return L;
}

std::size_t InitialCubic::EquallySpacedInto(double spacing, std::vector<double>* s, std::vector<Vec3>* out,
                                            std::size_t max_points) const {
  TROCAR_THROW_UNLESS(spacing > 0.0, "cp spacing=", spacing);
  s->assign(kArcSamples + 1, 0.0);
  Vec3 prev = Position(0.0);
  for (int i = 1; i <= kArcSamples; ++i) {
    const Vec3 p = Position(static_cast<double>(i) / kArcSamples);
    (*s)[static_cast<std::size_t>(i)] = (*s)[static_cast<std::size_t>(i - 1)] + (p - prev).norm();
    prev = p;
  }
  const double L = s->back();
  const int n = std::max(2, static_cast<int>(std::ceil(L / spacing)));
  const auto count = static_cast<std::size_t>(n) + 1;
  if (count > max_points) return count;
  out->clear();
  for (int k = 0; k <= n; ++k) {
    const double target = L * k / n;
    const auto it = std::lower_bound(s->begin(), s->end(), target);
    // lower_bound may return end() when rounding puts the target a hair past the total length.
    const auto i = static_cast<std::size_t>(
        std::clamp<std::ptrdiff_t>(it - s->begin(), 1, static_cast<std::ptrdiff_t>(kArcSamples)));
    const double f = (target - (*s)[i - 1]) / std::max((*s)[i] - (*s)[i - 1], 1e-300);
    out->push_back(Position((static_cast<double>(i - 1) + std::clamp(f, 0.0, 1.0)) / kArcSamples));
  }
  out->front() = Position(0.0);
  out->back() = Position(1.0);
  return count;
}

std::vector<Vec3> InitialCubic::EquallySpaced(double spacing) const {
  std::vector<double> s;
  std::vector<Vec3> out;
  (void)EquallySpacedInto(spacing, &s, &out, static_cast<std::size_t>(-1));
  return out;
}

// ---- planner ----

void DtrParams::Validate() const {
  const DtrParams& p = *this;
  const auto nonneg = [](double v) { return v >= 0.0 && std::isfinite(v); };
  const auto positive = [](double v) { return v > 0.0 && std::isfinite(v); };
  TROCAR_PARAM_UNLESS(positive(p.cp_spacing_m), "DtrParams.cp_spacing_m", p.cp_spacing_m, "must be > 0");
  TROCAR_PARAM_UNLESS(nonneg(p.tool_radius_m), "DtrParams.tool_radius_m", p.tool_radius_m, "must be >= 0");
  TROCAR_PARAM_UNLESS(nonneg(p.safety_margin_m), "DtrParams.safety_margin_m", p.safety_margin_m, "must be >= 0");
  TROCAR_PARAM_UNLESS(positive(p.influence_m), "DtrParams.influence_m", p.influence_m, "must be > 0");
  TROCAR_PARAM_UNLESS(nonneg(p.k_repulsion), "DtrParams.k_repulsion", p.k_repulsion, "must be >= 0");
  TROCAR_PARAM_UNLESS(nonneg(p.k_origin), "DtrParams.k_origin", p.k_origin, "must be >= 0");
  TROCAR_PARAM_UNLESS(nonneg(p.k_neighbour), "DtrParams.k_neighbour", p.k_neighbour, "must be >= 0");
  TROCAR_PARAM_UNLESS(nonneg(p.k_rcm), "DtrParams.k_rcm", p.k_rcm, "must be >= 0");
  TROCAR_PARAM_UNLESS(nonneg(p.damping), "DtrParams.damping", p.damping, "must be >= 0");
  TROCAR_PARAM_UNLESS(positive(p.max_cp_speed_mps), "DtrParams.max_cp_speed_mps", p.max_cp_speed_mps, "must be > 0");
  TROCAR_PARAM_UNLESS(positive(p.max_force), "DtrParams.max_force", p.max_force, "must be > 0");
  TROCAR_PARAM_UNLESS(p.window_half_rows >= 0 && p.window_half_rows <= 64, "DtrParams.window_half_rows",
                      p.window_half_rows, "must be in [0, 64]");
  TROCAR_PARAM_UNLESS(p.window_half_cols >= 0 && p.window_half_cols <= 64, "DtrParams.window_half_cols",
                      p.window_half_cols, "must be in [0, 64]");
  TROCAR_PARAM_UNLESS(nonneg(p.emergency_horizon_s), "DtrParams.emergency_horizon_s", p.emergency_horizon_s,
                      "must be >= 0");
  TROCAR_PARAM_UNLESS(p.max_cps >= 3 && p.max_cps <= 100000, "DtrParams.max_cps", p.max_cps, "must be in [3, 100000]");
  TROCAR_PARAM_UNLESS(p.max_obstacles >= 1 && p.max_obstacles <= 100000, "DtrParams.max_obstacles", p.max_obstacles,
                      "must be in [1, 100000]");
}

DtrPlanner::DtrPlanner(const DtrParams& p) : params_(p) {
  p.Validate();
  for (auto* v : {&cps_, &original_, &velocity_, &repulsion_, &force_, &scratch_}) v->reserve(p.max_cps);
  arc_.reserve(kArcSamples + 1);
  risk_.reserve(p.max_cps * p.max_obstacles);
  window_.reserve(static_cast<std::size_t>((2 * p.window_half_rows + 1) * (2 * p.window_half_cols + 1)));
}

Status DtrPlanner::Plan(const Vec3& rcm, const Vec3& tip, const Vec3& start_dir,
                        const TrajectoryGoal& goal) {
  if (!((goal.position_W - tip).norm() > 0.0)) return Status::kInvalidInput;
  // Into the reserved buffers: planning a phase allocates nothing after construction.
  const std::size_t n = InitialCubic(tip, goal, start_dir).EquallySpacedInto(params_.cp_spacing_m, &arc_, &scratch_, params_.max_cps);
  if (n > params_.max_cps) return Status::kInvalidInput;
  rcm_ = rcm;
  goal_ = goal;
  cps_.assign(scratch_.begin(), scratch_.end());
  original_.assign(scratch_.begin(), scratch_.end());
  velocity_.assign(n, Vec3::Zero());
  repulsion_.assign(n, Vec3::Zero());
  force_.assign(n, Vec3::Zero());
  risk_.clear();
  have_risk_ = false;
  return Status::kOk;
}

Vec3 DtrPlanner::Gradient(std::size_t k) const {
  const std::size_t n = cps_.size();
  const Vec3 d = cps_[std::min(k + 1, n - 1)] - cps_[k == 0 ? 0 : k - 1];
  return d.norm() > 0.0 ? Vec3(d.normalized()) : Vec3(goal_.arrival_direction_W.normalized());
}

DtrStepReport DtrPlanner::Step(const Vec3& tip, std::span<const DtrObstacle> obstacles,
                               const mapping::DepthMap* dm, double dt) noexcept {
  DtrStepReport report;
  const std::size_t n = cps_.size();
  if (n < 2 || obstacles.size() > params_.max_obstacles || !(dt > 0.0) || !tip.allFinite()) {
    report.status = Status::kInvalidInput;
    return report;
  }
  const DtrParams& P = params_;
  cps_.front() = tip;
  original_.front() = tip;
  velocity_.front().setZero();

  UpdateCollisionRisk(obstacles, dt, &report);
  const std::size_t m = obstacles.size();

  // Forces on the inner CPs (unit masses).
  for (std::size_t k = 1; k + 1 < n; ++k) {
    const Vec3 g = Gradient(k);
    Vec3 rep = Vec3::Zero();
    for (std::size_t j = 0; j < m; ++j) {
      const CollisionRisk& r = risk_[k * m + j];
      const double gap = r.distance_m - P.safety_margin_m;
      if (gap >= P.influence_m) continue;
      const double ge = std::max(gap, 1e-4);  // bounded at and inside the margin
      const double mag = P.k_repulsion * (1.0 / ge - 1.0 / P.influence_m) / (ge * ge);
      rep -= mag * r.direction_W;  // away from the obstacle, along the minimum distance vector
    }
    rep -= rep.dot(g) * g;  // in the plane perpendicular to the gradient
    repulsion_[k] = rep;
    Vec3 f = rep;
    if (rep.squaredNorm() == 0.0) f += P.k_origin * (original_[k] - cps_[k]);
    // Coherence: follow the neighbour whose displacement from its original differs most.
    const Vec3 dk = cps_[k] - original_[k];
    const Vec3 dp = cps_[k - 1] - original_[k - 1], dn = cps_[k + 1] - original_[k + 1];
    const Vec3& far = (dp - dk).squaredNorm() >= (dn - dk).squaredNorm() ? dp : dn;
    f += P.k_neighbour * (far - dk);
    // Towards the RCM while the depth map says the CP is in collision.
    if (dm != nullptr && !dm->IsCollisionFree(cps_[k])) {
      const Vec3 to_rcm = rcm_ - cps_[k];
      if (to_rcm.norm() > 0.0) f += P.k_rcm * to_rcm.normalized();
      if (dm->Window(cps_[k], P.window_half_rows, P.window_half_cols, &window_)) {
        const double depth = (cps_[k] - rcm_).norm();
        if (std::all_of(window_.begin(), window_.end(), [&](float v) { return v <= depth; })) {
          report.status = Status::kNoSolution;
          report.blocked_cp = static_cast<int>(k);
        }
      }
    }
    const double fn = f.norm();
    if (fn > P.max_force) f *= P.max_force / fn;
    force_[k] = f;
  }
  // Semi-implicit Euler (see the class comment for its stability limits).
  for (std::size_t k = 1; k + 1 < n; ++k) {
    Vec3& v = velocity_[k];
    v = (1.0 - P.damping * dt) * v + dt * force_[k];
    const double vn = v.norm();
    if (vn > P.max_cp_speed_mps) v *= P.max_cp_speed_mps / vn;
    cps_[k] += dt * v;
  }
  if (report.status == Status::kOk && (report.min_clearance_m < 0.0 ||
                                       report.min_time_to_collision_s < P.emergency_horizon_s)) {
    report.status = Status::kEmergency;
  }
  return report;
}

void DtrPlanner::UpdateCollisionRisk(std::span<const DtrObstacle> obstacles, double dt,
                                     DtrStepReport* report) noexcept {
  // CR_ijk (§II-B): the tool rod from the RCM to CP k against every obstacle j (Lumelsky).
  const DtrParams& P = params_;
  const std::size_t n = cps_.size();
  const std::size_t m = obstacles.size();
  const bool history = have_risk_ && num_obstacles_ == m && risk_.size() == n * m;
  if (!history) risk_.resize(n * m);  // within the reserved capacity
  for (std::size_t k = 0; k < n; ++k) {
    for (std::size_t j = 0; j < m; ++j) {
      const CapsuleDistance cd = Distance({{rcm_, cps_[k]}, P.tool_radius_m}, obstacles[j].capsule);
      CollisionRisk& r = risk_[k * m + j];
      const double rate = history ? (cd.distance_m - r.distance_m) / dt : 0.0;
      r.distance_m = cd.distance_m;
      r.vector_W = cd.vector;
      r.direction_W = cd.direction;
      r.rate_mps = rate;
      r.time_to_collision_s = rate < 0.0 ? std::max(0.0, cd.distance_m) / -rate : INFINITY;
      if (k > 0) {  // CP 0 is the tip itself, the local planner's responsibility
        report->min_clearance_m = std::min(report->min_clearance_m, cd.distance_m);
        report->min_time_to_collision_s =
            std::min(report->min_time_to_collision_s, r.time_to_collision_s);
      }
    }
  }
  num_obstacles_ = m;
  have_risk_ = true;

}

void DtrPlanner::Spline(double t0, double dt_knot, double alpha, const Vec3& g0, const Vec3& gn,
                        std::vector<HermiteSegment>* segments) const {
  segments->clear();
  const std::size_t n = cps_.size();
  const auto velocity = [&](std::size_t i) -> Vec3 {
    if (i == 0) return g0;                                  // eq. (3): current gradient
    if (i + 1 == n) return gn;                              // eq. (3): goal gradient
    return alpha * (cps_[i + 1] - cps_[i - 1]);             // eq. (3): Catmull-Rom-like
  };
  for (std::size_t i = 0; i + 1 < n; ++i) {                // eqs. (1)–(2): one cubic per interval
    segments->emplace_back(t0 + static_cast<double>(i) * dt_knot, cps_[i], velocity(i),
                           t0 + static_cast<double>(i + 1) * dt_knot, cps_[i + 1], velocity(i + 1));
  }
}

}  // namespace trocar::planning
