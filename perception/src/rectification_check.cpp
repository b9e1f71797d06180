#include "trocar/perception/rectification_check.hpp"

#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "internal/util.hpp"

namespace trocar::perception {
using internal::Grey;
using internal::Median;
using internal::Normalised;

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

}  // namespace

double ResidualByThird::worst() const {
  double w = kNaN;
  for (const auto* a : {&columns, &rows})
    for (double v : *a)
      if (std::isfinite(v) && !(v <= w)) w = v;
  return w;
}

ResidualByThird ResidualByThird::Scaled(double factor) const {
  ResidualByThird out = *this;
  for (auto* a : {&out.columns, &out.rows})
    for (double& v : *a) v *= factor;
  return out;
}

VerticalResidual MeasureVerticalResidual(const cv::Mat& left_rect, const cv::Mat& right_rect, double cx,
                                         double cy, double min_disparity_px, double max_disparity_px,
                                         const RectificationCheckParams& p) {
  VerticalResidual out;
  // Features only where both rectified images have content (rectification leaves black borders).
  cv::Mat mask = (Grey(left_rect) > 0);
  // Lucas–Kanade assumes the same brightness in both views; two sensors differ in exposure and
  // white balance (a 10–20 % gain biased dy by 0.1 px on rendered frames, and by 0.7 px together
  // with smoke and defocus): both grey images are brought to the same mean and contrast first.
  const cv::Mat gl = Normalised(Grey(left_rect)), gr = Normalised(Grey(right_rect));
  cv::erode(mask, mask, cv::Mat(), cv::Point(-1, -1), p.lk_window_px / 2);

  std::vector<cv::Point2f> pl;
  cv::goodFeaturesToTrack(gl, pl, p.max_features, 0.01, p.min_feature_distance_px, mask, 3);
  if (pl.size() < static_cast<std::size_t>(p.min_matches)) return out;
  cv::cornerSubPix(gl, pl, cv::Size(5, 5), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 30, 0.01));

  // Start the right positions at the middle of the disparity range.
  const float d0 = static_cast<float>(0.5 * (min_disparity_px + max_disparity_px));
  std::vector<cv::Point2f> pr(pl.size()), back(pl.size());
  for (std::size_t i = 0; i < pl.size(); ++i) pr[i] = pl[i] - cv::Point2f(d0, 0.f);
  std::vector<unsigned char> st_f, st_b;
  std::vector<float> err;
  const cv::Size win(p.lk_window_px, p.lk_window_px);
  const cv::TermCriteria term(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 40, 0.005);
  cv::calcOpticalFlowPyrLK(gl, gr, pl, pr, st_f, err, win, p.lk_levels, term, cv::OPTFLOW_USE_INITIAL_FLOW);
  back = pl;
  cv::calcOpticalFlowPyrLK(gr, gl, pr, back, st_b, err, win, p.lk_levels, term, cv::OPTFLOW_USE_INITIAL_FLOW);

  std::vector<Eigen::Vector3d> rows;  // (1, x − cx, y − cy)
  std::vector<double> dys;
  const double margin = p.disparity_margin_px;
  for (std::size_t i = 0; i < pl.size(); ++i) {
    if (!st_f[i] || !st_b[i]) continue;
    const cv::Point2f fb = back[i] - pl[i];
    if (std::hypot(fb.x, fb.y) > p.max_forward_backward_px) continue;
    const double d = pl[i].x - pr[i].x, dy = pr[i].y - pl[i].y;
    if (d < min_disparity_px - margin || d > max_disparity_px + margin || std::abs(dy) > p.max_vertical_px) continue;
    if (pr[i].x < 0 || pr[i].y < 0 || pr[i].x >= gr.cols || pr[i].y >= gr.rows) continue;
    rows.emplace_back(1.0, pr[i].x - cx, pl[i].y - cy);
    dys.push_back(dy);
    out.left_px.push_back(pl[i]);
    out.right_px.push_back(pr[i]);
  }
  out.matches = static_cast<int>(dys.size());
  if (out.matches < p.min_matches) return out;

  std::vector<bool> keep(dys.size(), true);
  Eigen::Vector3d beta = Eigen::Vector3d::Zero();
  for (int round = 0; round < 4; ++round) {
    Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
    Eigen::Vector3d b = Eigen::Vector3d::Zero();
    int n = 0;
    for (std::size_t i = 0; i < dys.size(); ++i) {
      if (!keep[i]) continue;
      A += rows[i] * rows[i].transpose();
      b += rows[i] * dys[i];
      ++n;
    }
    if (n < p.min_matches) return out;
    // Slopes are only identifiable when the features spread over the image; a tiny ridge keeps
    // the solve defined (it biases nothing measurable: 1e-6 against sums of squared pixels).
    A(1, 1) += 1e-6;
    A(2, 2) += 1e-6;
    beta = A.ldlt().solve(b);
    std::vector<double> res;
    for (std::size_t i = 0; i < dys.size(); ++i) res.push_back(std::abs(dys[i] - rows[i].dot(beta)));
    std::vector<double> kept;
    for (std::size_t i = 0; i < dys.size(); ++i)
      if (keep[i]) kept.push_back(res[i]);
    // 1.4826 · MAD is sigma for Gaussian noise; floor at 0.05 px (LK's own precision).
    const double sigma = std::max(0.05, 1.4826 * Median(kept));
    if (round == 3) break;
    for (std::size_t i = 0; i < dys.size(); ++i) keep[i] = res[i] <= 3.0 * sigma;
  }
  std::vector<double> abs_dy;
  std::array<std::vector<double>, 3> by_col, by_row;
  const auto third = [](double x, int n) { return std::clamp(static_cast<int>(3.0 * x / n), 0, 2); };
  for (std::size_t i = 0; i < dys.size(); ++i) {
    if (!keep[i]) continue;
    abs_dy.push_back(std::abs(dys[i]));
    by_col[third(out.left_px[i].x, gl.cols)].push_back(abs_dy.back());
    by_row[third(out.left_px[i].y, gl.rows)].push_back(abs_dy.back());
  }
  for (int k = 0; k < 3; ++k) {
    out.thirds.columns[k] = by_col[k].size() >= 5 ? Median(by_col[k]) : kNaN;
    out.thirds.rows[k] = by_row[k].size() >= 5 ? Median(by_row[k]) : kNaN;
  }
  out.inliers = static_cast<int>(abs_dy.size());
  if (out.inliers < p.min_matches) return out;
  out.median_abs_dy_px = Median(abs_dy);
  out.fit = {beta(0), beta(1), beta(2)};
  out.valid = true;
  return out;
}

}  // namespace trocar::perception
