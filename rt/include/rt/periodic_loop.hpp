// Fixed-rate loop on absolute deadlines (clock_nanosleep TIMER_ABSTIME on
// CLOCK_MONOTONIC). A late cycle never triggers a burst of catch-up cycles:
// missed deadlines are skipped and counted, as in ros2_control's sleeping
// policies. Statistics are kept in constant memory and published through a
// latest-value buffer to whoever reports them. Time comes from an injected
// Clock (the real one by default), so the counting is testable exactly.
#pragma once

#include <atomic>
#include <cstdint>
#include <string>

#include "rt/clock.hpp"
#include "rt/latest_value.hpp"
#include "rt/loop_stats.hpp"

namespace rt {

class PeriodicLoop {
 public:
  // spin_ns > 0: sleep until that long before each deadline, then spin on
  // the clock to it. On machines whose idle wake-up is slow (virtual CPUs
  // that halt to the host) this trades spin_ns of CPU per cycle for wake
  // latency; 0 sleeps all the way. `clock` must outlive the loop.
  explicit PeriodicLoop(int64_t period_ns, int publish_every = 10, int64_t spin_ns = 0,
                        Clock& clock = Clock::real());

  // Sets the first deadline one period from now.
  void start() noexcept;
  // Sleeps until the next deadline and records the wake latency. Returns the
  // deadline that was woken for (the cycle's nominal time).
  int64_t wait() noexcept;
  // Marks the end of the cycle's body: records execution time and overrun,
  // and advances the deadline, skipping any periods already missed.
  void end_cycle() noexcept;

  // Runs body() every period until stop becomes true.
  template <typename Body>
  void run(const std::atomic<bool>& stop, Body&& body) {
    start();
    while (!stop.load(std::memory_order_relaxed)) {
      const int64_t deadline = wait();
      body(deadline);
      end_cycle();
    }
    publish();
  }

  int64_t period_ns() const noexcept { return period_ns_; }
  const LoopStats& stats() const noexcept { return stats_; }  // loop thread only
  LatestValue<LoopStats>& published() noexcept { return published_; }
  void publish() noexcept;

 private:
  Clock& clock_;
  int64_t period_ns_;
  int publish_every_;
  int64_t spin_ns_;
  int64_t start_ns_ = 0;
  int64_t next_deadline_ns_ = 0;
  int64_t woke_ns_ = 0;
  LoopStats stats_;
  LatencyHistogram wake_hist_;
  LatestValue<LoopStats> published_;
};

}  // namespace rt
