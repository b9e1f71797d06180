#pragma once

#include <optional>
#include <vector>

#include "trocar/common/rcm.hpp"
#include "trocar/common/types.hpp"

namespace trocar::mapping {

/// The grid of an RCM spherical depth map (DESIGN.md, "RCM spherical depth map"). Directions are
/// Grid bounds of a depth map (a 1°/720-column map is 180 × 720 = 129,600 cells; these bounds only
/// keep a typo from allocating gigabytes).
inline constexpr int kMaxDepthMapSide = 65536;
inline constexpr long long kMaxDepthMapCells = 16777216;

/// u(θ, φ) = R · [sinθ cosφ, sinθ sinφ, cosθ] in the RCM frame R of the trocar, with cell centres
/// θ_i = (i + ½) θ_max / n_theta and φ_j = (j + ½) 2π / n_phi.
struct DepthMapSpec {
  Vec3 rcm_W = Vec3::Zero();            ///< Trocar point c.
  Vec3 axis_W = Vec3::UnitZ();          ///< Nominal insertion axis (R's z), into the body.
  double theta_max_rad = 1.5707963267948966;  ///< Half-angle of the cone the map covers, (0, π].
  int n_theta = 90;                     ///< Rows.
  int n_phi = 360;                      ///< Columns.
  double r_tool_m = 0.0;                ///< Instrument radius: the cylinder swept along each ray.
  double r_max_m = 0.3;                 ///< Depth reported where the ray is free up to it.

  /// Throws trocar::ConfigError naming the first bad field and its value.
  void Validate() const;
};

/// An RCM spherical depth map: DM[i][j] is the largest insertion depth r ≤ r_max such that the
/// instrument (radius r_tool, on the segment from c to c + r u(θ_i, φ_j)) touches no obstacle.
/// Row-major float storage, rows θ, columns φ, metres. Values are written by RaycastScene.
class DepthMap {
 public:
  /// A map of the spec's grid with every cell at r_max (validates the spec).
  explicit DepthMap(const DepthMapSpec& spec);

  [[nodiscard]] const DepthMapSpec& spec() const { return spec_; }
  [[nodiscard]] const RcmFrame& frame() const { return frame_; }
  [[nodiscard]] int rows() const { return spec_.n_theta; }
  [[nodiscard]] int cols() const { return spec_.n_phi; }
  [[nodiscard]] float& at(int i, int j) { return data_[static_cast<std::size_t>(i * spec_.n_phi + j)]; }
  [[nodiscard]] float at(int i, int j) const {
    return data_[static_cast<std::size_t>(i * spec_.n_phi + j)];
  }
  [[nodiscard]] const std::vector<float>& data() const { return data_; }
  [[nodiscard]] std::vector<float>& data() { return data_; }

  [[nodiscard]] double ThetaCentre(int i) const { return (i + 0.5) * dtheta_; }
  [[nodiscard]] double PhiCentre(int j) const { return (j + 0.5) * dphi_; }
  /// The unit direction of cell (i, j) in W.
  [[nodiscard]] Vec3 Direction_W(int i, int j) const;

  /// The conservative depth in direction (θ, φ): the minimum of the cells whose centres surround
  /// it (the four cells of its bilinear stencil, φ wrapping; the whole first ring near the pole,
  /// where every φ meets; the last row alone beyond the last row of centres). nullopt outside the
  /// cone (θ > θ_max).
  [[nodiscard]] std::optional<double> ConservativeDepth(double theta_rad, double phi_rad) const;

  /// A control point p (W) is collision-free when its insertion depth ‖p − c‖ is below the
  /// conservative depth at its direction. A point outside the cone, or at the RCM, is not.
  [[nodiscard]] bool IsCollisionFree(const Vec3& p_W) const;

  /// DM^k of paper §II-A: the (2 half_rows + 1) × (2 half_cols + 1) window of cells centred on the
  /// cell holding the direction of p (rows clamped to the map, columns wrapping in φ), row-major
  /// into *window. Returns false (window empty) when p is outside the cone or at the RCM.
  bool Window(const Vec3& p_W, int half_rows, int half_cols, std::vector<float>* window) const;

 private:
  DepthMapSpec spec_;
  RcmFrame frame_;
  double dtheta_ = 0.0;
  double dphi_ = 0.0;
  std::vector<float> data_;
};

}  // namespace trocar::mapping
