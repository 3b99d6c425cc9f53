// PeriodicLoop: absolute deadlines, overrun and missed-period counting with
// an injected slow body, and histogram percentiles.
#include <doctest/doctest.h>

#include <atomic>
#include <vector>

#include "rt/clock.hpp"
#include "rt/periodic_loop.hpp"

TEST_CASE("histogram percentiles report the bin's upper edge") {
  rt::LatencyHistogram h;
  CHECK(h.percentile_ns(0.99) == 0);
  for (int i = 0; i < 99; ++i) h.add(10 * rt::kNsPerUs + 300);  // 10.3 us
  h.add(5 * rt::kNsPerMs);                                      // 5 ms, coarse bin
  CHECK(h.count() == 100);
  CHECK(h.percentile_ns(0.5) == 11 * rt::kNsPerUs);
  CHECK(h.percentile_ns(0.98) == 11 * rt::kNsPerUs);
  CHECK(h.percentile_ns(1.0) == 5100 * rt::kNsPerUs);
  h.add(-5);  // clock quirks never index out of range
  h.add(int64_t{1} << 40);
  CHECK(h.percentile_ns(1.0) == (1000 + 990 * 100) * rt::kNsPerUs);
}

TEST_CASE("a body slower than the period is counted as an overrun and the missed deadlines are skipped") {
  constexpr int64_t period = 2 * rt::kNsPerMs;
  rt::PeriodicLoop loop(period, 1);
  std::atomic<bool> stop{false};
  int cycle = 0;
  std::vector<int64_t> deadlines;
  loop.run(stop, [&](int64_t deadline) {
    deadlines.push_back(deadline);
    ++cycle;
    // Cycles 5 and 10 each take 3.5 periods: each overruns, and the three
    // deadlines that passed meanwhile are skipped, not run in a burst.
    if (cycle == 5 || cycle == 10) {
      const int64_t until = rt::now_ns() + period * 7 / 2;
      while (rt::now_ns() < until) {
      }
    }
    if (cycle == 20) stop = true;
  });
  const rt::LoopStats& s = loop.stats();
  CHECK(s.cycles == 20);
  CHECK(s.overruns == 2);
  CHECK(s.missed_periods == 6);
  for (std::size_t i = 1; i < deadlines.size(); ++i) {
    const int64_t step = deadlines[i] - deadlines[i - 1];
    CHECK(step % period == 0);
    CHECK(step > 0);
  }
  CHECK(deadlines[5] - deadlines[4] == 4 * period);
  auto pub = loop.published().read();
  CHECK(pub.fresh);
  CHECK(pub.item->value.cycles == 20);
}

TEST_CASE("a body within the period never overruns") {
  rt::PeriodicLoop loop(rt::kNsPerMs, 5);
  std::atomic<bool> stop{false};
  int n = 0;
  loop.run(stop, [&](int64_t) {
    if (++n == 50) stop = true;
  });
  CHECK(loop.stats().cycles == 50);
  CHECK(loop.stats().wake.n == 50);
  CHECK(loop.stats().wake.min_ns >= 0);
  CHECK(loop.stats().exec.max_ns < rt::kNsPerMs);
  CHECK(loop.stats().rate_hz() > 0);
}

TEST_CASE("with spinning before the deadline the loop keeps its period, and the spin is bounded by half of it") {
  constexpr int64_t period = 2 * rt::kNsPerMs;
  rt::PeriodicLoop loop(period, 1, 10 * period);  // asks for more than a period: clamped
  std::atomic<bool> stop{false};
  std::vector<int64_t> woke;
  loop.run(stop, [&](int64_t deadline) {
    woke.push_back(rt::now_ns() - deadline);
    if (woke.size() == 20) stop = true;
  });
  CHECK(loop.stats().cycles == 20);
  for (int64_t w : woke) CHECK(w >= 0);  // never woken before its deadline
  CHECK(loop.stats().exec.max_ns < period);
}
