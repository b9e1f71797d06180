#include "trocar/control/scheduler.hpp"

#include <malloc.h>
#include <sys/mman.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <pthread.h>
#include <sched.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <exception>
#include <mutex>
#include <thread>

#include "trocar/common/status.hpp"

namespace trocar::control {
namespace {

using Clock = std::chrono::steady_clock;

double Seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }

void Record(LoopStats* s, double compute_s) {
  ++s->runs;
  if (s->duration_us.size() < s->duration_us.capacity()) {
    s->duration_us.push_back(static_cast<float>(compute_s * 1e6));
  }
}

}  // namespace

RealtimeMemory PrepareRealtimeMemory() noexcept {
  RealtimeMemory r;
#if defined(__SANITIZE_ADDRESS__)
  return r;
#else
  r.malloc_keeps_memory = mallopt(M_MMAP_THRESHOLD, 32 << 20) == 1 && mallopt(M_TRIM_THRESHOLD, 1 << 30) == 1;
  r.locked = mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT) == 0;
  return r;
#endif
}

double LoopStats::Percentile(double q) const {
  if (duration_us.empty()) return 0.0;
  std::vector<float> v = duration_us;
  const auto k = static_cast<std::size_t>(std::clamp(q, 0.0, 1.0) * static_cast<double>(v.size() - 1) + 0.5);
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
  return v[k];
}

int Scheduler::AddLoop(std::string name, double period_s, Body body, const LoopOptions& options) {
  if (!(period_s > 0.0) || !std::isfinite(period_s)) {
    throw ConfigError("scheduler: loop '" + name + "': period " + std::to_string(period_s) + " s must be > 0");
  }
  LoopStats s;
  s.name = std::move(name);
  s.period_s = period_s;
  s.best_effort = options.best_effort;
  stats_.push_back(std::move(s));
  loops_.push_back({std::move(body), options});
  return static_cast<int>(loops_.size()) - 1;
}

void Scheduler::Run(ClockMode mode, double duration_s, const std::function<bool()>& stop) {
  for (std::size_t i = 0; i < loops_.size(); ++i) {
    const double runs = duration_s / stats_[i].period_s + 2.0;
    stats_[i].duration_us.reserve(static_cast<std::size_t>(std::min(runs, 2e6)));
  }
  if (mode == ClockMode::kSimulated) {
    RunSimulated(duration_s, stop);
  } else {
    RunWall(duration_s, stop);
  }
}

void Scheduler::RunSimulated(double duration_s, const std::function<bool()>& stop) {
  // Release k of loop i is at phase_i + k·period_i, computed from k (no accumulated rounding);
  // equal times run in the order the loops were added.
  std::vector<long> k(loops_.size(), 0);
  const auto release = [&](std::size_t i) {
    return loops_[i].options.phase_s + static_cast<double>(k[i]) * stats_[i].period_s;
  };
  for (;;) {
    std::size_t next = loops_.size();
    double t = INFINITY;
    for (std::size_t i = 0; i < loops_.size(); ++i) {
      if (release(i) < t - 1e-12) {
        t = release(i);
        next = i;
      }
    }
    if (next == loops_.size() || t > duration_s + 1e-12) return;
    now_s_ = t;
    const auto c0 = Clock::now();
    loops_[next].body(t);
    const double compute = Seconds(Clock::now() - c0);
    Record(&stats_[next], compute);
    if (compute > stats_[next].period_s) ++(loops_[next].options.source_driven ? stats_[next].late_releases : stats_[next].misses);
    ++k[next];
    if (stop && stop()) return;
  }
}

bool SetThreadScheduling(int realtime_priority, int nice) noexcept {
  if (nice != 0) (void)setpriority(PRIO_PROCESS, static_cast<id_t>(::syscall(SYS_gettid)), nice);
  if (realtime_priority <= 0) return false;
  sched_param sp{};
  sp.sched_priority = realtime_priority;
  return pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp) == 0;
}

void Scheduler::RunWall(double duration_s, const std::function<bool()>& stop) {
  std::atomic<bool> done{false};
  std::mutex error_mu;
  std::exception_ptr error;
  const Clock::time_point start = Clock::now() + std::chrono::milliseconds(5);
  std::vector<std::thread> threads;
  threads.reserve(loops_.size());
  for (std::size_t i = 0; i < loops_.size(); ++i) {
    threads.emplace_back([&, i] {
      LoopStats& s = stats_[i];
      s.realtime = SetThreadScheduling(loops_[i].options.realtime_priority, loops_[i].options.nice);
      const double period = s.period_s;
      long k = 0;
      try {
        while (!done.load(std::memory_order_acquire)) {
          const double t_nominal = loops_[i].options.phase_s + static_cast<double>(k) * period;
          if (t_nominal > duration_s + 1e-12) break;
          const auto release = start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(t_nominal));
          std::this_thread::sleep_until(release);
          if (done.load(std::memory_order_acquire)) break;
          const auto c0 = Clock::now();
          s.max_lateness_s = std::max(s.max_lateness_s, Seconds(c0 - release));
          loops_[i].body(t_nominal);
          const auto c1 = Clock::now();
          Record(&s, Seconds(c1 - c0));
          // The next release still ahead of the finish; every release passed over is a miss.
          const double finished = Seconds(c1 - start);
          long next = k + 1;
          const double next_t = loops_[i].options.phase_s + static_cast<double>(next) * period;
          if (finished > next_t) {
            const long skip = static_cast<long>(std::floor((finished - loops_[i].options.phase_s) / period)) + 1;
            (loops_[i].options.source_driven ? s.late_releases : s.misses) += skip - next;
            next = skip;
          }
          k = next;
        }
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_mu);
        if (!error) error = std::current_exception();
        done.store(true, std::memory_order_release);
      }
    });
  }
  while (!done.load(std::memory_order_acquire)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
    const double t = Seconds(Clock::now() - start);
    now_s_ = std::max(0.0, t);
    if (t > duration_s || (stop && stop())) done.store(true, std::memory_order_release);
  }
  for (auto& th : threads) th.join();
  if (error) std::rethrow_exception(error);
}

}  // namespace trocar::control
