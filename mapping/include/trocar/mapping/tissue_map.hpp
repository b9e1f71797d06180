#pragma once

#include <cstdint>
#include <iosfwd>
#include <memory>
#include <optional>
#include <span>
#include <vector>

#include "trocar/common/types.hpp"
#include "trocar/mapping/raycast_scene.hpp"

namespace trocar::mapping {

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
  /// Free space is cleared along the last `clear_band_m` of each ray before its end point, not
  /// from the sensor (0: the whole ray, as octomap::OcTree::insertPointCloud does). Tissue moves by
  /// millimetres to a few centimetres between frames (breathing, retraction), so a 4 cm band clears
  /// every surface that moved away, at a fraction of the cost of the whole ray. ≥ 0.
  double clear_band_m = 0.04;
  /// One ray per end-point voxel (several pixels that land in one voxel update it once).
  bool discretize = true;
};

/// Labels of an organised cloud's points.
enum class PointLabel : std::uint8_t { kTissue = 0, kInstrument = 1, kInvalid = 2 };

/// The tissue of the world model: an OctoMap occupancy octree (octomap::OcTree) behind a pimpl.
/// Integrate() inserts a point cloud with its sensor origin, clearing free space along every ray;
/// instrument points are skipped (tracked instruments are capsules, not tissue). Not thread-safe.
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
  void Integrate(std::span<const Vec3> points_W, std::span<const PointLabel> labels,
                 const Vec3& sensor_origin_W);

  /// Marks the voxels holding `points_W` occupied at the clamping maximum (synthetic scenes,
  /// tests); inner nodes are updated once at the end.
  void MarkOccupied(std::span<const Vec3> points_W);

  [[nodiscard]] bool IsOccupied(const Vec3& p_W) const;  ///< Unknown space is not occupied.
  [[nodiscard]] std::vector<VoxelBox> OccupiedLeaves() const;
  [[nodiscard]] std::size_t NumOccupiedLeaves() const;
  [[nodiscard]] double resolution_m() const;

  /// OctoMap's first occupied voxel along a ray (octomap::OcTree::castRay): its centre, or nullopt.
  /// The baseline of the depth-map benchmark and an oracle of the tests.
  [[nodiscard]] std::optional<Vec3> CastRayOctomap(const Vec3& origin_W, const Vec3& dir_W,
                                                   double max_range_m) const;

  /// OctoMap's own formats: binary `.bt` (maximum-likelihood occupancy) and full `.ot`.
  /// Read throws trocar::Error when the stream does not hold a readable OcTree.
  static TissueMap ReadBinary(std::istream& in);
  static TissueMap ReadFull(std::istream& in);
  void WriteBinary(std::ostream& out) const;
  void WriteFull(std::ostream& out) const;

  /// The wrapped tree (an octomap::OcTree*), for tests and tools that need OctoMap itself.
  [[nodiscard]] const void* octree() const;

 private:
  struct Impl;
  explicit TissueMap(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
  double max_range_ = 0.25;
  double clear_band_ = 0.04;
  bool discretize_ = true;
};

}  // namespace trocar::mapping
