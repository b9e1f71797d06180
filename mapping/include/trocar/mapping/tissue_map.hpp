#pragma once

#include <cstdint>
#include <iosfwd>
#include <memory>
#include <optional>
#include <span>
#include <string_view>
#include <vector>

#include "trocar/common/types.hpp"
#include "trocar/mapping/raycast_scene.hpp"

namespace trocar::mapping {

/// How Integrate() clears free space (DESIGN: no ghosts of moving tissue).
enum class FreeSpace : std::uint8_t {
  /// Projective carving: the voxels the map holds occupied are projected into a grid of viewing
  /// directions from the sensor; one whose far corner lies more than a voxel in front of the
  /// nearest measured point in its direction is seen through, hence a miss. Unknown space stays
  /// unknown (no free nodes are allocated): the cost is one projection per occupied voxel, not one
  /// traversal per ray. The default.
  kProjective,
  /// OctoMap's ray traversal: every voxel on each ray (within clear_band_m of its end) is a miss,
  /// known free afterwards; with clear_band_m = 0 and discretize = false it is exactly
  /// octomap::OcTree::insertPointCloud. Costs a traversal of every ray.
  kRayTraversal,
};

struct TissueMapParams {
  double resolution_m = 0.001;  ///< Leaf edge length. > 0.
  double max_range_m = 0.25;    ///< Points farther than this from the sensor are not inserted (their
                                ///< ray still clears free space up to this range). > 0.
  /// Occupancy update per hit and per miss (OctoMap's inverse sensor model), probabilities in (0, 1).
  double prob_hit = 0.7;
  double prob_miss = 0.4;
  /// Clamping of the occupancy probability. The upper bound sets how many misses clear a voxel
  /// that has been seen occupied many times: with the defaults, ⌈(logit(0.8) − logit(0.5)) /
  /// −logit(0.4)⌉ = 4 frames whose rays pass through it (DESIGN: no ghosts of moving tissue).
  double clamp_min = 0.12;
  double clamp_max = 0.8;
  /// A voxel is occupied above this probability (OctoMap's default 0.5: one hit). With 0.75 and the
  /// default prob_hit a voxel needs two hits without a miss between them: a stereo outlier that
  /// lands in free space once is not an obstacle. In (0, clamp_max).
  double occupancy_threshold = 0.5;
  FreeSpace free_space = FreeSpace::kProjective;
  /// Free space is cleared only within `clear_band_m` in front of each measured point (0: the
  /// whole ray, as octomap::OcTree::insertPointCloud does). The band bounds the cost of
  /// kRayTraversal (tissue moves by millimetres to a few centimetres between frames, so 4 cm
  /// clears every surface that moved away); kProjective costs the same either way. ≥ 0.
  double clear_band_m = 0.0;
  /// kRayTraversal only: one ray per end-point voxel (pixels that land in one voxel update it once).
  bool discretize = true;
  /// Confidence-weighted hits (Integrate's `weights`, the depth's per-pixel confidence): a voxel's
  /// hit adds w·logit(prob_hit), w the mean weight of the frame's points in it, at least this.
  /// The floor keeps a surface whose confidence is 0 (a specular highlight) an obstacle once it
  /// persists: with the loops' settings (prob_hit 0.7, occupancy_threshold 0.75) 0.2 occupies it
  /// after ⌈logit(0.75) / (0.2·logit(0.7))⌉ = 7 frames, 0.35 s at 20 Hz; a confident surface
  /// still after 2. In (0, 1].
  double min_hit_weight = 0.2;
};

/// What one Integrate() did.
struct IntegrateStats {
  std::size_t points = 0;          ///< Tissue points within range.
  std::size_t hit_voxels = 0;      ///< Distinct voxels hit.
  std::size_t missed_voxels = 0;   ///< Voxels updated as misses.
  std::size_t became_occupied = 0;
  std::size_t became_free = 0;
};

/// Labels of an organised cloud's points.
enum class PointLabel : std::uint8_t { kTissue = 0, kInstrument = 1, kInvalid = 2 };

/// The tissue of the world model: an OctoMap occupancy octree (octomap::OcTree) behind a pimpl,
/// with a bit set of its occupied finest voxels beside it (what free-space carving iterates and
/// what the Embree scene mirrors). Integrate() inserts a point cloud with its sensor origin and
/// clears free space (FreeSpace); instrument points are skipped (tracked instruments are
/// capsules, not tissue). Inner nodes are brought up to date lazily, before a write. Not
/// thread-safe.
class TissueMap {
 public:
  explicit TissueMap(const TissueMapParams& params = {});
  ~TissueMap();
  TissueMap(TissueMap&&) noexcept;
  TissueMap& operator=(TissueMap&&) noexcept;

  /// Inserts `points_W` seen from `sensor_origin_W`: each end point within max_range_m is a hit, the
  /// voxels on its ray within clear_band_m before it are misses (a voxel both hit and missed in one
  /// frame counts as hit, as in OctoMap's computeUpdate). `labels`, if not empty, has one label per
  /// point; kInstrument and kInvalid points and non-finite points are skipped.
  /// Voxels whose occupancy flipped are appended to *changes (if given): what the Embree scene
  /// must rebuild (RaycastScene::ApplyVoxelChanges). `weights`, if not empty, has one weight in
  /// [0, 1] per point (its depth's confidence; NaN counts as 0): a voxel's hit is weighted by its
  /// points' mean (TissueMapParams::min_hit_weight); misses are not weighted.
  IntegrateStats Integrate(std::span<const Vec3> points_W, std::span<const PointLabel> labels,
                           const Vec3& sensor_origin_W, std::vector<VoxelChange>* changes = nullptr,
                           std::span<const float> weights = {});

  /// Marks the voxels holding `points_W` occupied at the clamping maximum (synthetic scenes,
  /// tests).
  void MarkOccupied(std::span<const Vec3> points_W);

  /// The occupied voxels at the finest resolution (a coarse occupied leaf of a loaded map counts
  /// as all the finest voxels it covers): what RaycastScene::SetVoxels takes for a scene that
  /// ApplyVoxelChanges will keep up to date.
  [[nodiscard]] std::vector<VoxelBox> OccupiedVoxels() const;
  [[nodiscard]] std::size_t NumOccupiedVoxels() const;

  [[nodiscard]] bool IsOccupied(const Vec3& p_W) const;  ///< Unknown space is not occupied.
  [[nodiscard]] std::vector<VoxelBox> OccupiedLeaves() const;
  [[nodiscard]] std::size_t NumOccupiedLeaves() const;
  [[nodiscard]] double resolution_m() const;

  /// OctoMap's first occupied voxel along a ray (octomap::OcTree::castRay): its centre, or nullopt.
  /// The baseline of the depth-map benchmark and an oracle of the tests.
  [[nodiscard]] std::optional<Vec3> CastRayOctomap(const Vec3& origin_W, const Vec3& dir_W,
                                                   double max_range_m) const;

  /// OctoMap's own formats: binary `.bt` (maximum-likelihood occupancy) and full `.ot`.
  /// Read throws trocar::ConfigError "<source>: not a readable ..." when the stream does not hold a
  /// readable OcTree (`source` names it: a file's path).
  static TissueMap ReadBinary(std::istream& in, std::string_view source = "stream");
  static TissueMap ReadFull(std::istream& in, std::string_view source = "stream");
  /// Reads a full `.ot` into a map with `params` (the file holds the log-odds and the resolution,
  /// not the sensor model): how a resumed run gets back the map it saved. Throws trocar::Error
  /// when the stream is unreadable or its resolution is not params.resolution_m.
  static TissueMap ReadFull(std::istream& in, const TissueMapParams& params);
  void WriteBinary(std::ostream& out) const;
  void WriteFull(std::ostream& out) const;
  /// The body of a `.bt` without its text header (OctoMap's writeBinaryData: what an
  /// octomap_msgs/Octomap message with binary = true carries), and the map back from such a body
  /// and its resolution (> 0). OctoMap's readBinary logs to stderr on every call; these do not,
  /// for maps streamed at frame rate. ReadBinaryData throws trocar::Error for an unreadable body.
  void WriteBinaryData(std::ostream& out) const;
  static TissueMap ReadBinaryData(std::istream& in, double resolution_m);

  /// The wrapped tree (an octomap::OcTree*), for tests and tools that need OctoMap itself.
  [[nodiscard]] const void* octree() const;

 private:
  struct Impl;
  explicit TissueMap(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace trocar::mapping
