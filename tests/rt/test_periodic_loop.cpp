// PeriodicLoop: overrun and missed-period counting, wake latency, execution
// time, spinning and publishing, each exactly against a fake clock; one
// smoke test on the real clock whose checks hold however loaded the machine.
#include <doctest/doctest.h>

#include <atomic>
#include <stdexcept>
#include <vector>

#include "fake_clock.hpp"
#include "rt/clock.hpp"
#include "rt/periodic_loop.hpp"

namespace {

constexpr int64_t kPeriod = 2 * rt::kNsPerMs;

// Runs `cycles` cycles; body(cycle, deadline) returns how long that cycle's
// body takes on the fake clock.
template <typename Body>
std::vector<int64_t> run_cycles(rt::PeriodicLoop& loop, int cycles, Body&& body) {
  std::atomic<bool> stop{false};
  std::vector<int64_t> deadlines;
  loop.run(stop, [&](int64_t deadline) {
    deadlines.push_back(deadline);
    body(static_cast<int>(deadlines.size()), deadline);
    if (static_cast<int>(deadlines.size()) == cycles) stop = true;
  });
  return deadlines;
}

}  // namespace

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
  testutil::FakeClock clock;
  rt::PeriodicLoop loop(kPeriod, 1, 0, clock);
  // Cycles 5 and 10 each take 3.5 periods: each overruns, and the three
  // deadlines that passed meanwhile are skipped, not run in a burst.
  const auto deadlines = run_cycles(loop, 20, [&](int cycle, int64_t) {
    clock.advance(cycle == 5 || cycle == 10 ? kPeriod * 7 / 2 : kPeriod / 10);
  });
  const rt::LoopStats& s = loop.stats();
  CHECK(s.cycles == 20);
  CHECK(s.overruns == 2);
  CHECK(s.missed_periods == 6);
  REQUIRE(deadlines.size() == 20);
  for (std::size_t i = 1; i < deadlines.size(); ++i) {
    const int64_t step = deadlines[i] - deadlines[i - 1];
    CHECK(step == (i == 5 || i == 10 ? 4 * kPeriod : kPeriod));
  }
  CHECK(s.exec.max_ns == kPeriod * 7 / 2);
  CHECK(s.exec.min_ns == kPeriod / 10);
  CHECK(s.wake.max_ns == 0);
  auto pub = loop.published().read();
  CHECK(pub.fresh);
  CHECK(pub.item->value.cycles == 20);
  CHECK(pub.item->value.missed_periods == 6);
}

TEST_CASE("a body that ends exactly on the next deadline is on time; one nanosecond later skips that deadline") {
  testutil::FakeClock clock;
  rt::PeriodicLoop loop(kPeriod, 1, 0, clock);
  const auto deadlines = run_cycles(loop, 4, [&](int cycle, int64_t) { clock.advance(kPeriod + (cycle == 3 ? 1 : 0)); });
  CHECK(loop.stats().overruns == 1);
  CHECK(loop.stats().missed_periods == 1);
  REQUIRE(deadlines.size() == 4);
  CHECK(deadlines[1] - deadlines[0] == kPeriod);
  CHECK(deadlines[2] - deadlines[1] == kPeriod);
  CHECK(deadlines[3] - deadlines[2] == 2 * kPeriod);
}

TEST_CASE("wake latency and execution time are measured from the deadline and from the wake-up") {
  testutil::FakeClock clock;
  clock.set_wake_latency(30 * rt::kNsPerUs);
  rt::PeriodicLoop loop(kPeriod, 5, 0, clock);
  const int64_t t0 = clock.peek();
  const auto deadlines = run_cycles(loop, 20, [&](int, int64_t) { clock.advance(100 * rt::kNsPerUs); });
  const rt::LoopStats& s = loop.stats();
  CHECK(deadlines.front() == t0 + kPeriod);
  CHECK(s.wake.n == 20);
  CHECK(s.wake.min_ns == 30 * rt::kNsPerUs);
  CHECK(s.wake.max_ns == 30 * rt::kNsPerUs);
  CHECK(s.exec.min_ns == 100 * rt::kNsPerUs);
  CHECK(s.exec.max_ns == 100 * rt::kNsPerUs);
  CHECK(s.overruns == 0);
  const auto pub = loop.published().read();
  REQUIRE(pub.fresh);
  CHECK(pub.item->value.wake_p50_ns == 30 * rt::kNsPerUs);  // bin edge clamped to the largest sample
  CHECK(pub.item->value.wake_p99_ns == 30 * rt::kNsPerUs);
  // 20 cycles ended 130 us after the 20th deadline.
  CHECK(pub.item->value.elapsed_s == doctest::Approx((20.0 * kPeriod + 130.0 * rt::kNsPerUs) / rt::kNsPerSec));
  CHECK(pub.item->value.rate_hz() == doctest::Approx(20.0 / pub.item->value.elapsed_s));
}

TEST_CASE("statistics are published every publish_every cycles, and once more when the loop stops") {
  testutil::FakeClock clock;
  rt::PeriodicLoop loop(kPeriod, 5, 0, clock);
  std::vector<uint64_t> seen;
  std::atomic<bool> stop{false};
  int n = 0;
  loop.run(stop, [&](int64_t) {
    const auto r = loop.published().read();
    if (r.fresh) seen.push_back(r.item->value.cycles);
    if (++n == 12) stop = true;
  });
  CHECK(seen == std::vector<uint64_t>{5, 10});
  const auto last = loop.published().read();
  CHECK(last.fresh);
  CHECK(last.item->value.cycles == 12);
}

TEST_CASE("with spinning the loop sleeps until the spin time before each deadline, bounded by half a period") {
  testutil::FakeClock clock;
  clock.set_step_per_read(rt::kNsPerUs);  // the clock moves while the loop spins on it
  rt::PeriodicLoop loop(kPeriod, 1, 10 * kPeriod, clock);  // asks for more than a period: clamped
  std::vector<int64_t> early;
  std::atomic<bool> stop{false};
  loop.run(stop, [&](int64_t deadline) {
    early.push_back(deadline - clock.last_sleep_deadline());
    if (early.size() == 10) stop = true;
  });
  CHECK(loop.stats().cycles == 10);
  for (int64_t e : early) CHECK(e == kPeriod / 2);
  CHECK(loop.stats().wake.min_ns >= 0);  // never woken before its deadline
  CHECK(loop.stats().wake.max_ns <= rt::kNsPerUs);
}

TEST_CASE("a period that is not positive is refused") {
  CHECK_THROWS_AS(rt::PeriodicLoop(0), std::invalid_argument);
  CHECK_THROWS_AS(rt::PeriodicLoop(-kPeriod), std::invalid_argument);
}

TEST_CASE("real clock smoke test: deadlines stay on the period grid and every deadline is either run or counted") {
  constexpr int64_t period = rt::kNsPerMs;
  rt::PeriodicLoop loop(period, 5);
  const int64_t t0 = rt::now_ns();
  const auto deadlines = run_cycles(loop, 50, [](int, int64_t) {});
  const rt::LoopStats& s = loop.stats();
  REQUIRE(deadlines.size() == 50);
  CHECK(s.cycles == 50);
  CHECK(deadlines.front() > t0);
  for (std::size_t i = 1; i < deadlines.size(); ++i) {
    const int64_t step = deadlines[i] - deadlines[i - 1];
    CHECK(step > 0);
    CHECK(step % period == 0);
  }
  // However late the machine woke us, no deadline is lost: each one was
  // either run or counted as missed.
  CHECK(s.cycles + s.missed_periods == static_cast<uint64_t>((deadlines.back() - deadlines.front()) / period + 1));
  CHECK(s.wake.min_ns >= 0);
  CHECK(s.elapsed_s >= 49.0 * period / rt::kNsPerSec);
}
