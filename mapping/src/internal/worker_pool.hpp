#pragma once

#include <condition_variable>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

/// A process-wide pool of persistent worker threads for the data-parallel loops of mapping (the
/// depth-map ray casts): starting threads per map costs more than a small map. Private.
namespace trocar::mapping::internal {

class WorkerPool {
 public:
  /// The shared pool: one worker per hardware thread beyond the caller's.
  static WorkerPool& Shared() {
    static WorkerPool pool(std::max(1u, std::thread::hardware_concurrency()) - 1);
    return pool;
  }

  /// Runs job(t) for t in [0, n): t = 0 on the caller, the others on workers. Never waits for
  /// another caller's run: when the pool is busy (or n exceeds it) the caller runs the remaining
  /// jobs itself, so concurrent maps degrade to serial work instead of blocking each other.
  void Run(int n, const std::function<void(int)>& job) {
    std::unique_lock busy(run_mutex_, std::try_to_lock);
    if (!busy.owns_lock()) {
      // Another caller's run owns the workers and the shared job state (job_, next_, pending_):
      // this one must not touch them (overwriting them mid-run lost the owner's pending count and
      // deadlocked both callers: a map thread's depth map beside a scene update).
      for (int t = 0; t < n; ++t) job(t);
      return;
    }
    const int helpers = std::min(n - 1, static_cast<int>(workers_.size()));
    {
      std::lock_guard lock(mutex_);
      job_ = &job;
      next_ = 1;
      last_ = helpers;  // jobs 1..helpers go to workers
      pending_ = helpers;
      ++generation_;
    }
    if (helpers > 0) wake_.notify_all();
    job(0);
    for (int t = helpers + 1; t < n; ++t) job(t);
    std::unique_lock lock(mutex_);
    done_.wait(lock, [&] { return pending_ == 0; });
    job_ = nullptr;
  }

  ~WorkerPool() {
    {
      std::lock_guard lock(mutex_);
      stop_ = true;
    }
    wake_.notify_all();
    for (auto& w : workers_) w.join();
  }
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

 private:
  explicit WorkerPool(unsigned n) {
    for (unsigned i = 0; i < n; ++i) workers_.emplace_back([this] { Loop(); });
  }
  void Loop() {
    unsigned long seen = 0;
    std::unique_lock lock(mutex_);
    for (;;) {
      wake_.wait(lock, [&] { return stop_ || (generation_ != seen && next_ <= last_); });
      if (stop_) return;
      seen = generation_;
      while (next_ <= last_) {
        const int t = next_++;
        const auto* job = job_;
        lock.unlock();
        (*job)(t);
        lock.lock();
        if (--pending_ == 0) done_.notify_all();
      }
    }
  }

  std::mutex run_mutex_;  // one Run at a time uses the workers
  std::mutex mutex_;
  std::condition_variable wake_, done_;
  std::vector<std::thread> workers_;
  const std::function<void(int)>* job_ = nullptr;
  int next_ = 1, last_ = 0, pending_ = 0;
  unsigned long generation_ = 0;
  bool stop_ = false;
};

}  // namespace trocar::mapping::internal
