#include "trocar/mapping/tissue_map.hpp"

#include <octomap/AbstractOcTree.h>
#include <octomap/OcTree.h>

#include <cmath>
#include <istream>
#include <ostream>

#include "trocar/common/assert.hpp"

namespace trocar::mapping {

struct TissueMap::Impl {
  std::unique_ptr<octomap::OcTree> tree;
};

namespace {
octomap::point3d ToOcto(const Vec3& v) {
  return {static_cast<float>(v.x()), static_cast<float>(v.y()), static_cast<float>(v.z())};
}
Vec3 FromOcto(const octomap::point3d& p) { return {p.x(), p.y(), p.z()}; }
bool Probability(double p) { return p > 0.0 && p < 1.0; }
}  // namespace

TissueMap::TissueMap(const TissueMapParams& p) : impl_(std::make_unique<Impl>()) {
  TROCAR_THROW_UNLESS(p.resolution_m > 0.0, "resolution_m=", p.resolution_m);
  TROCAR_THROW_UNLESS(p.max_range_m > 0.0, "max_range_m=", p.max_range_m);
  TROCAR_THROW_UNLESS(Probability(p.prob_hit) && p.prob_hit > 0.5, "prob_hit=", p.prob_hit);
  TROCAR_THROW_UNLESS(Probability(p.prob_miss) && p.prob_miss < 0.5, "prob_miss=", p.prob_miss);
  TROCAR_THROW_UNLESS(Probability(p.clamp_min) && Probability(p.clamp_max) &&
                          p.clamp_min < 0.5 && p.clamp_max > 0.5,
                      "clamp_min=", p.clamp_min, " clamp_max=", p.clamp_max);
  impl_->tree = std::make_unique<octomap::OcTree>(p.resolution_m);
  impl_->tree->setProbHit(p.prob_hit);
  impl_->tree->setProbMiss(p.prob_miss);
  impl_->tree->setClampingThresMin(p.clamp_min);
  impl_->tree->setClampingThresMax(p.clamp_max);
  max_range_ = p.max_range_m;
  clear_band_ = p.clear_band_m;
  discretize_ = p.discretize;
  TROCAR_THROW_UNLESS(p.clear_band_m >= 0.0, "clear_band_m=", p.clear_band_m);
}

TissueMap::TissueMap(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
TissueMap::~TissueMap() = default;
TissueMap::TissueMap(TissueMap&&) noexcept = default;
TissueMap& TissueMap::operator=(TissueMap&&) noexcept = default;

void TissueMap::Integrate(std::span<const Vec3> points_W, std::span<const PointLabel> labels,
                          const Vec3& sensor_origin_W) {
  TROCAR_THROW_UNLESS(labels.empty() || labels.size() == points_W.size(),
                      "labels.size()=", labels.size(), " points.size()=", points_W.size());
  auto& t = *impl_->tree;
  octomap::KeySet hits, misses;
  octomap::KeyRay ray;
  const octomap::point3d origin = ToOcto(sensor_origin_W);
  for (std::size_t i = 0; i < points_W.size(); ++i) {
    if (!labels.empty() && labels[i] != PointLabel::kTissue) continue;
    const Vec3& p = points_W[i];
    if (!p.allFinite()) continue;
    const Vec3 d = p - sensor_origin_W;
    const double range = d.norm();
    if (!(range > 0.0)) continue;
    const Vec3 u = d / range;
    const bool in_range = range <= max_range_;
    const double end_range = in_range ? range : max_range_;
    const Vec3 end = sensor_origin_W + end_range * u;
    octomap::OcTreeKey end_key;
    if (!t.coordToKeyChecked(ToOcto(end), end_key)) continue;
    if (in_range) {
      if (discretize_ && hits.count(end_key)) continue;  // this voxel's ray is already in
      hits.insert(end_key);
    }
    const double start_range = clear_band_ > 0.0 ? std::max(0.0, end_range - clear_band_) : 0.0;
    const octomap::point3d start = start_range > 0.0 ? ToOcto(sensor_origin_W + start_range * u) : origin;
    if (t.computeRayKeys(start, ToOcto(end), ray)) {
      for (const octomap::OcTreeKey& k : ray) misses.insert(k);
    }
  }
  for (const octomap::OcTreeKey& k : misses) {
    if (!hits.count(k)) t.updateNode(k, false, true);
  }
  for (const octomap::OcTreeKey& k : hits) t.updateNode(k, true, true);
  t.updateInnerOccupancy();
}

void TissueMap::MarkOccupied(std::span<const Vec3> points_W) {
  auto& t = *impl_->tree;
  for (const Vec3& p : points_W) t.updateNode(ToOcto(p), t.getClampingThresMaxLog(), true);
  t.updateInnerOccupancy();
}

bool TissueMap::IsOccupied(const Vec3& p) const {
  const octomap::OcTreeNode* n = impl_->tree->search(ToOcto(p));
  return n != nullptr && impl_->tree->isNodeOccupied(n);
}

std::vector<VoxelBox> TissueMap::OccupiedLeaves() const {
  std::vector<VoxelBox> out;
  const auto& t = *impl_->tree;
  for (auto it = t.begin_leafs(), end = t.end_leafs(); it != end; ++it) {
    if (t.isNodeOccupied(*it)) out.push_back({FromOcto(it.getCoordinate()), it.getSize()});
  }
  return out;
}

std::size_t TissueMap::NumOccupiedLeaves() const {
  std::size_t n = 0;
  const auto& t = *impl_->tree;
  for (auto it = t.begin_leafs(), end = t.end_leafs(); it != end; ++it) n += t.isNodeOccupied(*it);
  return n;
}

double TissueMap::resolution_m() const { return impl_->tree->getResolution(); }

std::optional<Vec3> TissueMap::CastRayOctomap(const Vec3& origin, const Vec3& dir,
                                              double max_range) const {
  octomap::point3d end;
  if (impl_->tree->castRay(ToOcto(origin), ToOcto(dir), end, true, max_range)) return FromOcto(end);
  return std::nullopt;
}

TissueMap TissueMap::ReadBinary(std::istream& in) {
  auto impl = std::make_unique<Impl>();
  impl->tree = std::make_unique<octomap::OcTree>(0.1);
  TROCAR_THROW_UNLESS(in.good() && impl->tree->readBinary(in),
                      "not a readable binary OctoMap (.bt) stream");
  TissueMap m(std::move(impl));
  m.max_range_ = TissueMapParams{}.max_range_m;
  return m;
}

TissueMap TissueMap::ReadFull(std::istream& in) {
  std::unique_ptr<octomap::AbstractOcTree> abstract(octomap::AbstractOcTree::read(in));
  auto* tree = dynamic_cast<octomap::OcTree*>(abstract.get());
  TROCAR_THROW_UNLESS(tree != nullptr, "not a readable OcTree (.ot) stream");
  abstract.release();
  auto impl = std::make_unique<Impl>();
  impl->tree.reset(tree);
  TissueMap m(std::move(impl));
  m.max_range_ = TissueMapParams{}.max_range_m;
  return m;
}

void TissueMap::WriteBinary(std::ostream& out) const {
  TROCAR_THROW_UNLESS(impl_->tree->writeBinaryConst(out) && out.good(), "writing .bt failed");
}

void TissueMap::WriteFull(std::ostream& out) const {
  TROCAR_THROW_UNLESS(impl_->tree->write(out) && out.good(), "writing .ot failed");
}

const void* TissueMap::octree() const { return impl_->tree.get(); }

}  // namespace trocar::mapping
