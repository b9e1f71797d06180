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
/// exceeded the period (they would have missed on the wall clock). A source-driven loop's
/// deadline is its next input, not its next release: those timing counts go to `late_releases`
/// and `misses` holds what its body reported (Scheduler::AddMisses: inputs it never processed).
struct LoopStats {
  std::string name;
  double period_s = 0.0;
  long runs = 0;
  long misses = 0;
  long late_releases = 0;          ///< Source-driven loops: the timing count above.
  double max_lateness_s = 0.0;     ///< Wall clock: latest start after a release.
  bool realtime = false;           ///< Wall clock: the thread got its SCHED_FIFO priority.
  bool best_effort = false;        ///< LoopOptions::best_effort: its misses are not deadline misses.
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
  /// A loop without a deadline (a simulator's camera, a background self-check): released at its
  /// period like the others, its skipped releases are counted, but reported apart from the
  /// deadline misses of the pipeline's own loops.
  bool best_effort = false;
  /// A loop that polls for its input (perception on a camera): its deadline is the next input, so
  /// a body that runs past its release without losing an input has not missed; the body reports
  /// the inputs it lost with Scheduler::AddMisses.
  bool source_driven = false;
};

/// What PrepareRealtimeMemory did.
struct RealtimeMemory {
  bool malloc_keeps_memory = false;  ///< mallopt took the thresholds.
  bool locked = false;               ///< mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT) succeeded.
};

/// Process-wide memory policy for a wall-clock run with SCHED_FIFO loops, called once before it
/// by the online jobs: glibc keeps freed memory in the process (M_MMAP_THRESHOLD 32 MiB, the
/// largest it accepts, and no trimming below 1 GiB), so a frame's large buffers are reused instead
/// of unmapped and faulted in afresh, and the pages the process touched stay resident (mlockall,
/// on fault). Measured on the 2-core VMs this runs on (docs/control.md): another thread's fresh
/// page faults delayed a SCHED_FIFO 200 Hz thread by up to 100 ms; reused memory, under 1 ms.
/// Skipped under AddressSanitizer (its shadow memory is not to be locked). Never throws.
RealtimeMemory PrepareRealtimeMemory() noexcept;

/// The calling thread's scheduling as a wall-clock loop's (LoopOptions): niceness `nice` (0: left
/// as it is), then SCHED_FIFO at `realtime_priority` (1–99; 0: the default scheduler) where the
/// process may (root, or CAP_SYS_NICE). Returns whether SCHED_FIFO was granted. For the threads of
/// a node that are no Scheduler loop (a ROS node's spin thread). Never throws.
bool SetThreadScheduling(int realtime_priority, int nice) noexcept;

/// Runs loops at fixed rates. Bodies get their nominal release time (s from the start) and must
/// not throw (a body that throws ends the run with that exception rethrown by Run, after every
/// thread stopped). Bodies of different loops must share data only through short critical
/// sections or atomics: a loop that overruns then never blocks another.
class Scheduler {
 public:
  using Body = std::function<void(double t_s)>;

  /// Adds a loop; returns its index. Throws trocar::ConfigError for a non-positive period.
  int AddLoop(std::string name, double period_s, Body body, const LoopOptions& options = {});

  /// Runs until `duration_s` or until stop() returns true (checked after every release in
  /// simulated mode, every millisecond on the wall clock).
  void Run(ClockMode mode, double duration_s, const std::function<bool()>& stop = {});

  /// Counts `n` misses of loop `loop`; only from that loop's own body (its thread), for a
  /// source-driven loop's lost inputs.
  void AddMisses(int loop, long n) noexcept { stats_[static_cast<std::size_t>(loop)].misses += n; }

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
