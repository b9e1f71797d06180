#include "trocar/planning/ds_modulation.hpp"

#include <algorithm>
#include <array>
#include <cmath>

#include "trocar/common/assert.hpp"
#include "trocar/common/rcm.hpp"

namespace trocar::planning {
namespace {

// The barrier's half spaces a·v ≥ b on the tip velocity v, with the obstacle index they belong to.
struct HalfSpace {
  Vec3 a;
  double b;
};

constexpr int kMaxRelevant = 6;  // half spaces kept for the exact QP (the tightest ones)

bool Feasible(const Vec3& v, const HalfSpace* hs, int n) {
  for (int i = 0; i < n; ++i) {
    if (hs[i].a.dot(v) < hs[i].b - 1e-12 * (1.0 + std::abs(hs[i].b))) return false;
  }
  return true;
}

// argmin ‖v − v0‖² s.t. a_i·v ≥ b_i (i < n ≤ 6), in 3-D. The optimum is the projection of v0 onto
// the intersection of its active planes, and at most three independent planes are active in 3-D:
// enumerating the subsets of size 0..3 and keeping the closest feasible candidate is exact.
bool SolveBarrierQp(const Vec3& v0, const HalfSpace* hs, int n, Vec3* v_out) {
  if (Feasible(v0, hs, n)) {
    *v_out = v0;
    return true;
  }
  bool found = false;
  double best = INFINITY;
  const auto consider = [&](const Vec3& v) {
    const double cost = (v - v0).squaredNorm();
    if (cost < best && Feasible(v, hs, n)) {
      best = cost;
      *v_out = v;
      found = true;
    }
  };
  for (int i = 0; i < n; ++i) {
    const double aa = hs[i].a.squaredNorm();
    if (aa > 0.0) consider(v0 + (hs[i].b - hs[i].a.dot(v0)) / aa * hs[i].a);
  }
  for (int i = 0; i < n; ++i) {
    for (int j = i + 1; j < n; ++j) {
      Eigen::Matrix2d G;
      G << hs[i].a.dot(hs[i].a), hs[i].a.dot(hs[j].a), hs[j].a.dot(hs[i].a), hs[j].a.dot(hs[j].a);
      const double det = G.determinant();
      if (!(std::abs(det) > 1e-12 * G(0, 0) * G(1, 1))) continue;
      const Eigen::Vector2d r(hs[i].b - hs[i].a.dot(v0), hs[j].b - hs[j].a.dot(v0));
      const Eigen::Vector2d l = G.inverse() * r;
      consider(v0 + l(0) * hs[i].a + l(1) * hs[j].a);
    }
  }
  for (int i = 0; i < n; ++i) {
    for (int j = i + 1; j < n; ++j) {
      for (int k = j + 1; k < n; ++k) {
        Mat3 A;
        A.row(0) = hs[i].a.transpose();
        A.row(1) = hs[j].a.transpose();
        A.row(2) = hs[k].a.transpose();
        const double det = A.determinant();
        if (!(std::abs(det) > 1e-12 * A.row(0).norm() * A.row(1).norm() * A.row(2).norm())) continue;
        consider(A.inverse() * Vec3(hs[i].b, hs[j].b, hs[k].b));
      }
    }
  }
  return found;
}

// When the barrier cannot be met, the least violation: the smallest τ ≥ 0 for which
// a_i·v ≥ b_i − τ ‖a_i‖ is feasible (every half space relaxed by the same distance), found by
// bisection, and the QP solution there. v0 itself is feasible at τ = max_i (b_i − a_i·v0) / ‖a_i‖.
Vec3 SolveRelaxedBarrierQp(const Vec3& v0, const HalfSpace* hs, int n) {
  std::array<HalfSpace, kMaxRelevant> relaxed;
  double lo = 0.0, hi = 0.0;
  for (int i = 0; i < n; ++i) {
    const double an = hs[i].a.norm();
    if (an > 0.0) hi = std::max(hi, (hs[i].b - hs[i].a.dot(v0)) / an);
  }
  Vec3 best = v0, v;
  for (int it = 0; it < 40; ++it) {
    const double mid = 0.5 * (lo + hi);
    for (int i = 0; i < n; ++i) relaxed[static_cast<std::size_t>(i)] = {hs[i].a, hs[i].b - mid * hs[i].a.norm()};
    if (SolveBarrierQp(v0, relaxed.data(), n, &v)) {
      hi = mid;
      best = v;
    } else {
      lo = mid;
    }
  }
  return best;
}

// An orthonormal basis [n, e1, e2] of R³ with first column n (unit).
Mat3 OrthonormalFrame(const Vec3& n) {
  Mat3 E;
  E.col(0) = n;
  E.col(1) = AnyPerpendicular(n);
  E.col(2) = n.cross(E.col(1));
  return E;
}

}  // namespace

void DsParams::Validate() const {
  const DsParams& p = *this;
  TROCAR_PARAM_UNLESS(p.reactivity_rho > 0.0 && std::isfinite(p.reactivity_rho), "DsParams.reactivity_rho",
                      p.reactivity_rho, "must be > 0 and finite");
  TROCAR_PARAM_UNLESS(p.safety_margin_m >= 0.0 && std::isfinite(p.safety_margin_m), "DsParams.safety_margin_m",
                      p.safety_margin_m, "must be >= 0 and finite");
  TROCAR_PARAM_UNLESS(p.tool_radius_m >= 0.0 && std::isfinite(p.tool_radius_m), "DsParams.tool_radius_m",
                      p.tool_radius_m, "must be >= 0 and finite");
  TROCAR_PARAM_UNLESS(p.max_tip_speed_mps > 0.0 && std::isfinite(p.max_tip_speed_mps), "DsParams.max_tip_speed_mps",
                      p.max_tip_speed_mps, "must be > 0 and finite");
  TROCAR_PARAM_UNLESS(p.barrier_rate > 0.0 && p.barrier_rate <= 1.0, "DsParams.barrier_rate", p.barrier_rate,
                      "must be in (0, 1]");
  TROCAR_PARAM_UNLESS(p.barrier_buffer_m >= 0.0 && std::isfinite(p.barrier_buffer_m), "DsParams.barrier_buffer_m",
                      p.barrier_buffer_m, "must be >= 0 and finite");
  TROCAR_PARAM_UNLESS(p.barrier_headway_s >= 0.0 && std::isfinite(p.barrier_headway_s), "DsParams.barrier_headway_s",
                      p.barrier_headway_s, "must be >= 0 and finite");
  TROCAR_PARAM_UNLESS(p.escape_speed_mps > 0.0 && p.escape_speed_mps <= p.max_tip_speed_mps,
                      "DsParams.escape_speed_mps", p.escape_speed_mps, "must be in (0, max_tip_speed_mps]");
  TROCAR_PARAM_UNLESS(p.min_lever_m > 0.0 && std::isfinite(p.min_lever_m), "DsParams.min_lever_m", p.min_lever_m,
                      "must be > 0 and finite");
  TROCAR_PARAM_UNLESS(p.max_obstacles > 0, "DsParams.max_obstacles", p.max_obstacles, "must be > 0");
}

DsModulator::DsModulator(const DsParams& p) : params_(p) {
  p.Validate();
  limit_mps_ = p.max_tip_speed_mps;
}

DsOutput DsModulator::MakeOutput() const {
  DsOutput out;
  out.obstacles.reserve(params_.max_obstacles);
  return out;
}

Status DsModulator::Update(const DsInput& in, DsOutput* out) const noexcept {
  const Vec3 v_before = in.shaper ? in.shaper->velocity() : Vec3::Zero();
  const Status status = Modulate(in, out);
  out->shaping_overridden = false;
  if (in.shaper) {
    // The shaper follows what was output: its own velocity, or a safety override of it.
    if (status == Status::kInvalidInput) {
      in.shaper->Reset(Vec3::Zero());
      out->shaping_overridden = true;
    } else if (out->tip_velocity != in.shaper->velocity()) {
      in.shaper->Override(out->tip_velocity, v_before, in.dt_s);
      out->shaping_overridden = true;
    }
  }
  return status;
}

Status DsModulator::Modulate(const DsInput& in, DsOutput* out) const noexcept {
  const DsParams& P = params_;
  out->tip_velocity.setZero();
  out->next_tip = in.tip;
  out->escape_direction.setZero();
  out->closest_obstacle = -1;
  out->control_point = in.tip;
  out->point_velocity = out->obstacle_velocity = out->relative_velocity =
      out->modulated_relative_velocity = Vec3::Zero();
  out->modulation.setIdentity();
  out->filter_active = out->speed_limited = false;
  out->obstacles.clear();

  Vec3 u;  // rod direction, RCM → tip
  if (RodDirection(in.rcm, in.tip, &u) != Status::kOk || !in.desired_tip_velocity.allFinite() ||
      !(in.dt_s > 0.0) || !std::isfinite(in.dt_s) || in.obstacles.size() > out->obstacles.capacity()) {
    return Status::kInvalidInput;
  }
  const double length = (in.tip - in.rcm).norm();
  const Segment tool{in.rcm, in.tip};
  const std::size_t K = in.obstacles.size();

  // Per obstacle: closest axis points, Γ (DESIGN.md's eq. (10)), the outward normal at the tool
  // point, and the velocity of the obstacle's closest point.
  int critical = -1;  // least Γ
  double min_gamma = INFINITY;
  for (std::size_t k = 0; k < K; ++k) {
    const DsObstacle& ob = in.obstacles[k];
    if (!ob.capsule.axis.a.allFinite() || !ob.capsule.axis.b.allFinite() ||
        !ob.velocity_a.allFinite() || !ob.velocity_b.allFinite() ||
        !(ob.capsule.radius_m >= 0.0)) {
      out->obstacles.clear();
      return Status::kInvalidInput;
    }
    const CapsuleDistance cd = Distance({tool, P.tool_radius_m}, ob.capsule);
    DsObstacleReport rep;
    rep.tool_point = cd.axes.p;
    rep.obstacle_point = cd.axes.q;
    rep.tool_point_distance_m = cd.axes.s * length;
    const double d = cd.axes.distance_m();
    const double r = P.tool_radius_m + ob.capsule.radius_m + P.safety_margin_m;
    rep.gap_m = d - r;
    rep.gamma = r > 0.0 ? (d / r) * (d / r) : INFINITY;
    // cd.direction points from the tool axis towards the obstacle's (eq. (18)); always a unit vector.
    // The outward normal (gradient of Γ at the tool point) is −E.col(0).
    rep.E = OrthonormalFrame(cd.direction);
    if (ob.motion == DsObstacle::Motion::kPivot) {
      Vec3 v;
      rep.obstacle_point_velocity =
          TipToPointVelocity(ob.capsule.axis.a, ob.capsule.axis.b, ob.velocity_b,
                             (cd.axes.q - ob.capsule.axis.a).norm(), &v) == Status::kOk
              ? v
              : Vec3::Zero();
    } else {
      rep.obstacle_point_velocity = (1.0 - cd.axes.t) * ob.velocity_a + cd.axes.t * ob.velocity_b;
    }
    if (rep.gamma < min_gamma) min_gamma = rep.gamma, critical = static_cast<int>(k);
    out->obstacles.push_back(rep);  // within reserved capacity: no allocation
  }
  out->closest_obstacle = critical;

  // Escape: away from the critical obstacle at its closest rod point, mapped to the tip; straight
  // out along the tool axis when that point is (nearly) the RCM.
  const auto escape = [&]() {
    const DsObstacleReport& c = out->obstacles[static_cast<std::size_t>(critical)];
    Vec3 dir = -u;
    if (c.tool_point_distance_m >= P.min_lever_m) {
      Vec3 tip_dir;
      if (PointToTipVelocity(in.rcm, in.tip, Vec3(-c.E.col(0)),
                             c.tool_point_distance_m, &tip_dir) == Status::kOk &&
          tip_dir.norm() > 0.0) {
        dir = tip_dir.normalized();
      }
    }
    out->escape_direction = dir;
    out->tip_velocity = P.escape_speed_mps * dir;
    out->next_tip = in.tip + in.dt_s * out->tip_velocity;
    return Status::kEmergency;
  };

  const bool inside = K > 0 && min_gamma <= 1.0;
  if (inside && P.safety_filter == SafetyFilter::kOff) return escape();
  if (K == 0) {
    out->tip_velocity = in.desired_tip_velocity;
  } else if (inside) {
    // At or inside the Γ = 1 surface the weights of eq. (9) are undefined: stop, and let the
    // barrier below push out (its right-hand side is positive for a negative gap).
    out->tip_velocity.setZero();
  } else {
    // Weights, eq. (9).
    for (std::size_t k = 0; k < K; ++k) {
      double w = 1.0;
      for (std::size_t i = 0; i < K; ++i) {
        if (i == k) continue;
        const double gi = out->obstacles[i].gamma - 1.0;
        const double gk = out->obstacles[k].gamma - 1.0;
        w *= gi / (gk + gi);
      }
      out->obstacles[k].weight = w;
    }

    // Eqs. (4)–(6): the velocity of the rod point closest to the closest obstacle.
    const DsObstacleReport& crit = out->obstacles[static_cast<std::size_t>(critical)];
    const double s_c = crit.tool_point_distance_m;
    out->control_point = crit.tool_point;
    (void)TipToPointVelocity(in.rcm, in.tip, in.desired_tip_velocity, s_c, &out->point_velocity);

    // Eqs. (7)–(8): relative to the weighted obstacle velocity.
    Vec3 v_obs = Vec3::Zero();
    for (const DsObstacleReport& rep : out->obstacles) v_obs += rep.weight * rep.obstacle_point_velocity;
    out->obstacle_velocity = v_obs;
    out->relative_velocity = out->point_velocity - v_obs;

    // Eqs. (13)–(17): M̄ = Π_k M^k with M^k = λ_e I + (λ_n − λ_e) n nᵀ.
    Mat3 M = Mat3::Identity();
    for (std::size_t k = 0; k < K; ++k) {
      DsObstacleReport& rep = out->obstacles[k];
      const Vec3 n_out = -rep.E.col(0);
      const bool away = out->relative_velocity.dot(n_out) >= 0.0;
      if (away && P.tail_effect == TailEffect::kOff) {
        rep.modulated = false;
        rep.D = Vec3::Ones();
        continue;
      }
      const double f = rep.weight / std::pow(std::abs(rep.gamma), 1.0 / P.reactivity_rho);
      const double lambda_n = 1.0 - f, lambda_e = 1.0 + f;
      rep.modulated = true;
      rep.D = Vec3(lambda_n, lambda_e, lambda_e);
      M = M * (lambda_e * Mat3::Identity() + (lambda_n - lambda_e) * n_out * n_out.transpose());
    }
    out->modulation = M;
    out->modulated_relative_velocity = M * out->relative_velocity;  // eq. (11)
    // Eq. (12), then back to the tip. Mapped as a correction of the desired tip velocity, so that
    // M̄ = I returns it exactly even where s_c is clamped to min_lever_m.
    const Vec3 v_point = out->modulated_relative_velocity + v_obs;
    Vec3 correction;
    if (PointToTipVelocity(in.rcm, in.tip, v_point - out->point_velocity,
                           std::max(s_c, P.min_lever_m), &correction) != Status::kOk) {
      correction.setZero();
    }
    out->tip_velocity = in.desired_tip_velocity + correction;
  }

  // Speed limit.
  const double speed = out->tip_velocity.norm();
  if (speed > limit_mps_) {
    out->tip_velocity *= limit_mps_ / speed;
    out->speed_limited = true;
  }
  // Reference shaping (DsInput::shaper): bounded acceleration and jerk, before the barrier.
  if (in.shaper) out->tip_velocity = in.shaper->Step(out->tip_velocity, in.dt_s);

  // Discrete barrier: ḣ_j = a_j·v − n_j·ṗ^{o,j} ≥ −κ (h_j − h_buffer) / dt, with a_j = J_jᵀ n_j and
  // J_j the map of eq. (6) from the tip velocity to the velocity of the rod point at s_j.
  if (P.safety_filter == SafetyFilter::kOn && K > 0) {
    std::array<HalfSpace, kMaxRelevant> hs;
    std::array<double, kMaxRelevant> slack;
    int n = 0;
    for (std::size_t k = 0; k < K; ++k) {
      const DsObstacleReport& rep = out->obstacles[k];
      const Vec3 nj = -rep.E.col(0);
      const double ratio = rep.tool_point_distance_m / length;
      const Vec3 a = ratio * nj + (1.0 - ratio) * nj.dot(u) * u;
      const double buffer =
          P.barrier_buffer_m + P.barrier_headway_s * rep.obstacle_point_velocity.norm();
      const double b = nj.dot(rep.obstacle_point_velocity) -
                       P.barrier_rate * (rep.gap_m - buffer) / in.dt_s;
      if (b <= -a.norm() * P.max_tip_speed_mps) continue;  // cannot bind within the speed limit
      const double sl = a.dot(out->tip_velocity) - b;
      if (n < kMaxRelevant) {
        hs[static_cast<std::size_t>(n)] = {a, b};
        slack[static_cast<std::size_t>(n)] = sl;
        ++n;
      } else {  // keep the tightest six
        const auto worst = std::max_element(slack.begin(), slack.end());
        if (sl < *worst) {
          const auto idx = static_cast<std::size_t>(worst - slack.begin());
          hs[idx] = {a, b};
          slack[idx] = sl;
        }
      }
    }
    Status status = inside ? Status::kEmergency : Status::kOk;
    if (n > 0) {
      Vec3 v;
      if (!SolveBarrierQp(out->tip_velocity, hs.data(), n, &v)) {
        // No velocity meets every barrier (obstacles closing from several sides): the least
        // violating one, and an emergency.
        v = SolveRelaxedBarrierQp(out->tip_velocity, hs.data(), n);
        status = Status::kEmergency;
      }
      if ((v - out->tip_velocity).norm() > 1e-15) out->filter_active = true;
      const double v_norm = v.norm();
      if (v_norm > P.max_tip_speed_mps) {
        v *= P.max_tip_speed_mps / v_norm;  // the barrier needs more than the limit allows
        out->speed_limited = true;
        status = Status::kEmergency;
      }
      out->tip_velocity = v;
    }
    if (status == Status::kEmergency) {
      if (out->tip_velocity.norm() < 1e-9) return escape();
      out->escape_direction = out->tip_velocity.normalized();
      out->next_tip = in.tip + in.dt_s * out->tip_velocity;
      return status;
    }
  }

  out->next_tip = in.tip + in.dt_s * out->tip_velocity;
  return Status::kOk;
}

}  // namespace trocar::planning
