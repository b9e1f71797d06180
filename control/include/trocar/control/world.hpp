#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <vector>

#include "trocar/mapping/instrument_tracks.hpp"
#include "trocar/mapping/raycast_scene.hpp"

namespace trocar::control {

/// What the planners know of the world at one perception frame: the Embree scene of the tissue
/// map and the tracked instruments (other than the commanded one), and those tracks. Immutable
/// once published.
struct WorldSnapshot {
  std::shared_ptr<const mapping::RaycastScene> scene;
  std::vector<mapping::InstrumentTrack> instruments;
  double stamp_s = 0.0;  ///< Time of the frame it was built from.
  std::uint64_t version = 0;
};

/// One writer (the perception loop) publishes snapshots; readers (the planner loops) take the
/// newest without blocking it. The writer keeps the last few snapshots alive so that a reader
/// never drops the last reference (and never frees a scene inside a control loop).
class WorldMailbox {
 public:
  void Publish(std::shared_ptr<const WorldSnapshot> w) {
    {
      std::lock_guard<std::mutex> lock(retire_mu_);
      retired_[next_retired_++ % retired_.size()] = w;
    }
    latest_.store(std::move(w), std::memory_order_release);
  }
  [[nodiscard]] std::shared_ptr<const WorldSnapshot> Latest() const {
    return latest_.load(std::memory_order_acquire);
  }

 private:
  std::atomic<std::shared_ptr<const WorldSnapshot>> latest_;
  std::mutex retire_mu_;
  std::array<std::shared_ptr<const WorldSnapshot>, 4> retired_;
  std::size_t next_retired_ = 0;
};

}  // namespace trocar::control
