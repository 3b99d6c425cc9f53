// The real clock and the monotonic-to-wall-clock conversion: see rt/clock.hpp.
#include "rt/clock.hpp"

#include <cerrno>
#include <cstdio>

namespace rt {

int sleep_until(int64_t deadline_ns) {
  const timespec ts = to_timespec(deadline_ns);
  int rc = 0;
  do {
    rc = clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr);
  } while (rc == EINTR);
  return rc;
}

namespace {

class RealClock final : public Clock {
 public:
  int64_t now_ns() noexcept override { return rt::now_ns(); }
  void sleep_until(int64_t deadline_ns) noexcept override { rt::sleep_until(deadline_ns); }
};

}  // namespace

Clock& Clock::real() noexcept {
  static RealClock clock;
  return clock;
}

std::chrono::system_clock::time_point to_wall_clock(int64_t stamp_ns, int64_t mono_now_ns,
                                                    std::chrono::system_clock::time_point wall_now) noexcept {
  const auto age = std::chrono::nanoseconds(mono_now_ns - stamp_ns);
  return wall_now - std::chrono::duration_cast<std::chrono::system_clock::duration>(age);
}

std::chrono::system_clock::time_point to_wall_clock(int64_t stamp_ns) noexcept {
  const int64_t mono = now_ns();
  return to_wall_clock(stamp_ns, mono, std::chrono::system_clock::now());
}

std::string wall_clock_text(std::chrono::system_clock::time_point t) {
  const auto us = std::chrono::duration_cast<std::chrono::microseconds>(t.time_since_epoch()).count();
  // Floor division, so that times before 1970 still get a positive fraction.
  int64_t secs = us / 1000000;
  int64_t frac = us % 1000000;
  if (frac < 0) {
    frac += 1000000;
    --secs;
  }
  const time_t tt = static_cast<time_t>(secs);
  tm utc{};
  gmtime_r(&tt, &utc);
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%04d-%02d-%02dT%02d:%02d:%02d.%06lldZ", utc.tm_year + 1900, utc.tm_mon + 1,
                utc.tm_mday, utc.tm_hour, utc.tm_min, utc.tm_sec, static_cast<long long>(frac));
  return buf;
}

}  // namespace rt
