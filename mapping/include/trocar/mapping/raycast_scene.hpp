#pragma once

#include <memory>
#include <optional>
#include <span>
#include <vector>

#include "trocar/common/segment.hpp"
#include "trocar/common/types.hpp"
#include "trocar/mapping/depth_map.hpp"

namespace trocar::mapping {

/// An axis-aligned cube: an occupied OctoMap leaf (any depth).
struct VoxelBox {
  Vec3 centre_W = Vec3::Zero();
  double size_m = 0.0;  ///< Edge length.
};

/// A finest voxel whose occupancy flipped (TissueMap::Integrate → RaycastScene::ApplyVoxelChanges).
struct VoxelChange {
  Vec3 centre_W = Vec3::Zero();
  bool occupied = false;
};

/// The minimum distance from an instrument capsule to the tissue (the collision-risk vectors of
/// paper §II-B, the tissue obstacle of the DS layer).
struct TissueDistance {
  double distance_m = 0.0;  ///< Surface gap: axis-to-tissue distance − capsule radius (< 0: overlap).
  Vec3 axis_point_W = Vec3::Zero();    ///< Closest point of the capsule's axis.
  Vec3 tissue_point_W = Vec3::Zero();  ///< Closest point of the tissue (on an occupied cube).
  Vec3 direction_W = Vec3::Zero();     ///< Unit, axis point → tissue point; zero if the axis is inside.
  Vec3 vector_W = Vec3::Zero();        ///< direction · distance: capsule surface → tissue.
};

struct RaycastSceneParams {
  /// Largest instrument radius the swept-cylinder queries will use; the tool scene's bounds are
  /// inflated by it. ≥ 0.
  double max_tool_radius_m = 0.005;
  /// Threads used by ComputeDepthMap and ApplyVoxelChanges (0: one per hardware thread).
  int num_threads = 0;
  /// The point the ray casts come from (the trocar, the RCM of the depth maps), if it is known:
  /// the ray scene then leaves out every face that turns its back on it (a ray from a point
  /// cannot hit the back of an axis-aligned face first: it would have to cross the cube's front
  /// faces), which halves the faces the rays traverse. Casts (r_tool = 0) from farther than
  /// cull_margin_m (in every coordinate) use the exact solid boxes of the tool scene instead: slower,
  /// the same answer. nullopt: no culling.
  std::optional<Vec3> view_origin_W = std::nullopt;
  /// How far the cast origin may be from view_origin_W (per coordinate) and still use the culled
  /// faces: a face is kept if it faces any point of that cube. ≥ 0. 5 mm covers the refinement
  /// of a trocar estimate without a rebuild.
  double cull_margin_m = 0.005;
};

/// The Embree scene that mirrors the obstacles of the world model: occupied OctoMap leaves as cubes
/// and tracked instruments as capsules, and the ray casts of the RCM depth maps (DESIGN.md).
///
/// The voxels are kept in chunks of 32³ finest voxels, each with its own pair of Embree scenes,
/// instanced by translation in two top-level scenes, so that a frame rebuilds only the chunks it
/// changed (ApplyVoxelChanges) and the top levels; the capsules are a third, small scene, cast
/// after the voxels within what they left, so a moved instrument rebuilds only that.
/// - the ray scene (r_tool = 0): each cube as the quads of its faces that border free space (a face
///   shared with an occupied cube of the same chunk can never be hit first from free space),
///   merged into rectangles per face plane, in single precision relative to the chunk's corner,
///   optionally only the faces that face view_origin_W;
/// - the tool scene (r_tool > 0, distances, casts from elsewhere): each chunk's voxels merged
///   greedily into solid boxes (the same solid: each voxel in exactly one box), with the coarse
///   cubes, and the capsules, as user geometry whose bounds are inflated by max_tool_radius_m,
///   intersected exactly, in double precision, with the *cylinder* of radius r_tool swept along
///   the ray: the reported depth is the smallest axial coordinate of any obstacle point within
///   r_tool of the ray's line, i.e. the first contact of the flat-ended instrument. It is exact,
///   hence never deeper than the truth.
/// Exact box contact: the minimum of the axial coordinate over box ∩ cylinder is attained at a
/// box vertex inside the cylinder, where a box edge crosses the cylinder surface, or at the
/// extreme point of a face's ellipse (face plane ∩ cylinder); all are enumerated, after cheap
/// rejections by the box's extent along and across the ray.
///
/// Thread-safety: Set*, Commit, ApplyVoxelChanges and UpdateCapsules are not thread-safe; the const
/// queries (and Snapshot, WithCapsules) may run concurrently after Commit(). For a writer and
/// readers at different rates, publish immutable scenes through SceneSnapshots.
class RaycastScene {
 public:
  explicit RaycastScene(const RaycastSceneParams& params = {});
  ~RaycastScene();
  RaycastScene(const RaycastScene&) = delete;
  RaycastScene& operator=(const RaycastScene&) = delete;
  RaycastScene(RaycastScene&&) noexcept;
  RaycastScene& operator=(RaycastScene&&) noexcept;

  /// Replaces the cubes (occupied leaves).
  void SetVoxels(std::span<const VoxelBox> voxels);
  /// Replaces the instrument capsules.
  void SetCapsules(std::span<const Capsule> capsules);
  /// Builds the Embree scenes from what was set.
  void Commit();
  /// Replaces the capsules after a Commit(): rebuilds only the capsules' scene, so a moved
  /// instrument is seen by the next query within microseconds.
  void UpdateCapsules(std::span<const Capsule> capsules);

  /// After a Commit(): applies the occupancy flips of finest voxels of edge `resolution_m` (what
  /// TissueMap::Integrate reports), rebuilding only the chunks they touch, then the top levels.
  /// Scenes made earlier by Snapshot()/WithCapsules() are left as they were. Coarse cubes of the
  /// committed voxels are kept as they are. Returns the number of chunks rebuilt.
  std::size_t ApplyVoxelChanges(std::span<const VoxelChange> changes, double resolution_m);

  /// An immutable copy that shares every chunk (nothing is rebuilt): what a writer publishes
  /// (SceneSnapshots) before it applies the next frame's changes to this scene. Requires Commit().
  [[nodiscard]] std::shared_ptr<RaycastScene> Snapshot() const;

  /// A new scene with the same voxels (shared, not rebuilt) and these capsules; this scene is left
  /// as it is. The way to publish a moved instrument as a new snapshot (SceneSnapshots) while
  /// readers keep using the previous one. Requires Commit().
  [[nodiscard]] std::shared_ptr<RaycastScene> WithCapsules(std::span<const Capsule> capsules) const;

  /// The closest tissue (occupied cubes; capsules are not tissue) to a capsule, within
  /// max_distance_m of its surface; nullopt when there is none. Exact (Embree point queries over
  /// the cubes, exact segment–cube distances), thread-safe after Commit(). The tissue is solid: a
  /// capsule whose axis enters an occupied cube is at distance −radius (in contact; the depth of
  /// the penetration is not measured).
  [[nodiscard]] std::optional<TissueDistance> DistanceToTissue(const Capsule& capsule,
                                                               double max_distance_m) const;

  /// Depth along the unit direction `dir_W` from `origin_W` at which a cylinder of radius `r_tool_m`
  /// (0: a ray) first touches an obstacle; `max_m` when nothing is hit before it. 0 when the
  /// instrument already touches an obstacle at the origin. Requires Commit() and
  /// r_tool_m ≤ max_tool_radius_m.
  [[nodiscard]] double Cast(const Vec3& origin_W, const Vec3& dir_W, double max_m,
                            double r_tool_m) const;

  /// Fills every cell of a map of `spec` (DESIGN.md's definition), in parallel.
  [[nodiscard]] DepthMap ComputeDepthMap(const DepthMapSpec& spec) const;

  [[nodiscard]] std::size_t num_quads() const;
  [[nodiscard]] std::size_t num_voxels() const;
  [[nodiscard]] std::size_t num_chunks() const;

 private:
  struct Impl;
  explicit RaycastScene(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace trocar::mapping
