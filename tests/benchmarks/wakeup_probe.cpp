// Wake-up latency of a SCHED_FIFO thread released every 5 ms (the DS loop's period), under the
// loads a wall-clock run meets: the machine's floor that no scheduling of trocar's can beat, and
// what control::PrepareRealtimeMemory buys. Not a Google Benchmark (a latency distribution, not a
// throughput): `wakeup_probe [SECONDS_PER_CASE]` (default 10) prints, per case, the median, p99,
// p99.9 and max lateness of the release and how many releases were late by more than one period
// (a miss of the 200 Hz loop). The loads run in this process on every core, at normal priority:
//   idle           nothing else;
//   cpu            arithmetic only;
//   reused memory  each thread rewrites one 16 MiB buffer (memory traffic, no new pages);
//   fresh memory   each thread allocates, touches and frees 16 MiB (new pages every time);
//   fresh memory after PrepareRealtimeMemory (last: its glibc settings are process-wide and
//                  stay; freed buffers are reused instead of unmapped).
// docs/control.md quotes its figures. Needs SCHED_FIFO (root or CAP_SYS_NICE); says so otherwise.
#include <pthread.h>
#include <sched.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <thread>
#include <vector>

#include "trocar/control/scheduler.hpp"

namespace {

using Clock = std::chrono::steady_clock;
constexpr auto kPeriod = std::chrono::microseconds(5000);

enum class Load { kIdle, kCpu, kReused, kFresh };

void RunLoad(Load load, const std::atomic<bool>& stop) {
  constexpr std::size_t kBytes = std::size_t{16} << 20;  // under glibc's largest mmap threshold (32 MiB)
  switch (load) {
    case Load::kIdle: return;
    case Load::kCpu: {
      volatile double x = 0.0;
      while (!stop.load(std::memory_order_relaxed)) {
        for (int k = 0; k < 100000; ++k) x = x + k;
      }
      return;
    }
    case Load::kReused: {
      std::vector<char> v(kBytes);
      for (int pass = 0; !stop.load(std::memory_order_relaxed); ++pass) std::memset(v.data(), pass & 0xff, v.size());
      return;
    }
    case Load::kFresh:
      while (!stop.load(std::memory_order_relaxed)) {
        std::vector<char> v(kBytes);
        std::memset(v.data(), 1, v.size());
      }
      return;
  }
}

bool Case(const char* name, Load load, int seconds) {
  std::atomic<bool> stop{false}, permitted{true};
  std::vector<std::thread> loads;
  const unsigned n = std::max(1u, std::thread::hardware_concurrency());
  for (unsigned i = 0; i < n; ++i) loads.emplace_back(RunLoad, load, std::cref(stop));
  std::vector<double> late_us;
  std::thread probe([&] {
    sched_param sp{};
    sp.sched_priority = 30;  // the DS loop's
    if (pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp) != 0) {
      permitted = false;
      return;
    }
    const long releases = static_cast<long>(seconds) * 200;
    late_us.reserve(static_cast<std::size_t>(releases));
    const Clock::time_point start = Clock::now();
    for (long k = 1; k <= releases; ++k) {
      const Clock::time_point release = start + k * kPeriod;
      std::this_thread::sleep_until(release);
      late_us.push_back(std::chrono::duration<double, std::micro>(Clock::now() - release).count());
    }
  });
  probe.join();
  stop = true;
  for (auto& t : loads) t.join();
  if (!permitted) return false;
  std::sort(late_us.begin(), late_us.end());
  const auto q = [&](double p) { return late_us[static_cast<std::size_t>(p * static_cast<double>(late_us.size() - 1))]; };
  const long over = std::count_if(late_us.begin(), late_us.end(), [](double l) { return l > 5000.0; });
  std::printf("%-44s %8.0f %8.0f %8.0f %8.0f %8ld\n", name, q(0.5), q(0.99), q(0.999), late_us.back(), over);
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  const int seconds = argc > 1 ? std::atoi(argv[1]) : 10;
  if (seconds <= 0) {
    std::fprintf(stderr, "wakeup_probe: SECONDS_PER_CASE must be a positive integer, got '%s'\n", argv[1]);
    return 2;
  }
  std::printf("SCHED_FIFO 30 thread released every 5 ms, %d s per case, loads on %u threads; lateness in us\n",
              seconds, std::max(1u, std::thread::hardware_concurrency()));
  std::printf("%-44s %8s %8s %8s %8s %8s\n", "case", "p50", "p99", "p99.9", "max", ">5ms");
  if (!Case("idle", Load::kIdle, seconds)) {
    std::fprintf(stderr, "wakeup_probe: SCHED_FIFO not permitted here (needs root or CAP_SYS_NICE)\n");
    return 1;
  }
  Case("cpu load", Load::kCpu, seconds);
  Case("reused memory", Load::kReused, seconds);
  Case("fresh memory", Load::kFresh, seconds);
  const trocar::control::RealtimeMemory r = trocar::control::PrepareRealtimeMemory();
  Case((std::string("fresh memory after PrepareRealtimeMemory") + (r.malloc_keeps_memory ? "" : " (refused)")).c_str(),
       Load::kFresh, seconds);
  return 0;
}
