// A Clock for tests that only moves when told to: sleeping jumps to the
// deadline (plus an optional wake latency), a body "takes" time by advance(),
// and each read can tick forward a little so that spin-waits terminate.
#pragma once

#include <algorithm>
#include <cstdint>

#include "rt/clock.hpp"

namespace testutil {

class FakeClock final : public rt::Clock {
 public:
  explicit FakeClock(int64_t start_ns = 1000 * rt::kNsPerSec) : now_(start_ns) {}

  int64_t now_ns() noexcept override {
    const int64_t t = now_;
    now_ += step_per_read_;
    return t;
  }
  void sleep_until(int64_t deadline_ns) noexcept override {
    ++sleeps_;
    last_sleep_deadline_ = deadline_ns;
    now_ = std::max(now_, deadline_ns) + wake_latency_;
  }

  void advance(int64_t ns) { now_ += ns; }
  void set_wake_latency(int64_t ns) { wake_latency_ = ns; }
  void set_step_per_read(int64_t ns) { step_per_read_ = ns; }
  int64_t peek() const { return now_; }
  int sleeps() const { return sleeps_; }
  int64_t last_sleep_deadline() const { return last_sleep_deadline_; }

 private:
  int64_t now_;
  int64_t wake_latency_ = 0;
  int64_t step_per_read_ = 0;
  int sleeps_ = 0;
  int64_t last_sleep_deadline_ = 0;
};

}  // namespace testutil
