// The multi-rate scheduler: release times and order in simulated time; overruns counted; on the
// wall clock an overrunning loop does not hold up a fast one.
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <chrono>
#include <thread>
#include <vector>

#include "trocar/common/status.hpp"
#include "trocar/control/scheduler.hpp"

namespace trocar::control {
namespace {

TEST(Scheduler, SimulatedClockReleasesEveryLoopAtItsRateInTimeOrder) {
  Scheduler s;
  std::vector<std::pair<double, int>> log;
  const double periods[4] = {0.005, 0.01, 0.05, 1.0 / 30.0};
  const char* names[4] = {"l0", "l1", "l2", "l3"};
  for (int i = 0; i < 4; ++i) s.AddLoop(names[i], periods[i], [&log, i](double t) { log.emplace_back(t, i); });
  s.Run(ClockMode::kSimulated, 2.0);
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ(s.stats()[static_cast<std::size_t>(i)].runs, static_cast<long>(std::floor(2.0 / periods[i] + 1e-9)) + 1) << i;
  }
  for (std::size_t k = 1; k < log.size(); ++k) {
    ASSERT_LE(log[k - 1].first, log[k].first + 1e-12);
    if (std::abs(log[k - 1].first - log[k].first) < 1e-12) {
      EXPECT_LT(log[k - 1].second, log[k].second);  // ties: added order
    }
  }
  // Release k of a loop is exactly k·period (no accumulated rounding).
  int n = 0;
  for (const auto& [t, i] : log) {
    if (i == 3) {
      EXPECT_DOUBLE_EQ(t, n++ * (1.0 / 30.0));
    }
  }
}

TEST(Scheduler, StopsWhenAskedAndCountsOverruns) {
  Scheduler s;
  int runs = 0;
  s.AddLoop("slow", 0.001, [&](double) {
    ++runs;
    std::this_thread::sleep_for(std::chrono::milliseconds(3));  // 3× its period
  });
  s.Run(ClockMode::kSimulated, 10.0, [&] { return runs == 5; });
  EXPECT_EQ(runs, 5);
  EXPECT_EQ(s.stats()[0].misses, 5);
  EXPECT_GE(s.stats()[0].Percentile(0.5), 3000.0);
  EXPECT_THROW(s.AddLoop("bad", 0.0, [](double) {}), ConfigError);
}

TEST(Scheduler, SourceDrivenLoopMissesOnlyTheInputsItLoses) {
  // A camera loop numbers frames; a source-driven consumer that overruns its period (3 ms at 1 kHz)
  // but takes every frame before the next one (camera at 100 Hz) misses nothing; one that skips
  // frames counts exactly the skipped ones. Simulated clock: deterministic.
  for (const int skip : {0, 2}) {
    Scheduler s;
    long frame = -1, taken = -1, consumed = 0;
    s.AddLoop("camera", 0.01, [&](double) { frame += 1 + (frame >= 0 ? skip : 0); }, {.best_effort = true});
    int consumer = -1;
    consumer = s.AddLoop("perception", 0.001, [&](double) {
      if (frame == taken) return;
      if (frame > taken + 1) s.AddMisses(consumer, frame - taken - 1);
      taken = frame;
      ++consumed;
      std::this_thread::sleep_for(std::chrono::milliseconds(3));
    }, {.source_driven = true});
    s.Run(ClockMode::kSimulated, 0.095);
    const LoopStats& p = s.stats()[1];
    EXPECT_EQ(consumed, 10) << skip;
    EXPECT_EQ(p.misses, skip * 9) << skip;
    EXPECT_EQ(p.late_releases, 10) << skip;  // each 3 ms body overran its 1 ms period
    EXPECT_TRUE(s.stats()[0].best_effort);
  }
}

TEST(Scheduler, WallClockOverrunDoesNotBlockTheFastLoop) {
  // Not a timing test: only that the fast loop kept running (≥ half its releases) while the slow
  // one overran ten of its periods at a time.
  Scheduler s;
  std::atomic<int> fast{0};
  s.AddLoop("fast", 0.005, [&](double) { ++fast; });
  s.AddLoop("slow", 0.01, [](double) { std::this_thread::sleep_for(std::chrono::milliseconds(100)); });
  s.Run(ClockMode::kWall, 0.5);
  EXPECT_GE(fast.load(), 50);
  EXPECT_GE(s.stats()[1].misses, 20);
  EXPECT_LE(s.stats()[1].runs, 6);
}

TEST(Scheduler, AThrowingBodyEndsTheRunWithItsException) {
  for (ClockMode m : {ClockMode::kSimulated, ClockMode::kWall}) {
    Scheduler s;
    s.AddLoop("ok", 0.005, [](double) {});
    s.AddLoop("bad", 0.01, [](double t) {
      if (t >= 0.02) throw Error("body failed");
    });
    EXPECT_THROW(s.Run(m, 5.0), Error);
  }
}

}  // namespace
}  // namespace trocar::control
