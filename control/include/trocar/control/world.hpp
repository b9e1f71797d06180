#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <utility>
#include <mutex>
#include <vector>

#include "trocar/control/pi_mutex.hpp"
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
/// newest. Both hold the lock only to copy a pointer (a reference-count increment), and the lock
/// inherits priority: a preempted writer never holds the 200 Hz reader behind a middle-priority
/// thread (std::atomic<std::shared_ptr> in libstdc++ 12 is a lock too, without inheritance). The
/// writer keeps the last few snapshots alive so that a reader never drops the last reference (and
/// never frees a scene inside a control loop).
class WorldMailbox {
 public:
  void Publish(std::shared_ptr<const WorldSnapshot> w) {
    std::shared_ptr<const WorldSnapshot> dropped;  // destroyed after the lock is released
    std::lock_guard<PiMutex> lock(mu_);
    std::shared_ptr<const WorldSnapshot>& slot = retired_[next_retired_++ % retired_.size()];
    dropped = std::exchange(slot, w);
    latest_ = std::move(w);
  }
  [[nodiscard]] std::shared_ptr<const WorldSnapshot> Latest() const noexcept {
    std::lock_guard<PiMutex> lock(mu_);
    return latest_;
  }

 private:
  mutable PiMutex mu_;
  std::shared_ptr<const WorldSnapshot> latest_;
  std::array<std::shared_ptr<const WorldSnapshot>, 4> retired_;
  std::size_t next_retired_ = 0;
};

}  // namespace trocar::control
