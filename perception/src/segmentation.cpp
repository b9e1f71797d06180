#include "trocar/perception/segmentation.hpp"

#include <opencv2/imgproc.hpp>

#include <pcl/features/normal_3d.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/sample_consensus/method_types.h>
#include <pcl/sample_consensus/model_types.h>
#include <pcl/sample_consensus/sac_model_cylinder.h>
#include <pcl/search/kdtree.h>
#include <pcl/segmentation/euclidean_cluster_comparator.h>
#include <pcl/segmentation/organized_connected_component_segmentation.h>
#include <pcl/segmentation/sac_segmentation.h>

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include "trocar/common/status.hpp"
#include "trocar/perception/pcl_cloud.hpp"
#include "internal/util.hpp"

namespace trocar::perception {
using internal::Clock;
using internal::Ms;

namespace {

// The inliers `in` of the cylinder `c` (PCL's coefficients: a point, a direction, the radius)
// reduced to their largest run along the axis without a gap longer than `max_gap_m`.
void KeepLargestContiguousRun(const pcl::PointCloud<pcl::PointXYZ>& cloud, const Eigen::VectorXf& c, double max_gap_m,
                              pcl::Indices* in) {
  if (in->size() < 2) return;
  const Vec3 a(c[0], c[1], c[2]);
  const Vec3 w = Vec3(c[3], c[4], c[5]).normalized();
  std::vector<std::pair<double, int>> along;
  along.reserve(in->size());
  for (const int i : *in) along.emplace_back((Vec3(cloud[i].x, cloud[i].y, cloud[i].z) - a).dot(w), i);
  std::sort(along.begin(), along.end());
  std::size_t best_first = 0, best_size = 0;
  for (std::size_t first = 0, k = 1; k <= along.size(); ++k) {
    if (k < along.size() && along[k].first - along[k - 1].first <= max_gap_m) continue;
    if (k - first > best_size) {
      best_first = first;
      best_size = k - first;
    }
    first = k;
  }
  if (best_size == in->size()) return;
  in->clear();
  for (std::size_t k = best_first; k < best_first + best_size; ++k) in->push_back(along[k].second);
  std::sort(in->begin(), in->end());
}

bool Finite(const cv::Vec3f& p) { return std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2]); }

/// Distance from the image border of pixel (u, v).
int BorderDistance(const cv::Point& px, cv::Size size) {
  return std::min({px.x, px.y, size.width - 1 - px.x, size.height - 1 - px.y});
}

/// Opens `mask` (3 × 3) and keeps its shaft-like 8-connected blobs (area ≥ min_blob_fraction of
/// the image, elongation √(λ_max / λ_min) of the pixels' second moments ≥ min_blob_elongation),
/// in place; `blobs` and `keep` say which blob each pixel was in and whether it was kept.
void KeepShaftLikeBlobs(const SegmentationParams& p, cv::Mat* mask, cv::Mat* blobs, std::vector<unsigned char>* keep) {
  const cv::Size size = mask->size();
  cv::morphologyEx(*mask, *mask, cv::MORPH_OPEN, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(3, 3)));
  cv::Mat stats, centroids;
  const int n = cv::connectedComponentsWithStats(*mask, *blobs, stats, centroids, 8, CV_32S);
  const double min_area = p.min_blob_fraction * size.area();
  std::vector<std::array<double, 5>> mom(static_cast<std::size_t>(n), {0, 0, 0, 0, 0});  // x, y, xx, yy, xy
  for (int v = 0; v < size.height; ++v) {
    const auto* b = blobs->ptr<int>(v);
    for (int u = 0; u < size.width; ++u)
      if (b[u] > 0) {
        auto& m = mom[b[u]];
        m[0] += u, m[1] += v, m[2] += double(u) * u, m[3] += double(v) * v, m[4] += double(u) * v;
      }
  }
  keep->assign(static_cast<std::size_t>(n), 0);
  for (int i = 1; i < n; ++i) {
    const double a = stats.at<int>(i, cv::CC_STAT_AREA);
    if (a < min_area) continue;
    const auto& m = mom[i];
    const double mx = m[0] / a, my = m[1] / a;
    const double sxx = m[2] / a - mx * mx, syy = m[3] / a - my * my, sxy = m[4] / a - mx * my;
    const double tr = sxx + syy, det = sxx * syy - sxy * sxy, disc = std::sqrt(std::max(0.0, tr * tr / 4 - det));
    const double l1 = tr / 2 + disc, l2 = std::max(1e-9, tr / 2 - disc);
    (*keep)[i] = std::sqrt(l1 / l2) >= p.min_blob_elongation ? 255 : 0;
  }
  for (int v = 0; v < size.height; ++v) {
    const auto* b = blobs->ptr<int>(v);
    auto* m = mask->ptr<unsigned char>(v);
    for (int u = 0; u < size.width; ++u) m[u] = (*keep)[b[u]];
  }
}

}  // namespace

Segmenter::Segmenter(const SegmentationParams& p) : params_(p) {
  if (p.candidate_stride_px < 1 || p.organ_stride_px < 1) throw ConfigError("segmenter: strides must be >= 1");
  if (!(p.min_radius_m > 0.0) || !(p.max_radius_m > p.min_radius_m))
    throw ConfigError("segmenter: need 0 < min_radius_m < max_radius_m");
  if (p.max_instruments < 0 || p.max_instruments > kLabelTissue - kLabelFirstInstrument)
    throw ConfigError("segmenter: max_instruments must be in [0, 63]");
  if (!(p.max_inlier_gap_m > 0.0))  // NaN too; infinity: no split
    throw ConfigError("segmenter: max_inlier_gap_m must be > 0, is " + std::to_string(p.max_inlier_gap_m));
}

SegmentationResult Segmenter::Segment(const cv::Mat& points_C, const cv::Mat& colour, std::span<const Capsule> known_C) const {
  if (points_C.type() != CV_32FC3 || colour.type() != CV_8UC3 || points_C.size() != colour.size())
    throw ConfigError("segmenter: expected CV_32FC3 points and CV_8UC3 colour of one size");
  const SegmentationParams& p = params_;
  const auto t0 = Clock::now();
  SegmentationResult out;
  const cv::Size size = points_C.size();
  out.labels = cv::Mat(size, CV_16UC1, cv::Scalar(kLabelUnknown));

  // 1. Colour prior.
  cv::Mat hsv, grey, black, mask;
  cv::cvtColor(colour, hsv, cv::COLOR_BGR2HSV);
  cv::inRange(hsv, cv::Scalar(0, 0, p.min_instrument_value),
              cv::Scalar(180, p.max_instrument_saturation - 1, p.max_instrument_value), grey);
  cv::inRange(hsv, cv::Scalar(0, 0, 0), cv::Scalar(180, 255, p.max_black_value - 1), black);
  cv::bitwise_or(grey, black, mask);
  // The blobs are judged twice where known tools are given: without the known tools' pixels (an
  // instrument crossing a tool in the image is a band of its own, where the union of the two is
  // a cross) and with them (a small piece of an instrument seen beside a tool is part of a
  // band); an instrument's pixels kept by either stay. The known tools' pixels themselves go
  // back to the fits only with fit_known_tools (none joins them otherwise).
  cv::Mat known_px(size, CV_8UC1, cv::Scalar(0));
  cv::Mat with_known = known_C.empty() ? cv::Mat() : mask.clone();
  if (!known_C.empty()) {
    for (int v = 0; v < size.height; ++v) {
      const auto* q = points_C.ptr<cv::Vec3f>(v);
      auto* m = mask.ptr<unsigned char>(v);
      auto* kp = known_px.ptr<unsigned char>(v);
      for (int u = 0; u < size.width; ++u) {
        if (!m[u] || !Finite(q[u])) continue;
        const Vec3 x(q[u][0], q[u][1], q[u][2]);
        for (const Capsule& k : known_C)
          if ((ClosestPointOnSegment(k.axis, x) - x).norm() <= k.radius_m + 2.0 * p.label_margin_m) {
            m[u] = 0;
            kp[u] = 255;
            break;
          }
      }
    }
  }
  // Only whole blobs are dropped; the kept ones (judged without the known tools) are reused for
  // the pixels without depth, step 3.
  cv::Mat blobs;
  std::vector<unsigned char> keep;
  KeepShaftLikeBlobs(p, &mask, &blobs, &keep);
  if (!known_C.empty()) {
    cv::Mat blobs_with_known;
    std::vector<unsigned char> keep_with_known;
    KeepShaftLikeBlobs(p, &with_known, &blobs_with_known, &keep_with_known);
    with_known.setTo(0, known_px);
    cv::bitwise_or(mask, with_known, mask);
    if (p.fit_known_tools) cv::bitwise_or(mask, known_px, mask);
  }
  const auto t1 = Clock::now();

  // 2. Candidate points on the subsampled grid, their normals, and RANSAC cylinders.
  auto cloud = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  std::vector<cv::Point> pixel_of;
  int stride = p.candidate_stride_px;
  const int n_mask = cv::countNonZero(mask);
  while (n_mask / (stride * stride) > p.max_candidates) ++stride;
  for (int v = 0; v < size.height; v += stride)
    for (int u = 0; u < size.width; u += stride) {
      const cv::Vec3f q = points_C.at<cv::Vec3f>(v, u);
      if (!mask.at<unsigned char>(v, u) || !Finite(q)) continue;
      cloud->push_back(pcl::PointXYZ(q[0], q[1], q[2]));
      pixel_of.emplace_back(u, v);
    }
  std::vector<bool> taken(cloud->size(), false);
  // Normals once, on every candidate (the shaft's neighbourhoods do not change between rounds).
  auto all_normals = pcl::make_shared<pcl::PointCloud<pcl::Normal>>();
  if (static_cast<int>(cloud->size()) >= p.min_instrument_points) {
    pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal> ne;
    ne.setSearchMethod(pcl::make_shared<pcl::search::KdTree<pcl::PointXYZ>>());
    ne.setInputCloud(cloud);
    ne.setKSearch(p.normal_neighbours);
    ne.compute(*all_normals);
  }
  // Fewer candidates than an instrument needs: no normals were computed, and no instrument is
  // looked for (the loop below reads a normal per candidate).
  const int rounds = all_normals->size() == cloud->size() && !cloud->empty() ? p.max_instruments : 0;
  for (int k = 0; k < rounds; ++k) {
    auto sub = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
    auto normals = pcl::make_shared<pcl::PointCloud<pcl::Normal>>();
    std::vector<int> sub_to_all;
    for (std::size_t i = 0; i < cloud->size(); ++i)
      if (!taken[i] && std::isfinite((*all_normals)[i].normal_x)) {
        sub->push_back((*cloud)[i]);
        normals->push_back((*all_normals)[i]);
        sub_to_all.push_back(static_cast<int>(i));
      }
    if (static_cast<int>(sub->size()) < p.min_instrument_points) break;

    pcl::SACSegmentationFromNormals<pcl::PointXYZ, pcl::Normal> seg;
    seg.setOptimizeCoefficients(true);
    seg.setModelType(pcl::SACMODEL_CYLINDER);
    seg.setMethodType(pcl::SAC_RANSAC);
    seg.setNormalDistanceWeight(p.normal_distance_weight);
    seg.setMaxIterations(p.ransac_iterations);
    seg.setNumberOfThreads(1);  // OpenMP start-up per call costs more than it saves on ~1,500 points
    seg.setDistanceThreshold(p.cylinder_distance_m);
    seg.setRadiusLimits(p.min_radius_m, p.max_radius_m);
    // RANSAC on every other candidate (half the cost of the hypotheses), then the inliers among
    // all candidates (the same normal-weighted distance) and a least-squares fit on them.
    auto half = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
    auto half_normals = pcl::make_shared<pcl::PointCloud<pcl::Normal>>();
    for (std::size_t i = 0; i < sub->size(); i += 2) {
      half->push_back((*sub)[i]);
      half_normals->push_back((*normals)[i]);
    }
    seg.setInputCloud(half);
    seg.setInputNormals(half_normals);
    pcl::PointIndices half_inliers;
    pcl::ModelCoefficients coeff;
    seg.segment(half_inliers, coeff);
    if (static_cast<int>(half_inliers.indices.size()) < p.min_instrument_points / 2 || coeff.values.size() != 7) break;
    pcl::PointIndices inliers;
    {
      pcl::SampleConsensusModelCylinder<pcl::PointXYZ, pcl::Normal> model(sub);
      model.setInputNormals(normals);
      model.setNormalDistanceWeight(p.normal_distance_weight);
      Eigen::VectorXf c(7), refined(7);
      for (int i = 0; i < 7; ++i) c[i] = coeff.values[i];
      pcl::Indices in;
      model.selectWithinDistance(c, p.cylinder_distance_m, in);
      KeepLargestContiguousRun(*sub, c, p.max_inlier_gap_m, &in);
      // Fitted with the known tools (fit_known_tools), a fit is of a known tool or of another
      // shaft, not both: where its inliers are mixed, the larger part is kept and the rest stays
      // a candidate (a fit of the commanded tool ran on into two instruments' jaws beside its tip).
      if (p.fit_known_tools && !known_C.empty()) {
        pcl::Indices on_known, off_known;
        for (const int i : in)
          (known_px.at<unsigned char>(pixel_of[sub_to_all[i]]) ? on_known : off_known).push_back(i);
        if (!on_known.empty() && !off_known.empty()) in = on_known.size() >= off_known.size() ? on_known : off_known;
      }
      if (static_cast<int>(in.size()) < p.min_instrument_points) break;
      // The least-squares fit (numerically differentiated Levenberg–Marquardt) on at most 1,000
      // evenly spread inliers: more adds time, not accuracy.
      pcl::Indices fit_set;
      const std::size_t step = std::max<std::size_t>(1, in.size() / 1000);
      for (std::size_t i = 0; i < in.size(); i += step) fit_set.push_back(in[i]);
      model.optimizeModelCoefficients(fit_set, c, refined);
      if (refined.allFinite() && refined[6] >= p.min_radius_m && refined[6] <= p.max_radius_m)
        for (int i = 0; i < 7; ++i) coeff.values[i] = refined[i];
      inliers.indices.assign(in.begin(), in.end());
    }

    InstrumentDetection det;
    det.axis_point_C = Vec3(coeff.values[0], coeff.values[1], coeff.values[2]);
    det.axis_dir_C = Vec3(coeff.values[3], coeff.values[4], coeff.values[5]).normalized();
    det.radius_m = coeff.values[6];
    det.inliers = static_cast<int>(inliers.indices.size());
    double tmin = std::numeric_limits<double>::infinity(), tmax = -tmin;
    cv::Point px_min, px_max;
    for (const int i : inliers.indices) {
      const auto& q = (*sub)[i];
      const double t = (Vec3(q.x, q.y, q.z) - det.axis_point_C).dot(det.axis_dir_C);
      if (t < tmin) { tmin = t; px_min = pixel_of[sub_to_all[i]]; }
      if (t > tmax) { tmax = t; px_max = pixel_of[sub_to_all[i]]; }
    }
    // A shaft is long: a "cylinder" shorter than two diameters is a blob of grey tissue.
    if (tmax - tmin < 4.0 * det.radius_m) {
      for (const int i : inliers.indices) taken[sub_to_all[i]] = true;
      continue;
    }
    // The trocar side leaves the image: the end nearer the border is the base.
    if (BorderDistance(px_max, size) < BorderDistance(px_min, size)) {
      det.axis_dir_C = -det.axis_dir_C;
      std::swap(tmin, tmax);
      tmin = -tmin;
      tmax = -tmax;
    }
    det.base_C = det.axis_point_C + tmin * det.axis_dir_C;
    det.tip_C = det.axis_point_C + tmax * det.axis_dir_C;
    // Remove every candidate of this tool (inliers and its jaws near the axis, as far as the
    // labels reach) before the next fit; what lies on the axis' continuation stays a candidate.
    const double reach_m = (det.tip_C - det.base_C).norm() + p.tip_extension_m + 2.0 * p.label_margin_m;
    for (std::size_t i = 0; i < cloud->size(); ++i) {
      const Vec3 q((*cloud)[i].x, (*cloud)[i].y, (*cloud)[i].z);
      const double t = (q - det.base_C).dot(det.axis_dir_C);
      const double r = (q - det.base_C - t * det.axis_dir_C).norm();
      if (t >= -2.0 * p.label_margin_m && t <= reach_m && r <= det.radius_m + 2.0 * p.label_margin_m) taken[i] = true;
    }
    out.instruments.push_back(det);
  }
  const auto t2 = Clock::now();

  // 3. Labels: the tools by geometry (and their metal-coloured wrist and jaws in line with the
  // shaft beyond its fitted end); the rest with depth is tissue.
  std::vector<double> reach(out.instruments.size());  // the farthest labelled point along each axis
  for (std::size_t k = 0; k < reach.size(); ++k) reach[k] = (out.instruments[k].tip_C - out.instruments[k].base_C).norm();
  for (int v = 0; v < size.height; ++v) {
    const auto* q = points_C.ptr<cv::Vec3f>(v);
    const auto* mk = mask.ptr<unsigned char>(v);
    auto* l = out.labels.ptr<std::uint16_t>(v);
    for (int u = 0; u < size.width; ++u) {
      if (!Finite(q[u])) continue;
      l[u] = kLabelTissue;
      const Vec3 x(q[u][0], q[u][1], q[u][2]);
      for (std::size_t k = 0; k < out.instruments.size(); ++k) {
        const InstrumentDetection& d = out.instruments[k];
        const double t = (x - d.base_C).dot(d.axis_dir_C);
        const double len = (d.tip_C - d.base_C).norm() + (mk[u] ? p.tip_extension_m : 0.0);
        if (t < -p.label_margin_m || t > len + p.label_margin_m) continue;
        if ((x - d.base_C - t * d.axis_dir_C).norm() <= d.radius_m + p.label_margin_m) {
          l[u] = static_cast<std::uint16_t>(kLabelFirstInstrument + k);
          ++out.instruments[k].pixels;
          reach[k] = std::max(reach[k], t);
          break;
        }
      }
    }
  }
  for (std::size_t k = 0; k < reach.size(); ++k) {
    InstrumentDetection& d = out.instruments[k];
    d.end_C = d.base_C + std::min(reach[k], (d.tip_C - d.base_C).norm() + p.tip_extension_m) * d.axis_dir_C;
  }
  // Pixels without depth (the left band only one camera sees, stereo holes on bright metal) in a
  // metal-coloured blob that a fitted tool occupies belong to that tool.
  if (!out.instruments.empty()) {
    const int n = static_cast<int>(keep.size());
    std::vector<std::vector<int>> votes(static_cast<std::size_t>(n), std::vector<int>(out.instruments.size(), 0));
    for (int v = 0; v < size.height; ++v) {
      const auto* b = blobs.ptr<int>(v);
      const auto* l = out.labels.ptr<std::uint16_t>(v);
      for (int u = 0; u < size.width; ++u)
        if (keep[b[u]] && l[u] >= kLabelFirstInstrument && l[u] < kLabelTissue) ++votes[b[u]][l[u] - kLabelFirstInstrument];
    }
    std::vector<int> owner(static_cast<std::size_t>(n), -1);
    for (int c = 1; c < n; ++c) {
      const auto it = std::max_element(votes[c].begin(), votes[c].end());
      if (*it > 0) owner[c] = static_cast<int>(it - votes[c].begin());
    }
    for (int v = 0; v < size.height; ++v) {
      const auto* b = blobs.ptr<int>(v);
      auto* l = out.labels.ptr<std::uint16_t>(v);
      for (int u = 0; u < size.width; ++u)
        if (l[u] == kLabelUnknown && owner[b[u]] >= 0) {
          l[u] = static_cast<std::uint16_t>(kLabelFirstInstrument + owner[b[u]]);
          ++out.instruments[owner[b[u]]].pixels;
        }
    }
  }
  const auto t3 = Clock::now();

  // 4. Organs: Euclidean connected components of the tissue on the organised grid.
  const int s = p.organ_stride_px;
  auto grid = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>((size.width + s - 1) / s, (size.height + s - 1) / s);
  grid->is_dense = false;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (int gv = 0; gv < static_cast<int>(grid->height); ++gv)
    for (int gu = 0; gu < static_cast<int>(grid->width); ++gu) {
      const int u = gu * s, v = gv * s;
      const cv::Vec3f q = points_C.at<cv::Vec3f>(v, u);
      auto& g = grid->at(gu, gv);
      if (out.labels.at<std::uint16_t>(v, u) == kLabelTissue) g = pcl::PointXYZ(q[0], q[1], q[2]);
      else g = pcl::PointXYZ(nan, nan, nan);
    }
  auto comparator = pcl::make_shared<pcl::EuclideanClusterComparator<pcl::PointXYZ, pcl::Label>>();
  comparator->setInputCloud(grid);
  comparator->setDistanceThreshold(static_cast<float>(p.organ_cluster_distance_m), false);
  pcl::OrganizedConnectedComponentSegmentation<pcl::PointXYZ, pcl::Label> occ(comparator);
  occ.setInputCloud(grid);
  pcl::PointCloud<pcl::Label> cluster_labels;
  std::vector<pcl::PointIndices> clusters;
  occ.segment(cluster_labels, clusters);
  std::vector<std::pair<std::size_t, std::size_t>> by_size;  // (size, cluster)
  const std::size_t min_grid = std::max<std::size_t>(1, static_cast<std::size_t>(p.min_organ_pixels / (s * s)));
  for (std::size_t c = 0; c < clusters.size(); ++c)
    if (clusters[c].indices.size() >= min_grid) by_size.emplace_back(clusters[c].indices.size(), c);
  std::sort(by_size.rbegin(), by_size.rend());
  const std::size_t max_organs = std::numeric_limits<std::uint16_t>::max() - kLabelFirstOrgan;
  cv::Mat organ_grid(static_cast<int>(grid->height), static_cast<int>(grid->width), CV_16UC1, cv::Scalar(0));
  for (std::size_t k = 0; k < by_size.size() && k < max_organs; ++k)
    for (const int idx : clusters[by_size[k].second].indices)
      organ_grid.at<std::uint16_t>(idx / static_cast<int>(grid->width), idx % static_cast<int>(grid->width)) =
          static_cast<std::uint16_t>(kLabelFirstOrgan + k);
  out.organs = static_cast<int>(std::min(by_size.size(), max_organs));
  for (int v = 0; v < size.height; ++v) {
    auto* l = out.labels.ptr<std::uint16_t>(v);
    const auto* g = organ_grid.ptr<std::uint16_t>(v / s);
    for (int u = 0; u < size.width; ++u)
      if (l[u] == kLabelTissue && g[u / s] != 0) l[u] = g[u / s];
  }
  const auto t4 = Clock::now();
  out.timings = {Ms(t0, t1), Ms(t1, t2), Ms(t2, t3), Ms(t3, t4), Ms(t0, t4)};
  return out;
}

RcmEstimate EstimateRcm(const std::vector<Vec3>& points, const std::vector<Vec3>& dirs) {
  RcmEstimate e;
  e.lines = static_cast<int>(std::min(points.size(), dirs.size()));
  if (e.lines < 2) return e;
  // Σ (I − d dᵀ)(x − a) = 0: the normal equations of the squared distances to the lines.
  Mat3 A = Mat3::Zero();
  Vec3 b = Vec3::Zero();
  for (int i = 0; i < e.lines; ++i) {
    const double n = dirs[i].norm();
    if (!(n > 0.0)) return e;
    const Vec3 d = dirs[i] / n;
    const Mat3 P = Mat3::Identity() - d * d.transpose();
    A += P;
    b += P * points[i];
  }
  const Eigen::SelfAdjointEigenSolver<Mat3> eig(A / e.lines);
  e.min_eigenvalue = eig.eigenvalues()(0);
  if (e.min_eigenvalue < 1e-6) return e;  // lines within ~0.1° of parallel: no intersection
  e.point = A.ldlt().solve(b);
  double sq = 0.0;
  for (int i = 0; i < e.lines; ++i) {
    const Vec3 d = dirs[i].normalized();
    const Vec3 r = (e.point - points[i]) - (e.point - points[i]).dot(d) * d;
    sq += r.squaredNorm();
  }
  e.rms_distance_m = std::sqrt(sq / e.lines);
  e.valid = true;
  return e;
}

void TurnRound(InstrumentDetection* d) noexcept {
  std::swap(d->base_C, d->tip_C);
  d->axis_dir_C = -d->axis_dir_C;
  d->end_C = d->tip_C;
}

std::vector<int> RcmTracker::Add(std::vector<InstrumentDetection>* detections) {
  std::vector<int> ids(detections->size(), -1);
  std::vector<bool> used(tracks_.size(), false);
  for (std::size_t k = 0; k < detections->size(); ++k) {
    InstrumentDetection& d = (*detections)[k];
    int best = -1;
    double best_dist = params_.max_line_distance_m;
    for (std::size_t t = 0; t < tracks_.size(); ++t) {
      if (used[t] || tracks_[t].dirs.empty()) continue;
      const Vec3& a = tracks_[t].points.back();
      const Vec3& u = tracks_[t].dirs.back();
      if (std::acos(std::min(1.0, std::abs(u.dot(d.axis_dir_C)))) > params_.max_angle_change_rad) continue;
      const Vec3 r = d.tip_C - a;
      const double dist = (r - r.dot(u) * u).norm();
      if (dist <= best_dist) {
        best_dist = dist;
        best = static_cast<int>(t);
      }
    }
    if (best >= 0 && tracks_[best].dirs.back().dot(d.axis_dir_C) < 0.0) TurnRound(&d);
    if (best < 0) {
      tracks_.push_back(Track{next_id_++, {}, {}, 0, {}});
      used.push_back(false);
      best = static_cast<int>(tracks_.size()) - 1;
    }
    Track& tr = tracks_[best];
    used[best] = true;
    tr.points.push_back(d.tip_C);
    tr.dirs.push_back(d.axis_dir_C);
    if (static_cast<int>(tr.points.size()) > params_.history) {
      tr.points.erase(tr.points.begin());
      tr.dirs.erase(tr.dirs.begin());
    }
    tr.missed = 0;
    tr.rcm = static_cast<int>(tr.points.size()) >= params_.min_frames ? EstimateRcm(tr.points, tr.dirs) : RcmEstimate{};
    ids[k] = tr.id;
  }
  for (std::size_t t = 0; t < tracks_.size(); ++t)
    if (!used[t]) ++tracks_[t].missed;
  std::erase_if(tracks_, [&](const Track& tr) { return tr.missed > params_.max_missed_frames; });
  return ids;
}

void ToPclCloud(const cv::Mat& points_C, const cv::Mat& colour, pcl::PointCloud<pcl::PointXYZRGB>* cloud) {
  if (points_C.type() != CV_32FC3 || colour.type() != CV_8UC3 || points_C.size() != colour.size())
    throw ConfigError("ToPclCloud: expected CV_32FC3 points and CV_8UC3 colour of one size");
  cloud->width = static_cast<std::uint32_t>(points_C.cols);
  cloud->height = static_cast<std::uint32_t>(points_C.rows);
  cloud->is_dense = false;
  cloud->points.resize(points_C.total());
  for (int v = 0; v < points_C.rows; ++v) {
    const auto* p = points_C.ptr<cv::Vec3f>(v);
    const auto* c = colour.ptr<cv::Vec3b>(v);
    pcl::PointXYZRGB* o = &cloud->points[static_cast<std::size_t>(v) * points_C.cols];
    for (int u = 0; u < points_C.cols; ++u) {
      o[u].x = p[u][0];
      o[u].y = p[u][1];
      o[u].z = p[u][2];
      o[u].b = c[u][0];
      o[u].g = c[u][1];
      o[u].r = c[u][2];
      o[u].a = 255;
    }
  }
}

}  // namespace trocar::perception
