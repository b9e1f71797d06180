#include "trocar/mapping/tissue_map.hpp"

#include <octomap/AbstractOcTree.h>
#include <octomap/OcTree.h>

#include <cmath>
#include <istream>
#include <iterator>
#include <algorithm>
#include <array>
#include <sstream>
#include <ostream>
#include <string>
#include <unordered_map>

#include "trocar/common/assert.hpp"
#include "trocar/common/status.hpp"
#include "internal/voxel_grid.hpp"

namespace trocar::mapping {
namespace {
octomap::point3d ToOcto(const Vec3& v) {
  return {static_cast<float>(v.x()), static_cast<float>(v.y()), static_cast<float>(v.z())};
}
Vec3 FromOcto(const octomap::point3d& p) { return {p.x(), p.y(), p.z()}; }

// The most finest-resolution voxels a read map may stand for. A perceived tissue surface 0.3 m
// across at 1 mm is about 10^5 voxels, the same volume filled solid 2.7 * 10^7; 10^7 keeps every
// real map and refuses a file of a few bytes whose pruned leaves stand for 2^48 voxels (it would
// take hours and the memory of the machine to mirror).
constexpr double kMaxMirroredVoxels = 1e7;
// Nodes of a map file (OctoMap allocates about 40 bytes per node: 2e7 is under 1 GB; the shared
// FR-079 corridor map geb079.bt has 532 566).
constexpr long long kMaxTreeNodes = 20000000;
}  // namespace

struct TissueMap::Impl {
  std::unique_ptr<octomap::OcTree> tree;
  TissueMapParams params;
  internal::VoxelGrid occupied;  // mirror of the tree's occupied leaves, finest voxels
  bool inner_dirty = false;      // inner nodes not yet updated since the last lazy updates

  [[nodiscard]] double res() const { return tree->getResolution(); }
  static internal::VoxelIndex Index(const octomap::OcTreeKey& k) {
    constexpr int kOff = 32768;  // octomap's tree_max_val at depth 16
    return {static_cast<std::int32_t>(k[0]) - kOff, static_cast<std::int32_t>(k[1]) - kOff,
            static_cast<std::int32_t>(k[2]) - kOff};
  }
  static octomap::OcTreeKey Key(const internal::VoxelIndex& v) {
    constexpr int kOff = 32768;
    return octomap::OcTreeKey(static_cast<octomap::key_type>(v.x + kOff),
                              static_cast<octomap::key_type>(v.y + kOff),
                              static_cast<octomap::key_type>(v.z + kOff));
  }

  // Updates one voxel by `log_odds` (OctoMap clamps) and the mirror; records a flip.
  void Update(const octomap::OcTreeKey& key, float log_odds, IntegrateStats* stats,
              std::vector<VoxelChange>* changes) {
    const internal::VoxelIndex v = Index(key);
    const bool was = occupied.Contains(v);
    const octomap::OcTreeNode* n = tree->updateNode(key, log_odds, /*lazy_eval=*/true);
    const bool now = n != nullptr && tree->isNodeOccupied(n);
    if (was == now) return;
    occupied.Assign(v, now);
    (now ? stats->became_occupied : stats->became_free) += 1;
    if (changes) changes->push_back({internal::CentreOf(v, res()), now});
  }

  // Rebuilds the mirror from the tree's leaves (after a read). A pruned occupied leaf stands for
  // all the finest voxels inside it: a file whose leaves stand for more than kMaxMirroredVoxels is
  // refused before any is mirrored (one leaf at the tree's root is 2^48 voxels).
  void MirrorLeaves(std::string_view source) {
    occupied.clear();
    const double r = res();
    double voxels = 0.0;
    for (auto it = tree->begin_leafs(), end = tree->end_leafs(); it != end; ++it) {
      if (tree->isNodeOccupied(*it)) voxels += std::pow(std::round(it.getSize() / r), 3.0);
    }
    if (voxels > kMaxMirroredVoxels) {
      throw ConfigError(std::string(source) + ": its occupied leaves stand for " + ::trocar::internal::ValueText(voxels) +
                        " voxels of " + ::trocar::internal::ValueText(r) + " m, more than the " +
                        ::trocar::internal::ValueText(kMaxMirroredVoxels) + " trocar mirrors");
    }
    for (auto it = tree->begin_leafs(), end = tree->end_leafs(); it != end; ++it) {
      if (!tree->isNodeOccupied(*it)) continue;
      const int n = static_cast<int>(std::lround(it.getSize() / r));  // finest voxels per edge
      const Vec3 lo = FromOcto(it.getCoordinate()) - Vec3::Constant(0.5 * it.getSize() - 0.5 * r);
      const internal::VoxelIndex first = internal::IndexOf(lo, r);
      for (int x = 0; x < n; ++x) {
        for (int y = 0; y < n; ++y) {
          for (int z = 0; z < n; ++z) occupied.Assign({first.x + x, first.y + y, first.z + z}, true);
        }
      }
    }
  }

  // A hit's log-odds: OctoMap's, times the mean weight of the voxel's points (summed `weight` over
  // `count`), floored at min_hit_weight; unweighted (count 0) OctoMap's own.
  [[nodiscard]] float HitLogOdds(double weight, std::uint32_t count) const {
    const float l = tree->getProbHitLog();
    if (count == 0) return l;
    return l * static_cast<float>(std::max(params.min_hit_weight, std::min(1.0, weight / count)));
  }

  void IntegrateRays(std::span<const Vec3> points, std::span<const PointLabel> labels, std::span<const float> weights,
                     const Vec3& origin_W, IntegrateStats* stats, std::vector<VoxelChange>* changes);
  void IntegrateProjective(std::span<const Vec3> points, std::span<const PointLabel> labels,
                           std::span<const float> weights, const Vec3& origin_W, IntegrateStats* stats,
                           std::vector<VoxelChange>* changes);
};

namespace {
bool Probability(double p) { return p > 0.0 && p < 1.0; }
bool Usable(std::span<const PointLabel> labels, std::size_t i) {
  return labels.empty() || labels[i] == PointLabel::kTissue;
}
// A point's weight in [0, 1]; NaN is 0.
double WeightOf(std::span<const float> weights, std::size_t i) {
  const float w = weights[i];
  return std::isfinite(w) ? std::clamp(static_cast<double>(w), 0.0, 1.0) : 0.0;
}
}  // namespace

TissueMap::TissueMap(const TissueMapParams& p) : impl_(std::make_unique<Impl>()) {
  TROCAR_PARAM_UNLESS(p.resolution_m > 0.0 && std::isfinite(p.resolution_m), "TissueMapParams.resolution_m",
                      p.resolution_m, "must be > 0");
  TROCAR_PARAM_UNLESS(p.max_range_m > 0.0 && std::isfinite(p.max_range_m), "TissueMapParams.max_range_m", p.max_range_m,
                      "must be > 0");
  TROCAR_PARAM_UNLESS(Probability(p.prob_hit) && p.prob_hit > 0.5, "TissueMapParams.prob_hit", p.prob_hit,
                      "must be in (0.5, 1)");
  TROCAR_PARAM_UNLESS(Probability(p.prob_miss) && p.prob_miss < 0.5, "TissueMapParams.prob_miss", p.prob_miss,
                      "must be in (0, 0.5)");
  TROCAR_PARAM_UNLESS(Probability(p.clamp_min) && p.clamp_min < 0.5, "TissueMapParams.clamp_min", p.clamp_min,
                      "must be in (0, 0.5)");
  TROCAR_PARAM_UNLESS(Probability(p.clamp_max) && p.clamp_max > 0.5, "TissueMapParams.clamp_max", p.clamp_max,
                      "must be in (0.5, 1)");
  TROCAR_PARAM_UNLESS(p.clear_band_m >= 0.0 && std::isfinite(p.clear_band_m), "TissueMapParams.clear_band_m",
                      p.clear_band_m, "must be >= 0");
  TROCAR_PARAM_UNLESS(p.occupancy_threshold > 0.0 && p.occupancy_threshold < p.clamp_max,
                      "TissueMapParams.occupancy_threshold", p.occupancy_threshold, "must be in (0, clamp_max)");
  TROCAR_PARAM_UNLESS(p.min_hit_weight > 0.0 && p.min_hit_weight <= 1.0, "TissueMapParams.min_hit_weight",
                      p.min_hit_weight, "must be in (0, 1]");
  impl_->tree = std::make_unique<octomap::OcTree>(p.resolution_m);
  impl_->tree->setProbHit(p.prob_hit);
  impl_->tree->setProbMiss(p.prob_miss);
  impl_->tree->setClampingThresMin(p.clamp_min);
  impl_->tree->setClampingThresMax(p.clamp_max);
  impl_->tree->setOccupancyThres(p.occupancy_threshold);
  impl_->params = p;
}

TissueMap::TissueMap(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
TissueMap::~TissueMap() = default;
TissueMap::TissueMap(TissueMap&&) noexcept = default;
TissueMap& TissueMap::operator=(TissueMap&&) noexcept = default;

IntegrateStats TissueMap::Integrate(std::span<const Vec3> points_W, std::span<const PointLabel> labels,
                                    const Vec3& sensor_origin_W, std::vector<VoxelChange>* changes,
                                    std::span<const float> weights) {
  TROCAR_THROW_UNLESS(labels.empty() || labels.size() == points_W.size(),
                      "labels.size()=", labels.size(), " points.size()=", points_W.size());
  TROCAR_THROW_UNLESS(weights.empty() || weights.size() == points_W.size(),
                      "weights.size()=", weights.size(), " points.size()=", points_W.size());
  TROCAR_THROW_UNLESS(sensor_origin_W.allFinite(), "sensor origin not finite");
  IntegrateStats stats;
  if (impl_->params.free_space == FreeSpace::kRayTraversal) {
    impl_->IntegrateRays(points_W, labels, weights, sensor_origin_W, &stats, changes);
  } else {
    impl_->IntegrateProjective(points_W, labels, weights, sensor_origin_W, &stats, changes);
  }
  impl_->inner_dirty = true;
  return stats;
}

void TissueMap::Impl::IntegrateRays(std::span<const Vec3> points_W, std::span<const PointLabel> labels,
                                    std::span<const float> weights, const Vec3& sensor_origin_W,
                                    IntegrateStats* stats, std::vector<VoxelChange>* changes) {
  auto& t = *tree;
  octomap::KeySet hits, misses;
  struct Evidence {
    double weight = 0.0;
    std::uint32_t count = 0;
  };
  std::unordered_map<octomap::OcTreeKey, Evidence, octomap::OcTreeKey::KeyHash> evidence;  // weighted only
  octomap::KeyRay ray;
  const octomap::point3d origin = ToOcto(sensor_origin_W);
  for (std::size_t i = 0; i < points_W.size(); ++i) {
    if (!Usable(labels, i)) continue;
    const Vec3& p = points_W[i];
    if (!p.allFinite()) continue;
    const Vec3 d = p - sensor_origin_W;
    const double range = d.norm();
    if (!(range > 0.0)) continue;
    const Vec3 u = d / range;
    const bool in_range = range <= params.max_range_m;
    const double end_range = in_range ? range : params.max_range_m;
    const Vec3 end = sensor_origin_W + end_range * u;
    octomap::OcTreeKey end_key;
    if (!t.coordToKeyChecked(ToOcto(end), end_key)) continue;
    if (in_range) {
      ++stats->points;
      if (!weights.empty()) {
        Evidence& e = evidence[end_key];
        e.weight += WeightOf(weights, i);
        ++e.count;
      }
      if (params.discretize && hits.count(end_key)) continue;  // this voxel's ray is already in
      hits.insert(end_key);
    }
    const double band = params.clear_band_m;
    const double start_range = band > 0.0 ? std::max(0.0, end_range - band) : 0.0;
    const octomap::point3d start = start_range > 0.0 ? ToOcto(sensor_origin_W + start_range * u) : origin;
    if (t.computeRayKeys(start, ToOcto(end), ray)) {
      for (const octomap::OcTreeKey& k : ray) misses.insert(k);
    }
  }
  for (const octomap::OcTreeKey& k : misses) {
    if (!hits.count(k)) Update(k, t.getProbMissLog(), stats, changes), ++stats->missed_voxels;
  }
  for (const octomap::OcTreeKey& k : hits) {
    const auto e = evidence.find(k);
    Update(k, e == evidence.end() ? HitLogOdds(0.0, 0) : HitLogOdds(e->second.weight, e->second.count), stats, changes);
  }
  stats->hit_voxels = hits.size();
}

// Projective carving (FreeSpace::kProjective). The viewing directions from the sensor are binned
// on the tangent plane of their mean direction (a virtual pinhole camera): a cell of angular
// size δ = res / (2 r̄) (r̄ the mean range) is half a voxel wide at the mean range, so the rays of
// the cell through an occupied voxel's centre pass through that voxel. Each cell keeps the
// nearest measured range; an occupied voxel whose far corner (centre range + ½√3 res) plus one
// voxel of noise margin is nearer than its cell's range is a miss. Cells without measurements
// clear nothing; hits win over misses in one frame, as in OctoMap's computeUpdate.
void TissueMap::Impl::IntegrateProjective(std::span<const Vec3> points_W,
                                          std::span<const PointLabel> labels, std::span<const float> weights,
                                          const Vec3& sensor_origin_W, IntegrateStats* stats,
                                          std::vector<VoxelChange>* changes) {
  const double r = res();
  const double max_range = params.max_range_m;
  // Pass 1: the mean direction and range of the points.
  Vec3 mean_dir = Vec3::Zero();
  double range_sum = 0.0;
  std::size_t n = 0;
  for (std::size_t i = 0; i < points_W.size(); ++i) {
    if (!Usable(labels, i) || !points_W[i].allFinite()) continue;
    const Vec3 d = points_W[i] - sensor_origin_W;
    const double range = d.norm();
    if (!(range > 0.0)) continue;
    mean_dir += d / range;
    range_sum += std::min(range, max_range);
    ++n;
  }
  if (n == 0) return;
  if (mean_dir.norm() < 1e-6) mean_dir = Vec3::UnitZ();
  const Vec3 z = mean_dir.normalized();
  const Vec3 x = (std::abs(z.x()) < 0.9 ? Vec3::UnitX() : Vec3::UnitY()).cross(z).normalized();
  const Vec3 y = z.cross(x);
  const double mean_range = range_sum / static_cast<double>(n);

  // Pass 2: hits (distinct voxels), and each binnable ray's tangent-plane coordinates and range
  // (kept for pass 3) with their extent.
  internal::VoxelGrid hit_set;
  std::vector<internal::VoxelIndex> hits;
  std::vector<double> hit_weight;        // weighted only: per hit, its points' summed weight
  std::vector<std::uint32_t> hit_count;  // and their number
  std::unordered_map<std::uint64_t, std::uint32_t> hit_slot;
  struct Sample {
    double u, v;
    float range;  // clamped to max_range
  };
  std::vector<Sample> samples;
  samples.reserve(n);
  double u_lo = INFINITY, u_hi = -INFINITY, v_lo = INFINITY, v_hi = -INFINITY;
  constexpr double kMinCos = 0.0871557427;  // rays more than 85° off the mean direction are not binned
  const auto tangent = [&](const Vec3& d, double* u, double* v) {
    const double dz = d.dot(z);
    if (dz < kMinCos * d.norm()) return false;
    *u = d.dot(x) / dz, *v = d.dot(y) / dz;
    return true;
  };
  for (std::size_t i = 0; i < points_W.size(); ++i) {
    if (!Usable(labels, i) || !points_W[i].allFinite()) continue;
    const Vec3 d = points_W[i] - sensor_origin_W;
    const double range = d.norm();
    if (!(range > 0.0)) continue;
    double u, v;
    if (tangent(d, &u, &v)) {
      u_lo = std::min(u_lo, u), u_hi = std::max(u_hi, u), v_lo = std::min(v_lo, v), v_hi = std::max(v_hi, v);
      samples.push_back({u, v, static_cast<float>(std::min(range, max_range))});
    }
    if (range > max_range) continue;
    ++stats->points;
    const internal::VoxelIndex k = internal::IndexOf(points_W[i], r);
    if (weights.empty()) {
      if (hit_set.Assign(k, true)) hits.push_back(k);
      continue;
    }
    const auto [slot, fresh] = hit_slot.try_emplace(internal::VoxelKeyOf(k), static_cast<std::uint32_t>(hits.size()));
    if (fresh) {
      hit_set.Assign(k, true);
      hits.push_back(k);
      hit_weight.push_back(0.0);
      hit_count.push_back(0);
    }
    hit_weight[slot->second] += WeightOf(weights, i);
    ++hit_count[slot->second];
  }

  // Pass 3: the nearest range per cell.
  std::vector<float> cell_range;
  int cols = 0, rows = 0;
  double delta = 0.0;
  if (u_lo <= u_hi) {
    constexpr int kMaxCells = 2048;  // per side; beyond, the cells grow (coarser carving)
    delta = std::max({0.5 * r / mean_range, (u_hi - u_lo) / kMaxCells, (v_hi - v_lo) / kMaxCells});
    cols = static_cast<int>((u_hi - u_lo) / delta) + 1;
    rows = static_cast<int>((v_hi - v_lo) / delta) + 1;
    cell_range.assign(static_cast<std::size_t>(cols) * static_cast<std::size_t>(rows), INFINITY);
    for (const Sample& smp : samples) {
      const auto c = static_cast<std::size_t>((smp.v - v_lo) / delta) * static_cast<std::size_t>(cols) +
                     static_cast<std::size_t>((smp.u - u_lo) / delta);
      cell_range[c] = std::min(cell_range[c], smp.range);
    }
  }

  // Pass 4: carve the occupied voxels seen through.
  std::vector<internal::VoxelIndex> misses;
  if (!cell_range.empty()) {
    const double far_corner = 0.8660254037844387 * r + r;  // ½√3 res + one voxel of margin
    const double band = params.clear_band_m;
    occupied.ForEach([&](const internal::VoxelIndex& k) {
      const Vec3 d = internal::CentreOf(k, r) - sensor_origin_W;
      double u, v;
      if (!tangent(d, &u, &v) || u < u_lo || v < v_lo) return;
      const auto cu = static_cast<std::size_t>((u - u_lo) / delta);
      const auto cv = static_cast<std::size_t>((v - v_lo) / delta);
      if (cu >= static_cast<std::size_t>(cols) || cv >= static_cast<std::size_t>(rows)) return;
      const double measured = cell_range[cv * static_cast<std::size_t>(cols) + cu];
      const double range = d.norm();
      if (!(range + far_corner < measured)) return;            // not seen through (or no data)
      if (band > 0.0 && range < measured - band) return;       // outside the clearing band
      if (!hit_set.Contains(k)) misses.push_back(k);
    });
  }
  for (const auto& k : misses) Update(Key(k), tree->getProbMissLog(), stats, changes);
  for (std::size_t h = 0; h < hits.size(); ++h) {
    const float l = weights.empty() ? HitLogOdds(0.0, 0) : HitLogOdds(hit_weight[h], hit_count[h]);
    Update(Key(hits[h]), l, stats, changes);
  }
  stats->missed_voxels = misses.size();
  stats->hit_voxels = hits.size();
}

void TissueMap::MarkOccupied(std::span<const Vec3> points_W) {
  auto& t = *impl_->tree;
  for (const Vec3& p : points_W) {
    octomap::OcTreeKey key;
    if (!t.coordToKeyChecked(ToOcto(p), key)) continue;
    t.updateNode(key, t.getClampingThresMaxLog(), true);
    impl_->occupied.Assign(Impl::Index(key), true);
  }
  impl_->inner_dirty = true;
}

std::vector<VoxelBox> TissueMap::OccupiedVoxels() const {
  std::vector<VoxelBox> out;
  out.reserve(impl_->occupied.size());
  const double r = impl_->res();
  impl_->occupied.ForEach([&](const internal::VoxelIndex& k) { out.push_back({internal::CentreOf(k, r), r}); });
  return out;
}

std::size_t TissueMap::NumOccupiedVoxels() const { return impl_->occupied.size(); }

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

namespace {

// The header of a .bt or .ot file (OctoMap's formats: a first comment line, then `id`, `size`,
// `res` and `data` lines): checked here, because OcTree::readBinary accepts another tree type's id
// with a warning, reads a header size of 0 as an empty map whatever data follows, and both readers
// take any resolution.
// Returns the header's node count and where the tree data starts.
std::pair<long long, std::size_t> CheckHeader(const std::string& bytes, std::string_view source, const std::string& first_line,
                                              const char* ext) {
  const std::string src(source);
  std::istringstream hs(bytes);
  std::string line;
  if (!std::getline(hs, line) || line.rfind(first_line, 0) != 0) {
    throw ConfigError(src + ": not a " + (std::string(ext) == ".bt" ? "binary OctoMap (.bt)" : "full OctoMap (.ot)") +
                      " file (its first line is not \"" + first_line + "\")");
  }
  std::string id;
  long long size = -1;
  double res = NAN;
  bool data = false;
  while (!data && std::getline(hs, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ls(line);
    std::string key;
    ls >> key;
    if (key == "id") ls >> id;
    else if (key == "size") ls >> size;
    else if (key == "res") ls >> res;
    else if (key == "data") data = true;
  }
  if (!data) throw ConfigError(src + ": " + ext + " header without a `data` line (truncated?)");
  if (id != "OcTree") throw ConfigError(src + ": id '" + id + "': trocar reads OcTree " + ext + " files only");
  if (!(res >= 1e-4 && res <= 10.0)) {
    throw ConfigError(src + ": res " + ::trocar::internal::ValueText(res) + ": must be in [0.0001, 10] m");
  }
  // Where the tree data starts: after the `data` line, or the end when that line ends the file
  // (tellg is -1 once the stream is exhausted; a fuzzed header without a final newline).
  const std::streamoff at = hs.tellg();
  const std::size_t data_at = at < 0 ? bytes.size() : static_cast<std::size_t>(at);
  const auto remaining = static_cast<long long>(bytes.size() - data_at);
  if (size < 0) throw ConfigError(src + ": " + ext + " header without a valid `size`");
  if (size == 0 && remaining > 0) {
    throw ConfigError(src + ": size 0 in the header but " + std::to_string(remaining) + " bytes of tree data follow");
  }
  if (size > kMaxTreeNodes) {
    throw ConfigError(src + ": size " + std::to_string(size) + " nodes, more than the " + std::to_string(kMaxTreeNodes) +
                      " a map may have");
  }
  return {size, data_at};
}

// Walks OctoMap's tree data before OctoMap reads it, which it does without bounds: it recurses as
// deep as the bytes say (a stack overflow for a crafted file), creates the nodes a cut stream's
// garbage describes, and reports a size mismatch only on stderr. Binary (.bt, readBinaryNode): per
// inner node two bytes, two bits per child (01 free leaf, 10 occupied leaf, 11 inner, 00 none);
// full (.ot, readNodesRecurs): per node its 4-byte value and one byte of child bits. The tree has
// 16 levels. Returns the nodes, root included; throws naming `source` when the data is cut off,
// deeper than 16 levels, or has more than kMaxTreeNodes nodes.
long long WalkTreeData(std::string_view data, bool binary, std::string_view source) {
  if (data.empty()) return 0;
  std::size_t at = 0;
  long long nodes = 1;  // the root
  const auto fail = [&](const std::string& what) { throw ConfigError(std::string(source) + ": tree data " + what); };
  // (depth, inner children still to visit) per level; children are visited in order, depth first.
  struct Level {
    int depth;
    std::array<bool, 8> inner;
    int next;
  };
  std::vector<Level> stack;
  const auto visit = [&](int depth) {
    if (depth > 16) fail("deeper than OctoMap's 16 levels at byte " + std::to_string(at));
    Level l{depth, {}, 0};
    if (binary) {
      if (data.size() - at < 2) fail("cut off after " + std::to_string(nodes) + " nodes");
      for (int half = 0; half < 2; ++half) {
        const auto bits = static_cast<unsigned char>(data[at + static_cast<std::size_t>(half)]);
        for (int i = 0; i < 4; ++i) {
          const unsigned code = (bits >> (2 * i)) & 3u;
          if (code != 0) ++nodes;
          l.inner[static_cast<std::size_t>(4 * half + i)] = code == 3u;
        }
      }
      at += 2;
    } else {
      if (data.size() - at < 5) fail("cut off after " + std::to_string(nodes) + " nodes");
      const auto bits = static_cast<unsigned char>(data[at + 4]);
      for (int i = 0; i < 8; ++i) l.inner[static_cast<std::size_t>(i)] = ((bits >> i) & 1u) != 0;
      at += 5;
    }
    if (nodes > kMaxTreeNodes) fail("of more than " + std::to_string(kMaxTreeNodes) + " nodes");
    stack.push_back(l);
  };
  visit(0);
  while (!stack.empty()) {
    Level& top = stack.back();
    while (top.next < 8 && !top.inner[static_cast<std::size_t>(top.next)]) ++top.next;
    if (top.next == 8) {
      stack.pop_back();
      continue;
    }
    ++top.next;
    if (!binary) ++nodes;  // a full stream counts each child as it is visited
    visit(top.depth + 1);
  }
  return nodes;
}

// The header's size against the data's nodes (OctoMap would print the mismatch and fail).
void CheckTreeData(const std::string& bytes, std::pair<long long, std::size_t> header, bool binary, std::string_view source) {
  const long long nodes = WalkTreeData(std::string_view(bytes).substr(header.second), binary, source);
  if (nodes != header.first) {
    throw ConfigError(std::string(source) + ": tree data of " + std::to_string(nodes) + " nodes, the header says " +
                      std::to_string(header.first) + " (cut or changed)");
  }
}

// The whole stream: both readers check the header before OctoMap parses the body.
std::string ReadAll(std::istream& in, std::string_view source) {
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) throw ConfigError(std::string(source) + ": cannot read");
  return bytes;
}

// OctoMap's readers report on std::cerr ("Reading binary octree type OcTree" on every read,
// "ERROR: Tree size mismatch: ..." on a bad one): captured while they run, so that a good read
// prints nothing and a bad one's reason joins the file's error instead of a loose console line.
class OctomapConsole {
 public:
  OctomapConsole() : old_(std::cerr.rdbuf(text_.rdbuf())) {}
  ~OctomapConsole() { std::cerr.rdbuf(old_); }
  OctomapConsole(const OctomapConsole&) = delete;
  OctomapConsole& operator=(const OctomapConsole&) = delete;
  // " (OctoMap: <its error lines>)", or "" when it said nothing but progress.
  [[nodiscard]] std::string Reason() const {
    std::string out;
    std::istringstream lines(text_.str());
    for (std::string line; std::getline(lines, line);) {
      if (line.empty() || line.rfind("Reading ", 0) == 0) continue;
      if (line.rfind("ERROR: ", 0) == 0) line.erase(0, 7);
      out += (out.empty() ? "" : "; ") + line;
      if (out.size() > 300) break;
    }
    return out.empty() ? out : " (OctoMap: " + out + ")";
  }

 private:
  std::ostringstream text_;
  std::streambuf* old_;
};

}  // namespace

TissueMap TissueMap::ReadBinary(std::istream& in, std::string_view source) {
  const std::string bytes = ReadAll(in, source);
  CheckTreeData(bytes, CheckHeader(bytes, source, "# Octomap OcTree binary file", ".bt"), true, source);
  auto impl = std::make_unique<Impl>();
  impl->tree = std::make_unique<octomap::OcTree>(0.1);
  std::istringstream body(bytes);
  const OctomapConsole console;
  if (!impl->tree->readBinary(body)) {
    throw ConfigError(std::string(source) + ": not a readable binary OctoMap (.bt) stream" + console.Reason());
  }
  impl->params.resolution_m = impl->tree->getResolution();
  impl->MirrorLeaves(source);
  return TissueMap(std::move(impl));
}

TissueMap TissueMap::ReadFull(std::istream& in, std::string_view source) {
  const std::string bytes = ReadAll(in, source);
  CheckTreeData(bytes, CheckHeader(bytes, source, "# Octomap OcTree file", ".ot"), false, source);
  std::istringstream body(bytes);
  const OctomapConsole console;
  std::unique_ptr<octomap::AbstractOcTree> abstract(octomap::AbstractOcTree::read(body));
  auto* tree = dynamic_cast<octomap::OcTree*>(abstract.get());
  if (tree == nullptr) throw ConfigError(std::string(source) + ": not a readable OcTree (.ot) stream" + console.Reason());
  abstract.release();
  auto impl = std::make_unique<Impl>();
  impl->tree.reset(tree);
  impl->params.resolution_m = impl->tree->getResolution();
  impl->MirrorLeaves(source);
  return TissueMap(std::move(impl));
}

TissueMap TissueMap::ReadFull(std::istream& in, const TissueMapParams& params) {
  TissueMap map(params);
  std::unique_ptr<octomap::AbstractOcTree> abstract(octomap::AbstractOcTree::read(in));
  auto* tree = dynamic_cast<octomap::OcTree*>(abstract.get());
  TROCAR_THROW_UNLESS(tree != nullptr, "not a readable OcTree (.ot) stream");
  abstract.release();
  map.impl_->tree.reset(tree);
  TROCAR_THROW_UNLESS(std::abs(tree->getResolution() - params.resolution_m) <= 1e-12, "the .ot stream's resolution ",
                      tree->getResolution(), " m is not resolution_m=", params.resolution_m);
  tree->setProbHit(params.prob_hit);
  tree->setProbMiss(params.prob_miss);
  tree->setClampingThresMin(params.clamp_min);
  tree->setClampingThresMax(params.clamp_max);
  tree->setOccupancyThres(params.occupancy_threshold);
  map.impl_->MirrorLeaves("the .ot stream");
  return map;
}

void TissueMap::WriteBinary(std::ostream& out) const {
  if (impl_->inner_dirty) impl_->tree->updateInnerOccupancy(), impl_->inner_dirty = false;
  TROCAR_THROW_UNLESS(impl_->tree->writeBinaryConst(out) && out.good(), "writing .bt failed");
}

void TissueMap::WriteBinaryData(std::ostream& out) const {
  if (impl_->inner_dirty) impl_->tree->updateInnerOccupancy(), impl_->inner_dirty = false;
  TROCAR_THROW_UNLESS(impl_->tree->writeBinaryData(out).good(), "writing the binary OctoMap data failed");
}

TissueMap TissueMap::ReadBinaryData(std::istream& in, double resolution_m) {
  TROCAR_THROW_UNLESS(resolution_m > 0.0 && std::isfinite(resolution_m), "resolution ", resolution_m, " m must be > 0");
  auto impl = std::make_unique<Impl>();
  impl->tree = std::make_unique<octomap::OcTree>(resolution_m);
  const std::string bytes = ReadAll(in, "the binary OctoMap data stream");
  WalkTreeData(bytes, true, "the binary OctoMap data stream");
  std::istringstream body(bytes);
  TROCAR_THROW_UNLESS(!bytes.empty() && impl->tree->readBinaryData(body), "not a readable binary OctoMap data stream");
  impl->params.resolution_m = resolution_m;
  impl->MirrorLeaves("the binary OctoMap data stream");
  return TissueMap(std::move(impl));
}

void TissueMap::WriteFull(std::ostream& out) const {
  if (impl_->inner_dirty) impl_->tree->updateInnerOccupancy(), impl_->inner_dirty = false;
  TROCAR_THROW_UNLESS(impl_->tree->write(out) && out.good(), "writing .ot failed");
}

const void* TissueMap::octree() const { return impl_->tree.get(); }

}  // namespace trocar::mapping
