#include "trocar/perception/extrinsics_refinement.hpp"

#include <opencv2/calib3d.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <vector>

#include "trocar/common/status.hpp"
#include "internal/util.hpp"

namespace trocar::perception {
using internal::Median;

namespace {

constexpr int kMaxParams = 5;
using Params = Eigen::Matrix<double, kMaxParams, 1>;
constexpr double kDeg = M_PI / 180.0;

Mat3 Skew(const Vec3& v) {
  Mat3 s;
  s << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return s;
}

/// The pair's geometry for parameters p = (ω, a): R = exp([ω]×)·R0, the baseline's unit
/// direction u0 + a1·b1 + a2·b2 normalised (b1, b2 ⟂ u0).
struct Model {
  Mat3 R0;
  Vec3 u0, b1, b2;
  Mat3 R(const Params& p) const {
    const Vec3 w = p.head<3>();
    const double angle = w.norm();
    return angle > 0.0 ? Mat3(Eigen::AngleAxisd(angle, w / angle) * R0) : R0;
  }
  Vec3 u(const Params& p) const { return (u0 + p(3) * b1 + p(4) * b2).normalized(); }
  /// E = [u]×·R: x_rᵀ·E·x_l = 0 for a true correspondence (x_right = R·x_left + t).
  Mat3 E(const Params& p) const { return Skew(u(p)) * R(p); }
};

/// Signed Sampson distance (Hartley & Zisserman eq. 11.9) in working pixels: the first-order
/// distance of the correspondence to the variety x_rᵀ·E·x_l = 0.
double Sampson(const Mat3& E, const Vec2& l, const Vec2& r, double f) {
  const Vec3 xl(l.x(), l.y(), 1.0), xr(r.x(), r.y(), 1.0);
  const Vec3 El = E * xl, Etr = E.transpose() * xr;
  const double e = xr.dot(El);
  const double den = El.x() * El.x() + El.y() * El.y() + Etr.x() * Etr.x() + Etr.y() * Etr.y();
  return den > 0.0 ? f * e / std::sqrt(den) : 0.0;
}

struct Problem {
  const Model& model;
  const std::vector<Vec2>& l;
  const std::vector<Vec2>& r;
  double f;
  int n_params;
  Params prior_inv_var;   // 1 / σ_k² per parameter
  double sigma, huber_k;  // residual scale (px), Huber knee in σ

  void Residuals(const Params& p, Eigen::VectorXd* out) const {
    const Mat3 E = model.E(p);
    out->resize(static_cast<Eigen::Index>(l.size()));
    for (std::size_t i = 0; i < l.size(); ++i) (*out)(static_cast<Eigen::Index>(i)) = Sampson(E, l[i], r[i], f);
  }
  /// Σ Huber(r_i / σ) + Σ p_k² / σ_k² (the negative log posterior, up to constants and a factor 2).
  double Cost(const Params& p) const {
    Eigen::VectorXd res;
    Residuals(p, &res);
    double c = 0.0;
    for (Eigen::Index i = 0; i < res.size(); ++i) {
      const double z = std::abs(res(i)) / sigma;
      c += z <= huber_k ? z * z : 2.0 * huber_k * z - huber_k * huber_k;
    }
    for (int k = 0; k < n_params; ++k) c += p(k) * p(k) * prior_inv_var(k);
    return c;
  }
  /// The Gauss–Newton system of the IRLS-weighted cost at p: H (with the prior) and gradient g.
  void Normal(const Params& p, Eigen::MatrixXd* H, Eigen::VectorXd* g) const {
    Eigen::VectorXd r0, rp, rm;
    Residuals(p, &r0);
    Eigen::MatrixXd J(r0.size(), n_params);
    const double h = 1e-7;
    for (int k = 0; k < n_params; ++k) {
      Params pp = p, pm = p;
      pp(k) += h;
      pm(k) -= h;
      Residuals(pp, &rp);
      Residuals(pm, &rm);
      J.col(k) = (rp - rm) / (2.0 * h);
    }
    Eigen::VectorXd w(r0.size());
    for (Eigen::Index i = 0; i < r0.size(); ++i) {
      const double z = std::abs(r0(i)) / sigma;
      w(i) = z <= huber_k ? 1.0 : huber_k / z;
    }
    *H = J.transpose() * w.asDiagonal() * J / (sigma * sigma);
    *g = J.transpose() * w.cwiseProduct(r0) / (sigma * sigma);
    for (int k = 0; k < n_params; ++k) {
      (*H)(k, k) += prior_inv_var(k);
      (*g)(k) += p(k) * prior_inv_var(k);
    }
  }
  /// Levenberg–Marquardt from p = 0 (the calibration). Returns false when it did not converge.
  bool Solve(Params* p, int max_iterations) const {
    p->setZero();
    double cost = Cost(*p), mu = 1e-3;
    for (int it = 0; it < max_iterations; ++it) {
      Eigen::MatrixXd H;
      Eigen::VectorXd g;
      Normal(*p, &H, &g);
      bool stepped = false;
      for (int tries = 0; tries < 10 && !stepped; ++tries) {
        Eigen::MatrixXd A = H;
        A.diagonal() *= 1.0 + mu;
        const Eigen::VectorXd d = A.ldlt().solve(-g);
        Params q = *p;
        q.head(n_params) += d;
        const double c = Cost(q);
        if (c < cost) {
          const bool small = d.norm() < 1e-10 || cost - c < 1e-12 * cost;
          *p = q;
          cost = c;
          mu = std::max(mu / 3.0, 1e-9);
          stepped = true;
          if (small) return true;
        } else {
          mu *= 4.0;
        }
      }
      if (!stepped) return true;  // no descent direction left: at the minimum
    }
    return true;
  }
};

}  // namespace

ExtrinsicsRefinement RefineExtrinsics(std::span<const Vec2> left_normalised, std::span<const Vec2> right_normalised,
                                      const Mat3& R0, const Vec3& t0, double focal_px,
                                      const ExtrinsicsRefinementParams& prm) {
  if (left_normalised.size() != right_normalised.size())
    throw ConfigError("extrinsics refinement: left and right correspondences differ in number");
  if (!(focal_px > 0.0) || !(t0.norm() > 0.0)) throw ConfigError("extrinsics refinement: needs f > 0 and a baseline");
  ExtrinsicsRefinement out;
  out.R_right_left = R0;
  out.t_right_left_m = t0;
  out.matches = static_cast<int>(left_normalised.size());
  if (out.matches < std::max(prm.min_inliers, 5)) return out;

  // RANSAC inliers of the essential matrix (OpenCV's 5-point RANSAC, fixed seed: deterministic),
  // in normalised coordinates (K = I, threshold scaled by 1/f).
  std::vector<cv::Point2d> pl, pr;
  for (std::size_t i = 0; i < left_normalised.size(); ++i) {
    pl.emplace_back(left_normalised[i].x(), left_normalised[i].y());
    pr.emplace_back(right_normalised[i].x(), right_normalised[i].y());
  }
  cv::Mat mask;
  const cv::Mat E = cv::findEssentialMat(pl, pr, cv::Mat::eye(3, 3, CV_64F), cv::RANSAC, prm.ransac_confidence,
                                         prm.ransac_threshold_px / focal_px, mask);
  std::vector<Vec2> l, r;
  for (std::size_t i = 0; i < pl.size(); ++i)
    if (!E.empty() && mask.at<unsigned char>(static_cast<int>(i))) {
      l.push_back(left_normalised[i]);
      r.push_back(right_normalised[i]);
    }
  out.inliers = static_cast<int>(l.size());
  if (out.inliers < prm.min_inliers) return out;

  Model model;
  model.R0 = R0;
  model.u0 = t0.normalized();
  model.b1 = model.u0.unitOrthogonal();
  model.b2 = model.u0.cross(model.b1);
  Params prior;
  const double sr = prm.prior_rotation_deg * kDeg, st = prm.prior_baseline_direction_deg * kDeg;
  prior << 1 / (sr * sr), 1 / (sr * sr), 1 / (sr * sr), 1 / (st * st), 1 / (st * st);
  Problem full{model, l, r, focal_px, 5, prior, prm.match_noise_px, prm.huber_k};

  Params p;
  full.Solve(&p, prm.max_iterations);
  // RANSAC's inliers are those of its own minimal-sample model: select them again against the
  // refined one, from all the matches, and refine once more (a local optimisation step).
  {
    const Mat3 E1 = model.E(p);
    std::vector<Vec2> l2, r2;
    for (std::size_t i = 0; i < left_normalised.size(); ++i)
      if (std::abs(Sampson(E1, left_normalised[i], right_normalised[i], focal_px)) <= prm.ransac_threshold_px) {
        l2.push_back(left_normalised[i]);
        r2.push_back(right_normalised[i]);
      }
    if (static_cast<int>(l2.size()) >= prm.min_inliers) {
      l = std::move(l2);
      r = std::move(r2);
      out.inliers = static_cast<int>(l.size());
      full.Solve(&p, prm.max_iterations);
    }
  }
  // Is the baseline's direction constrained? Not when one homography explains the matches (a
  // planar scene, or too little parallax: then a family of (R, t) fits them equally, Hartley &
  // Zisserman §11.9 / Torr's model selection), nor when the posterior covariance ≈ H⁻¹ at the
  // solution leaves it loose.
  {
    std::vector<cv::Point2d> ql, qr;
    for (std::size_t i = 0; i < l.size(); ++i) {
      ql.emplace_back(l[i].x(), l[i].y());
      qr.emplace_back(r[i].x(), r[i].y());
    }
    // The best homography over the inliers (RANSAC at twice the epipolar distance: its transfer
    // distance is 2-D and carries both views' noise; a few mismatches may lie on their epipolar
    // lines) and the median transfer distance in the right view.
    const cv::Mat Hm = cv::findHomography(ql, qr, cv::RANSAC, 2.0 * prm.ransac_threshold_px / focal_px, cv::noArray(),
                                          2000, prm.ransac_confidence);
    std::vector<double> transfer;
    if (!Hm.empty()) {
      Eigen::Matrix3d Hh;
      for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b) Hh(a, b) = Hm.at<double>(a, b);
      for (std::size_t i = 0; i < l.size(); ++i) {
        const Vec3 q = Hh * Vec3(l[i].x(), l[i].y(), 1.0);
        transfer.push_back(focal_px * (q.head<2>() / q.z() - r[i]).norm());
      }
    }
    out.homography_median_px = transfer.empty() ? 0.0 : Median(transfer);
  }
  Eigen::MatrixXd H;
  Eigen::VectorXd g;
  full.Normal(p, &H, &g);
  const Eigen::Matrix2d cov_t = H.inverse().bottomRightCorner<2, 2>();
  const double std_t = std::sqrt(std::max(0.0, Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(cov_t).eigenvalues()(1)));
  out.baseline_direction_std_deg = std_t / kDeg;
  out.baseline_direction_estimated = out.baseline_direction_std_deg <= prm.max_baseline_direction_std_deg &&
                                     out.homography_median_px > prm.min_homography_median_px;
  if (!out.baseline_direction_estimated) {
    Problem rot = full;
    rot.n_params = 3;
    rot.Solve(&p, prm.max_iterations);
    p(3) = p(4) = 0.0;
  }

  std::vector<double> before, after;
  const Mat3 E0 = model.E(Params::Zero()), E1 = model.E(p);
  for (std::size_t i = 0; i < l.size(); ++i) {
    before.push_back(std::abs(Sampson(E0, l[i], r[i], focal_px)));
    after.push_back(std::abs(Sampson(E1, l[i], r[i], focal_px)));
  }
  out.median_epipolar_before_px = Median(before);
  out.median_epipolar_after_px = Median(after);
  out.R_right_left = model.R(p);
  out.t_right_left_m = t0.norm() * model.u(p);
  out.rotation_change_deg = Eigen::AngleAxisd(out.R_right_left * R0.transpose()).angle() / kDeg;
  out.baseline_direction_change_deg =
      std::atan2(model.u(p).cross(model.u0).norm(), model.u(p).dot(model.u0)) / kDeg;
  out.valid = true;
  return out;
}

}  // namespace trocar::perception
