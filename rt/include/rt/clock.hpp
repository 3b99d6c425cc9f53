// Monotonic time for every thread: one clock (CLOCK_MONOTONIC) in nanoseconds,
// so timestamps from different threads and processes on this machine compare.
#pragma once

#include <cstdint>
#include <ctime>

namespace rt {

inline constexpr int64_t kNsPerUs = 1000;
inline constexpr int64_t kNsPerMs = 1000 * 1000;
inline constexpr int64_t kNsPerSec = 1000 * 1000 * 1000;

inline int64_t now_ns() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<int64_t>(ts.tv_sec) * kNsPerSec + ts.tv_nsec;
}

inline timespec to_timespec(int64_t ns) {
  timespec ts{};
  ts.tv_sec = static_cast<time_t>(ns / kNsPerSec);
  ts.tv_nsec = static_cast<long>(ns % kNsPerSec);
  return ts;
}

// Sleeps until the absolute monotonic time `deadline_ns`, retrying on EINTR.
// clock_nanosleep returns the error number; it does not set errno.
int sleep_until(int64_t deadline_ns);

}  // namespace rt
