// Monotonic time for every thread: one clock (CLOCK_MONOTONIC) in nanoseconds,
// so timestamps from different threads and processes on this machine compare.
// Code that paces or judges time (PeriodicLoop, Heartbeat, Supervisor) takes
// a Clock, as LevelDB's code takes an Env: the real clock by default, a fake
// one in tests, so that counting can be tested without depending on how
// busy the machine is.
#pragma once

#include <chrono>
#include <cstdint>
#include <ctime>
#include <string>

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

// The time source of a loop or a supervisor. Implementations must not
// allocate, lock or block other than in sleep_until: they run on RT threads.
class Clock {
 public:
  virtual ~Clock() = default;
  virtual int64_t now_ns() noexcept = 0;
  // Returns at or after `deadline_ns` on this clock.
  virtual void sleep_until(int64_t deadline_ns) noexcept = 0;

  // CLOCK_MONOTONIC and clock_nanosleep; one instance for the process.
  static Clock& real() noexcept;
};

// Monotonic stamp -> wall-clock time, by the offset between the two clocks
// now (a later NTP step moves old stamps with it: fine for log lines).
// `mono_now_ns` and `wall_now` are the two clocks read together.
std::chrono::system_clock::time_point to_wall_clock(int64_t stamp_ns, int64_t mono_now_ns,
                                                    std::chrono::system_clock::time_point wall_now) noexcept;
std::chrono::system_clock::time_point to_wall_clock(int64_t stamp_ns) noexcept;

// "2026-12-14T05:21:12.345678Z" (UTC, microseconds): a log line's stamp.
std::string wall_clock_text(std::chrono::system_clock::time_point t);

}  // namespace rt
