// LogChannel: see rt/rt_log.hpp. vsnprintf into a fixed buffer does not
// allocate for the integer, string and fixed-point formats used on RT paths.
#include "rt/rt_log.hpp"

#include <cstdio>

#include "rt/clock.hpp"

namespace rt {

bool LogChannel::log(LogLevel level, const char* fmt, ...) noexcept {
  LogEvent e;
  e.stamp_ns = now_ns();
  e.level = level;
  va_list ap;
  va_start(ap, fmt);
  std::vsnprintf(e.text, sizeof(e.text), fmt, ap);
  va_end(ap);
  if (!ring_.try_push(e)) {
    dropped_.fetch_add(1, std::memory_order_relaxed);
    return false;
  }
  return true;
}

}  // namespace rt
