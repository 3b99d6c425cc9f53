// Logging from real-time threads without blocking or allocating: a thread
// formats a fixed-size event into its own SPSC ring; a logger thread drains
// every channel into spdlog (or any sink). A full ring drops the event and
// counts it; the producer never waits. Each event carries the monotonic time
// it was logged at (stamp_ns), not the time it was drained, which can be a
// drain period later: sinks print it with rt::to_wall_clock (rt/clock.hpp).
#pragma once

#include <atomic>
#include <cstdarg>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "rt/spsc_ring.hpp"

namespace rt {

enum class LogLevel : uint8_t { Debug, Info, Warn, Error };

struct LogEvent {
  int64_t stamp_ns = 0;
  LogLevel level = LogLevel::Info;
  char text[119] = {};
};

class LogChannel {
 public:
  LogChannel(std::string source, std::size_t capacity) : source_(std::move(source)), ring_(capacity) {}

  // Producer (the RT thread).
  bool log(LogLevel level, const char* fmt, ...) noexcept __attribute__((format(printf, 3, 4)));
  uint64_t dropped() const noexcept { return dropped_.load(std::memory_order_relaxed); }

  // Consumer (the logger thread): sink(source, event) for each event, oldest
  // first.
  template <typename Sink>
  std::size_t drain(Sink&& sink) {
    std::size_t n = 0;
    while (LogEvent* e = ring_.front()) {
      sink(source_, *e);
      ring_.pop();
      ++n;
    }
    return n;
  }
  const std::string& source() const { return source_; }

 private:
  std::string source_;
  SpscRing<LogEvent> ring_;
  std::atomic<uint64_t> dropped_{0};
};

}  // namespace rt
