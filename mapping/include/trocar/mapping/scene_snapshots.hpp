#pragma once

#include <atomic>
#include <cstdint>
#include <memory>

#include "trocar/mapping/raycast_scene.hpp"

namespace trocar::mapping {

/// One published state of the obstacles: an immutable scene, when it was made, and a version that
/// increases with every Publish.
struct ObstacleSnapshot {
  std::shared_ptr<const RaycastScene> scene;
  double stamp_s = 0.0;
  std::uint64_t version = 0;
};

/// Hands the latest obstacle scene from one writer (the 20 Hz mapping thread, which builds a new
/// scene off to the side: Commit() for new voxels, WithCapsules() for moved instruments) to any
/// number of readers (the 100 Hz DTR and 20 Hz depth-map threads). Readers take a shared reference
/// to a whole snapshot, so every query they make sees one consistent scene, and an old snapshot
/// lives as long as a reader holds it. Publish and Latest are lock-free with respect to each
/// other's work: neither waits for a build or a query (std::atomic<std::shared_ptr>).
class SceneSnapshots {
 public:
  /// Publishes `scene` as the next version; returns that version.
  std::uint64_t Publish(std::shared_ptr<const RaycastScene> scene, double stamp_s) {
    const std::uint64_t v = ++version_;
    latest_.store(std::make_shared<const ObstacleSnapshot>(ObstacleSnapshot{std::move(scene), stamp_s, v}),
                  std::memory_order_release);
    return v;
  }
  /// The latest snapshot, or null before the first Publish.
  [[nodiscard]] std::shared_ptr<const ObstacleSnapshot> Latest() const {
    return latest_.load(std::memory_order_acquire);
  }

 private:
  std::atomic<std::shared_ptr<const ObstacleSnapshot>> latest_;
  std::atomic<std::uint64_t> version_{0};
};

}  // namespace trocar::mapping
