#include "trocar/mapping/depth_map.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "trocar/common/assert.hpp"

namespace trocar::mapping {

void DepthMapSpec::Validate() const {
  // Embree casts in single precision: beyond 10^5 m an origin has lost centimetres, and a ray from
  // 1e308 is not a number to it (its assertion aborted the process).
  TROCAR_PARAM_UNLESS(rcm_W.allFinite() && rcm_W.norm() <= 1e5, "DepthMapSpec.rcm_W", rcm_W, "must be finite, within 1e5 m");
  TROCAR_PARAM_UNLESS(axis_W.allFinite() && axis_W.norm() > 0.0, "DepthMapSpec.axis_W", axis_W,
                      "must be finite and non-zero");
  TROCAR_PARAM_UNLESS(theta_max_rad > 0.0 && theta_max_rad <= std::numbers::pi, "DepthMapSpec.theta_max_rad",
                      theta_max_rad, "must be in (0, pi]");
  TROCAR_PARAM_UNLESS(n_theta > 0 && n_theta <= kMaxDepthMapSide, "DepthMapSpec.n_theta", n_theta,
                      "must be in [1, 65536]");
  TROCAR_PARAM_UNLESS(n_phi > 0 && n_phi <= kMaxDepthMapSide, "DepthMapSpec.n_phi", n_phi, "must be in [1, 65536]");
  TROCAR_PARAM_UNLESS(static_cast<long long>(n_theta) * n_phi <= kMaxDepthMapCells, "DepthMapSpec.n_theta x n_phi",
                      static_cast<long long>(n_theta) * n_phi, "must be at most 16777216 cells (64 MiB of ranges)");
  TROCAR_PARAM_UNLESS(r_tool_m >= 0.0 && std::isfinite(r_tool_m), "DepthMapSpec.r_tool_m", r_tool_m,
                      "must be >= 0 and finite");
  TROCAR_PARAM_UNLESS(r_max_m > 0.0 && r_max_m <= 1e5, "DepthMapSpec.r_max_m", r_max_m, "must be in (0, 1e5] m");
}

namespace {
const DepthMapSpec& Validated(const DepthMapSpec& s) {
  s.Validate();
  return s;
}
}  // namespace

DepthMap::DepthMap(const DepthMapSpec& spec)
    : spec_(Validated(spec)),
      frame_(spec.rcm_W, spec.axis_W),
      dtheta_(spec.theta_max_rad / spec.n_theta),
      dphi_(2.0 * std::numbers::pi / spec.n_phi),
      data_(static_cast<std::size_t>(spec.n_theta) * static_cast<std::size_t>(spec.n_phi),
            static_cast<float>(spec.r_max_m)) {}

Vec3 DepthMap::Direction_W(int i, int j) const {
  return frame_.Direction_W(ThetaCentre(i), PhiCentre(j));
}

std::optional<double> DepthMap::ConservativeDepth(double theta, double phi) const {
  if (!(theta >= 0.0) || theta > spec_.theta_max_rad || !std::isfinite(phi)) return std::nullopt;
  const int n = spec_.n_theta, m = spec_.n_phi;
  const double x = theta / dtheta_ - 0.5;
  const int i0 = static_cast<int>(std::floor(x));
  double best = INFINITY;
  if (i0 < 0) {  // inside the first ring of centres: the pole is surrounded by all of row 0
    for (int j = 0; j < m; ++j) best = std::min(best, static_cast<double>(at(0, j)));
    return best;
  }
  double ph = std::fmod(phi, 2.0 * std::numbers::pi);
  if (ph < 0.0) ph += 2.0 * std::numbers::pi;
  const int j0 = static_cast<int>(std::floor(ph / dphi_ - 0.5));
  const int ja = ((j0 % m) + m) % m, jb = (ja + 1) % m;
  for (int i : {i0, std::min(i0 + 1, n - 1)}) {
    best = std::min({best, static_cast<double>(at(i, ja)), static_cast<double>(at(i, jb))});
  }
  return best;
}

bool DepthMap::IsCollisionFree(const Vec3& p_W) const {
  RodConfig c;
  if (frame_.TipToConfig(p_W, &c) != Status::kOk) return false;
  const auto depth = ConservativeDepth(c.theta_rad, c.phi_rad);
  return depth.has_value() && c.depth_m < *depth;
}

bool DepthMap::Window(const Vec3& p_W, int half_rows, int half_cols,
                      std::vector<float>* window) const {
  window->clear();
  RodConfig c;
  if (frame_.TipToConfig(p_W, &c) != Status::kOk || c.theta_rad > spec_.theta_max_rad) return false;
  const int n = spec_.n_theta, m = spec_.n_phi;
  const int ic = std::clamp(static_cast<int>(c.theta_rad / dtheta_), 0, n - 1);
  const int jc = std::clamp(static_cast<int>(c.phi_rad / dphi_), 0, m - 1);
  for (int di = -half_rows; di <= half_rows; ++di) {
    const int i = std::clamp(ic + di, 0, n - 1);
    for (int dj = -half_cols; dj <= half_cols; ++dj) {
      window->push_back(at(i, ((jc + dj) % m + m) % m));
    }
  }
  return true;
}

}  // namespace trocar::mapping
