// Priority inversion, staged on one CPU under SCHED_FIFO: a low-priority thread L holds the lock,
// a middle-priority thread M spins, a high-priority thread H asks for the lock. With priority
// inheritance L runs at H's priority, releases, and H has the lock while M is still spinning;
// with a plain std::mutex H waits until M gives up (the inversion the planner threads must never
// meet). The order of events is the oracle, not a duration: M's bound (0.5 s) only ends the plain
// case. Skipped where SCHED_FIFO or CPU affinity is not permitted.
#include "trocar/control/pi_mutex.hpp"

#include <gtest/gtest.h>
#include <pthread.h>
#include <sched.h>

#include <atomic>
#include <chrono>
#include <mutex>
#include <thread>

namespace trocar::control {
namespace {

bool PinAndSetFifo(int priority) {
  cpu_set_t set;
  CPU_ZERO(&set);
  CPU_SET(0, &set);
  if (pthread_setaffinity_np(pthread_self(), sizeof(set), &set) != 0) return false;
  sched_param sp{};
  sp.sched_priority = priority;
  return pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp) == 0;
}

enum class Outcome { kNotPermitted, kHighFirst, kMiddleFirst };

// Returns whether H got the lock while M was still running.
template <typename Mutex>
Outcome Stage() {
  Mutex mu;
  std::atomic<bool> permitted{true}, locked{false}, m_running{false}, h_got{false}, m_gave_up{false};
  std::thread director([&] {
    if (!PinAndSetFifo(4)) {
      permitted = false;
      return;
    }
    const auto wait_for = [](const std::atomic<bool>& flag) {
      while (!flag.load()) std::this_thread::sleep_for(std::chrono::microseconds(200));
    };
    std::thread low([&] {
      if (!PinAndSetFifo(1)) permitted = false;
      std::lock_guard<Mutex> lock(mu);
      locked = true;
      while (!m_running.load()) {
      }
      // Runs again only when M is done or this thread inherits H's priority.
    });
    wait_for(locked);
    std::thread middle([&] {
      if (!PinAndSetFifo(2)) permitted = false;
      m_running = true;
      const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(500);
      while (!h_got.load() && std::chrono::steady_clock::now() < end) {
      }
      m_gave_up = !h_got.load();
    });
    wait_for(m_running);
    std::thread high([&] {
      if (!PinAndSetFifo(3)) permitted = false;
      std::lock_guard<Mutex> lock(mu);
      h_got = true;
    });
    high.join();
    middle.join();
    low.join();
  });
  director.join();
  if (!permitted) return Outcome::kNotPermitted;
  return m_gave_up ? Outcome::kMiddleFirst : Outcome::kHighFirst;
}

TEST(PiMutex, InheritsPriority) {
  PiMutex m;
  EXPECT_TRUE(m.inherits_priority());
  EXPECT_TRUE(m.try_lock());
  m.unlock();
}

TEST(PiMutex, HighPriorityWaiterIsNotHeldBehindTheMiddleThread) {
  const Outcome plain = Stage<std::mutex>();
  if (plain == Outcome::kNotPermitted) GTEST_SKIP() << "SCHED_FIFO or CPU affinity not permitted here";
  // The control: the staging does produce the inversion with an ordinary mutex.
  EXPECT_EQ(plain, Outcome::kMiddleFirst);
  EXPECT_EQ(Stage<PiMutex>(), Outcome::kHighFirst);
}

}  // namespace
}  // namespace trocar::control
