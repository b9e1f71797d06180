#pragma once

#include <atomic>
#include <cstddef>
#include <functional>
#include <string>
#include <vector>

/// The multi-rate scheduler of the paper's threads (§IV-C): DTR spline 100 Hz, collision risk and
/// depth maps 20 Hz, DS modulation 200 Hz, arm commands 20 Hz, perception at the source's rate.
namespace trocar::control {

enum class ClockMode {
  kSimulated,  ///< One thread, loops run in release order at their nominal times: deterministic,
               ///< as fast as the bodies allow.
  kWall,       ///< One thread per loop on the steady clock, released at their nominal times.
};

/// Per-loop statistics. `misses`: in wall-clock mode, releases whose body had not finished by the
/// next release (each skipped release counts); in simulated mode, bodies whose compute time
/// exceeded the period (they would have missed on the wall clock).
struct LoopStats {
  std::string name;
  double period_s = 0.0;
  long runs = 0;
  long misses = 0;
  double max_lateness_s = 0.0;     ///< Wall clock: latest start after a release.
  bool realtime = false;           ///< Wall clock: the thread got its SCHED_FIFO priority.
  std::vector<float> duration_us;  ///< Compute time of each run (capacity reserved up front).
  /// The q-quantile (0–1) of duration_us; 0 when empty.
  [[nodiscard]] double Percentile(double q) const;
};

struct LoopOptions {
  double phase_s = 0.0;  ///< First release at phase_s.
  /// Wall clock: niceness of the loop's thread (> 0 yields to the control loops on a loaded
  /// machine; perception runs niced so that it can never delay the 200 Hz loop).
  int nice = 0;
  /// Wall clock: SCHED_FIFO priority of the loop's thread (1–99; 0: the default scheduler). Needs
  /// CAP_SYS_NICE (root); where it is refused the loop runs at normal priority and
  /// LoopStats::realtime says so.
  int realtime_priority = 0;
};

/// Runs loops at fixed rates. Bodies get their nominal release time (s from the start) and must
/// not throw (a body that throws ends the run with that exception rethrown by Run, after every
/// thread stopped). Bodies of different loops must share data only through short critical
/// sections or atomics: a loop that overruns then never blocks another.
class Scheduler {
 public:
  using Body = std::function<void(double t_s)>;

  /// Adds a loop; returns its index. Throws trocar::InputError for a non-positive period.
  int AddLoop(std::string name, double period_s, Body body, const LoopOptions& options = {});

  /// Runs until `duration_s` or until stop() returns true (checked after every release in
  /// simulated mode, every millisecond on the wall clock).
  void Run(ClockMode mode, double duration_s, const std::function<bool()>& stop = {});

  [[nodiscard]] const std::vector<LoopStats>& stats() const { return stats_; }
  /// Simulated mode: the time of the last release run.
  [[nodiscard]] double now_s() const { return now_s_; }

 private:
  struct Loop {
    Body body;
    LoopOptions options;
  };
  void RunSimulated(double duration_s, const std::function<bool()>& stop);
  void RunWall(double duration_s, const std::function<bool()>& stop);

  std::vector<Loop> loops_;
  std::vector<LoopStats> stats_;
  double now_s_ = 0.0;
};

}  // namespace trocar::control
