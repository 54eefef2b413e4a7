#include "server/executor.h"

#include <time.h>

#include <atomic>
#include <chrono>
#include <thread>
#include <vector>

#include "gtest/gtest.h"

namespace ratslam::server {
namespace {

double ProcessCpuSeconds() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

TEST(ExecutorTest, RunsTasksInOrderAndWhatIsQueuedBeforeItGoes) {
  std::vector<int> ran;
  {
    Executor executor;
    for (int i = 0; i < 100; ++i) executor.Post([&ran, i] { ran.push_back(i); });
  }
  ASSERT_EQ(ran.size(), 100u);
  for (int i = 0; i < 100; ++i) EXPECT_EQ(ran[i], i);
}

TEST(ExecutorTest, TicksWhileIdle) {
  std::atomic<int> ticks{0};
  {
    Executor executor([&ticks] { ++ticks; }, std::chrono::milliseconds(10));
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  EXPECT_GE(ticks.load(), 3);
}

// An executor without a tick spun a core for good once its first period had passed (the
// server's transfers executor did, on every idle server).
TEST(ExecutorTest, AnIdleExecutorSleeps) {
  for (const bool with_tick : {false, true}) {
    SCOPED_TRACE(with_tick);
    Executor executor(with_tick ? std::function<void()>([] {}) : std::function<void()>(),
                      std::chrono::milliseconds(20));
    std::this_thread::sleep_for(std::chrono::milliseconds(50));  // past its first period
    const double before = ProcessCpuSeconds();
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    // Spinning costs the whole half second; sleeping, next to nothing.
    EXPECT_LT(ProcessCpuSeconds() - before, 0.2);
  }
}

}  // namespace
}  // namespace ratslam::server
