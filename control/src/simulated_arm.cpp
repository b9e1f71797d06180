#include <algorithm>
#include <cmath>
#include <cstdio>

#include <Eigen/Dense>

#include "trocar/common/status.hpp"
#include "trocar/common/rcm.hpp"
#include "trocar/control/arm.hpp"

namespace trocar::control {
namespace {

void SetReason(Reachability* r, const char* fmt, auto... args) noexcept {
  if (r == nullptr) return;
  r->ok = false;
  if constexpr (sizeof...(args) == 0) {
    std::snprintf(r->reason.data(), r->reason.size(), "%s", fmt);
  } else {
    std::snprintf(r->reason.data(), r->reason.size(), fmt, args...);
  }
}

}  // namespace

SimulatedRcmArm::SimulatedRcmArm(const SimulatedRcmArmParams& p, const std::vector<double>& q0, double t0_s)
    : params_(p), t_(t0_s) {
  const std::size_t n = p.chain.size();
  if (n < p.positioning_joints || p.positioning_joints == 0 || n > kMaxArmJoints) {
    throw ConfigError("simulated arm: the chain has " + std::to_string(n) + " joints; needs at least " +
                     std::to_string(p.positioning_joints) + " and at most " + std::to_string(kMaxArmJoints));
  }
  if (!(p.max_revolute_speed > 0.0) || !(p.max_prismatic_speed > 0.0) || !(p.latency_s >= 0.0)) {
    throw ConfigError("simulated arm: speed limits must be > 0 and the latency >= 0");
  }
  if (q0.size() != n) {
    throw ConfigError("simulated arm: " + std::to_string(q0.size()) + " initial joint values for a chain of " +
                     std::to_string(n));
  }
  const std::size_t bad = p.chain.FirstOutOfLimits(q0);
  if (bad < n) {
    throw ConfigError("simulated arm: initial joint '" + p.chain.joints()[bad].name + "' = " +
                     std::to_string(q0[bad]) + " is outside its limits");
  }
  q_.size = setpoint_.size = n;
  for (std::size_t i = 0; i < n; ++i) q_.position[i] = setpoint_.position[i] = q0[i];
  q_.stamp_s = setpoint_.stamp_s = t0_s;
}

Pose3 SimulatedRcmArm::Fk(const JointState& q) const noexcept {
  Pose3 T = params_.T_W_base;
  const auto& joints = params_.chain.joints();
  for (std::size_t i = 0; i < joints.size(); ++i) T = T * DhChain::JointTransform(joints[i], q.position[i]);
  return T * params_.chain.T_last_tip();
}

Vec3 SimulatedRcmArm::ForwardTip(const JointState& q) const noexcept { return Fk(q).translation(); }

// Newton from `x` to the tip (the three positioning joints); returns the residual [m].
double SimulatedRcmArm::Solve(const Vec3& tip_W, JointState* x) const noexcept {
  constexpr int kIterations = 40;
  constexpr double kTolerance = 1e-7;  // m
  Vec3 f = ForwardTip(*x) - tip_W;
  for (int it = 0; it < kIterations && f.norm() > kTolerance * 1e-2; ++it) {
    Mat3 J;
    for (int c = 0; c < 3; ++c) {  // central differences: FK is smooth, 1e-6 steps give ~1e-12
      JointState a = *x, b = *x;
      a.position[c] += 1e-6;
      b.position[c] -= 1e-6;
      J.col(c) = (ForwardTip(a) - ForwardTip(b)) / 2e-6;
    }
    // Damped least squares: a plain Newton step where J is well conditioned.
    const Mat3 A = J.transpose() * J + 1e-10 * Mat3::Identity();
    Vec3 dx = A.ldlt().solve(-J.transpose() * f);
    const double len = dx.norm();
    if (len > 0.5) dx *= 0.5 / len;  // a trust region: no jump across the workspace
    for (int c = 0; c < 3; ++c) x->position[c] += dx[c];
    f = ForwardTip(*x) - tip_W;
  }
  return f.norm();
}

// The first positioning joint of `x` outside its limits, or -1.
int SimulatedRcmArm::Violated(const JointState& x) const noexcept {
  const auto& joints = params_.chain.joints();
  for (std::size_t i = 0; i < params_.positioning_joints; ++i) {
    if (!(x.position[i] >= joints[i].q_min && x.position[i] <= joints[i].q_max)) return static_cast<int>(i);
  }
  return -1;
}

Status SimulatedRcmArm::InverseKinematics(const Vec3& tip_W, const JointState& q_hint, JointState* q,
                                          Reachability* why) const noexcept {
  if (why != nullptr) *why = Reachability{};
  if (!tip_W.allFinite()) {
    SetReason(why, "tip goal is not finite");
    return Status::kInvalidInput;
  }
  constexpr double kTolerance = 1e-7;  // m
  const auto& joints = params_.chain.joints();
  // 0: within the limits; 1: on the tool's own branch (every insertion at or past its minimum,
  // the tip beyond the RCM) but a joint outside its limits (a direction outside the RCM cone, or
  // too deep); 2: on the mirrored branch (the shaft pointing back out, a negative insertion);
  // 3: not converged.
  const auto rank = [&](double r, const JointState& y, int v) {
    if (!(r <= kTolerance)) return 3;
    if (v < 0) return 0;
    for (std::size_t i = 0; i < params_.positioning_joints; ++i) {
      if (joints[i].prismatic && y.position[i] < joints[i].q_min) return 2;
    }
    return 1;
  };
  JointState x = q_hint;
  x.size = params_.chain.size();
  double residual = Solve(tip_W, &x);
  int bad = Violated(x);
  int best = rank(residual, x, bad);
  // An RCM arm reaches a point on two branches (the shaft through the RCM one way with a positive
  // insertion, or the other way with a negative one) and Newton keeps to the hint's. Where the
  // hint's fails, retry from a 3 × 3 grid of yaw and pitch over their range, insertion mid-range:
  // the first solution within the limits is taken, else the best-ranked one names the reason.
  for (int h = 0; h < 9 && best != 0; ++h) {
    JointState y = q_hint;
    y.size = params_.chain.size();
    int revolute = 0;
    for (std::size_t i = 0; i < params_.positioning_joints; ++i) {
      const DhJoint& j = joints[i];
      const int level = j.prismatic ? 1 : (revolute++ == 0 ? h % 3 : h / 3);
      const double u = j.prismatic ? 0.5 : 0.05 + 0.45 * level;  // 5 %, 50 %, 95 % of the range
      y.position[i] = j.q_min + u * (j.q_max - j.q_min);
    }
    const double r = Solve(tip_W, &y);
    const int v = Violated(y);
    if (const int k = rank(r, y, v); k < best) {
      x = y;
      residual = r;
      bad = v;
      best = k;
    }
  }
  if (!(residual <= kTolerance)) {
    SetReason(why, "no joint solution places the tip at (%.4f, %.4f, %.4f) (residual %.2e m)", tip_W.x(),
              tip_W.y(), tip_W.z(), residual);
    return Status::kNoSolution;
  }
  if (best != 0) {
    const DhJoint& j = joints[static_cast<std::size_t>(bad)];
    const double v = x.position[static_cast<std::size_t>(bad)];
    if (j.prismatic) {
      SetReason(why, "tip (%.4f, %.4f, %.4f) needs %s = %.4f m, past its limits [%.4f, %.4f] m", tip_W.x(),
                tip_W.y(), tip_W.z(), j.name.c_str(), v, j.q_min, j.q_max);
    } else {
      SetReason(why, "tip (%.4f, %.4f, %.4f) needs %s = %.1f deg, outside the RCM cone [%.1f, %.1f] deg",
                tip_W.x(), tip_W.y(), tip_W.z(), j.name.c_str(), v * 180.0 / M_PI, j.q_min * 180.0 / M_PI,
                j.q_max * 180.0 / M_PI);
    }
    return Status::kNoSolution;
  }
  *q = x;
  return Status::kOk;
}

Reachability SimulatedRcmArm::Reachable(const Vec3& tip_W) const noexcept {
  JointState hint;
  {
    std::lock_guard<PiMutex> lock(mu_);
    hint = setpoint_;
  }
  JointState q;
  Reachability r;
  (void)InverseKinematics(tip_W, hint, &q, &r);
  return r;
}

void SimulatedRcmArm::AdvanceLocked(double now_s) noexcept {
  if (!(now_s > t_)) return;
  const auto& joints = params_.chain.joints();
  const auto move_to = [&](double t_end) {
    const double dt = t_end - t_;
    if (dt <= 0.0) return;
    for (std::size_t i = 0; i < q_.size; ++i) {
      const double vmax = joints[i].prismatic ? params_.max_prismatic_speed : params_.max_revolute_speed;
      const double err = setpoint_.position[i] - q_.position[i];
      const double step = std::clamp(err, -vmax * dt, vmax * dt);
      q_.position[i] += step;
      q_.velocity[i] = step / dt;
    }
    t_ = t_end;
  };
  if (state_ == OperatingState::kFault) {  // stopped: holds its joints
    for (std::size_t i = 0; i < q_.size; ++i) q_.velocity[i] = 0.0;
    t_ = now_s;
    q_.stamp_s = now_s;
    return;
  }
  while (count_ > 0 && pending_[head_].deliver_s <= now_s) {
    move_to(pending_[head_].deliver_s);
    setpoint_ = pending_[head_].goal;
    setpoint_.stamp_s = pending_[head_].deliver_s;
    head_ = (head_ + 1) % pending_.size();
    --count_;
  }
  move_to(now_s);
  q_.stamp_s = now_s;
}

void SimulatedRcmArm::Advance(double now_s) noexcept {
  std::lock_guard<PiMutex> lock(mu_);
  AdvanceLocked(now_s);
}

void SimulatedRcmArm::InjectFault() noexcept {
  std::lock_guard<PiMutex> lock(mu_);
  state_ = OperatingState::kFault;
}

void SimulatedRcmArm::SetOperatingState(OperatingState state, bool homed) noexcept {
  std::lock_guard<PiMutex> lock(mu_);
  state_ = state;
  homed_ = homed;
}

OperatingState SimulatedRcmArm::operating_state() const noexcept {
  std::lock_guard<PiMutex> lock(mu_);
  return state_;
}

bool SimulatedRcmArm::homed() const noexcept {
  std::lock_guard<PiMutex> lock(mu_);
  return homed_;
}

bool SimulatedRcmArm::measured_js(double now_s, JointState* out) noexcept {
  std::lock_guard<PiMutex> lock(mu_);
  AdvanceLocked(now_s);
  *out = q_;
  return true;
}

bool SimulatedRcmArm::measured_cp(double now_s, CartesianState* out) noexcept {
  std::lock_guard<PiMutex> lock(mu_);
  AdvanceLocked(now_s);
  out->T_W_tip = Fk(q_);
  out->stamp_s = q_.stamp_s;
  return true;
}

bool SimulatedRcmArm::setpoint_js(double now_s, JointState* out) noexcept {
  std::lock_guard<PiMutex> lock(mu_);
  AdvanceLocked(now_s);
  *out = setpoint_;
  return true;
}

bool SimulatedRcmArm::setpoint_cp(double now_s, CartesianState* out) noexcept {
  std::lock_guard<PiMutex> lock(mu_);
  AdvanceLocked(now_s);
  out->T_W_tip = Fk(setpoint_);
  out->stamp_s = setpoint_.stamp_s;
  return true;
}

Status SimulatedRcmArm::servo_cp(double now_s, const Pose3& T_W_tip_goal) noexcept {
  // A pose the rod cannot take: not a rotation, or its z axis off the shaft.
  const Mat3 R = T_W_tip_goal.linear();
  if (!T_W_tip_goal.matrix().allFinite() || (R.transpose() * R - Mat3::Identity()).cwiseAbs().maxCoeff() > 1e-6 ||
      R.determinant() < 0.0 || ShaftMisalignmentRad(rcm_W(), T_W_tip_goal) > kMaxShaftMisalignmentRad) {
    return Status::kInvalidInput;
  }
  JointState hint;
  {
    std::lock_guard<PiMutex> lock(mu_);
    AdvanceLocked(now_s);
    if (state_ != OperatingState::kEnabled || !homed_) return Status::kInvalidInput;
    // The newest goal in flight (or the setpoint) seeds the solution: consecutive goals are close.
    hint = count_ > 0 ? pending_[(head_ + count_ - 1) % pending_.size()].goal : setpoint_;
  }
  JointState goal;
  const Status s = InverseKinematics(T_W_tip_goal.translation(), hint, &goal);
  if (s != Status::kOk) return s;
  std::lock_guard<PiMutex> lock(mu_);
  if (count_ == pending_.size()) {  // more goals in flight than the ring holds: drop the oldest
    head_ = (head_ + 1) % pending_.size();
    --count_;
  }
  pending_[(head_ + count_) % pending_.size()] = {now_s + params_.latency_s, goal};
  ++count_;
  return Status::kOk;
}

}  // namespace trocar::control
