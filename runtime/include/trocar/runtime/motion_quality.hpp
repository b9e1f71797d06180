#pragma once
// How a surgeon judges a closed-loop run's motion: path length against the nominal path, peak
// speed, acceleration and jerk of the 200 Hz reference and of the arm's measured tip, speed in
// tissue contact, time per phase, and chatter (reversals of the reference's direction).

#include <array>
#include <vector>

#include "trocar/common/types.hpp"
#include "trocar/control/task_controller.hpp"
#include "trocar/control/task_fsm.hpp"

namespace trocar::runtime {

/// Peak magnitudes of a trajectory's derivatives [m/s, m/s², m/s³] and its path length [m].
struct DerivativePeaks {
  double path_m = 0.0;
  double speed_mps = 0.0, acceleration_mps2 = 0.0, jerk_mps3 = 0.0;
};

struct MotionQuality {
  /// Straight segments start → approach pose → push point → approach pose → safe pose.
  double nominal_path_m = 0.0;
  DerivativePeaks reference;  ///< The 200 Hz reference (TaskController::planned()).
  DerivativePeaks executed;   ///< The arm's measured tip at 20 Hz (TaskController::executed()).
  double reference_path_ratio = 0.0, executed_path_ratio = 0.0;  ///< path / nominal path
  /// Largest reference speed in the contact phases (Push, Hold, Release) [m/s].
  double contact_peak_speed_mps = 0.0;
  /// Reversals of the reference's direction per second of motion: the reference's mean velocity over
  /// consecutive 50 ms windows (the arm's 20 Hz) turning by more than 90°, both faster than 2 mm/s.
  double chatter_per_s = 0.0;
  std::array<double, control::kNumTaskStates> time_in_state_s{};  ///< From the reference's samples
};

/// Finite differences over the stamped samples of the task from its first non-Idle sample on
/// (samples without a measurement left out): first, second and third differences for speed,
/// acceleration and jerk, each at the samples' own spacing.
[[nodiscard]] DerivativePeaks MeasureDerivatives(const std::vector<control::TrajectorySample>& samples);

[[nodiscard]] MotionQuality MeasureMotion(const std::vector<control::TrajectorySample>& planned,
                                          const std::vector<control::TrajectorySample>& executed,
                                          const Vec3& start_W, const Vec3& approach_W, const Vec3& push_W,
                                          const Vec3& safe_W);

}  // namespace trocar::runtime
