#pragma once

#include <array>
#include <bit>
#include <cmath>
#include <cstdint>
#include <unordered_map>

#include "trocar/common/types.hpp"

/// A sparse set of the finest voxels of a grid, stored as 32 × 32 × 32 bit chunks: what the tissue
/// map holds occupied, and what each chunk of the Embree scene is built from. Voxel (x, y, z) spans
/// [x·res, (x+1)·res) × …, OctoMap's grid (its key is the index + 2^15). Private to mapping.
namespace trocar::mapping::internal {

struct VoxelIndex {
  std::int32_t x = 0, y = 0, z = 0;
  friend bool operator==(const VoxelIndex&, const VoxelIndex&) = default;
};

inline VoxelIndex IndexOf(const Vec3& p, double res) {
  return {static_cast<std::int32_t>(std::floor(p.x() / res)),
          static_cast<std::int32_t>(std::floor(p.y() / res)),
          static_cast<std::int32_t>(std::floor(p.z() / res))};
}
inline Vec3 CentreOf(const VoxelIndex& k, double res) {
  return {(k.x + 0.5) * res, (k.y + 0.5) * res, (k.z + 0.5) * res};
}

constexpr int kChunkBits = 5;
constexpr int kChunkSide = 1 << kChunkBits;  // voxels per chunk edge
constexpr int kChunkMask = kChunkSide - 1;

/// An index triple packed in 21 bits each (offset by 2^20), after shifting each right by `shift`.
inline std::uint64_t PackedKeyOf(const VoxelIndex& k, int shift) {
  const auto c = [shift](std::int32_t v) { return static_cast<std::uint64_t>((v >> shift) + (1 << 20)) & 0x1FFFFFu; };
  return (c(k.x) << 42) | (c(k.y) << 21) | c(k.z);
}
/// A chunk's key: its index triple packed in 21 bits each.
inline std::uint64_t ChunkKeyOf(const VoxelIndex& k) { return PackedKeyOf(k, kChunkBits); }
/// A finest voxel's key, packed as the chunk keys.
inline std::uint64_t VoxelKeyOf(const VoxelIndex& k) { return PackedKeyOf(k, 0); }
/// The first voxel of the chunk with key `key`.
inline VoxelIndex ChunkOrigin(std::uint64_t key) {
  const auto d = [](std::uint64_t v) {
    return static_cast<std::int32_t>((static_cast<std::int64_t>(v & 0x1FFFFFu) - (1 << 20)) * kChunkSide);
  };
  return {d(key >> 42), d(key >> 21), d(key)};
}

/// The occupancy bits of one chunk.
struct ChunkBits {
  static constexpr int kWords = kChunkSide * kChunkSide * kChunkSide / 64;
  std::array<std::uint64_t, kWords> words{};
  int count = 0;

  static int Local(const VoxelIndex& k) {
    return ((k.x & kChunkMask) << (2 * kChunkBits)) | ((k.y & kChunkMask) << kChunkBits) | (k.z & kChunkMask);
  }
  [[nodiscard]] bool Test(int local) const { return (words[local >> 6] >> (local & 63)) & 1u; }
  /// The 32 voxels (x, y, 0…31) of the chunk as the bits 0…31 (Local is x << 10 | y << 5 | z).
  [[nodiscard]] std::uint32_t RowAlongZ(int x, int y) const {
    static_assert(kChunkSide == 32, "a row along z is one half of a 64-bit word");
    const int local = (x << (2 * kChunkBits)) | (y << kChunkBits);
    return static_cast<std::uint32_t>(words[local >> 6] >> (local & 63));
  }
  /// Sets or clears a bit; true when it changed.
  bool Assign(int local, bool on) {
    std::uint64_t& w = words[local >> 6];
    const std::uint64_t bit = std::uint64_t{1} << (local & 63);
    if (((w & bit) != 0) == on) return false;
    w ^= bit;
    count += on ? 1 : -1;
    return true;
  }
  /// Calls f(local) for every set bit, in increasing order.
  template <typename F>
  void ForEach(F&& f) const {
    for (int i = 0; i < kWords; ++i) {
      for (std::uint64_t w = words[i]; w != 0; w &= w - 1) f(i * 64 + std::countr_zero(w));
    }
  }
};

inline VoxelIndex FromLocal(const VoxelIndex& origin, int local) {
  return {origin.x + (local >> (2 * kChunkBits)), origin.y + ((local >> kChunkBits) & kChunkMask),
          origin.z + (local & kChunkMask)};
}

/// The sparse set.
class VoxelGrid {
 public:
  bool Assign(const VoxelIndex& k, bool on) {
    const std::uint64_t key = ChunkKeyOf(k);
    auto it = chunks_.find(key);
    if (it == chunks_.end()) {
      if (!on) return false;
      it = chunks_.emplace(key, ChunkBits{}).first;
    }
    const bool changed = it->second.Assign(ChunkBits::Local(k), on);
    size_ += changed ? (on ? 1 : -1) : 0;
    if (it->second.count == 0) chunks_.erase(it);
    return changed;
  }
  [[nodiscard]] bool Contains(const VoxelIndex& k) const {
    const auto it = chunks_.find(ChunkKeyOf(k));
    return it != chunks_.end() && it->second.Test(ChunkBits::Local(k));
  }
  /// Calls f(index) for every voxel in the set.
  template <typename F>
  void ForEach(F&& f) const {
    for (const auto& [key, bits] : chunks_) {
      const VoxelIndex o = ChunkOrigin(key);
      bits.ForEach([&](int local) { f(FromLocal(o, local)); });
    }
  }
  [[nodiscard]] std::size_t size() const { return size_; }
  [[nodiscard]] const std::unordered_map<std::uint64_t, ChunkBits>& chunks() const { return chunks_; }
  void clear() { chunks_.clear(), size_ = 0; }

 private:
  std::unordered_map<std::uint64_t, ChunkBits> chunks_;
  std::size_t size_ = 0;
};

}  // namespace trocar::mapping::internal
