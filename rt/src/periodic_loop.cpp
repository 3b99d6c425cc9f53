// PeriodicLoop and LatencyHistogram: see rt/periodic_loop.hpp, rt/loop_stats.hpp.
#include "rt/periodic_loop.hpp"

#include <algorithm>
#include <stdexcept>
#include <string>

#include "rt/clock.hpp"

namespace rt {

void LatencyHistogram::add(int64_t ns) noexcept {
  const int64_t us = ns < 0 ? 0 : ns / kNsPerUs;
  int bin = 0;
  if (us < kFineBins) {
    bin = static_cast<int>(us);
  } else if (us < kFineBins + static_cast<int64_t>(kCoarseBins) * 100) {
    bin = kFineBins + static_cast<int>((us - kFineBins) / 100);
  } else {
    bin = kBins - 1;
  }
  ++bins_[static_cast<std::size_t>(bin)];
  ++count_;
}

int64_t LatencyHistogram::percentile_ns(double q) const noexcept {
  if (count_ == 0) return 0;
  const auto rank = static_cast<uint64_t>(q * static_cast<double>(count_ - 1)) + 1;
  uint64_t seen = 0;
  for (int bin = 0; bin < kBins; ++bin) {
    seen += bins_[static_cast<std::size_t>(bin)];
    if (seen >= rank && bin < kBins - 1) {
      const int64_t upper_us = bin < kFineBins ? bin + 1 : kFineBins + static_cast<int64_t>(bin - kFineBins + 1) * 100;
      return upper_us * kNsPerUs;
    }
  }
  return static_cast<int64_t>(kFineBins + kCoarseBins * 100) * kNsPerUs;
}

void LatencyHistogram::clear() noexcept {
  bins_.fill(0);
  count_ = 0;
}

PeriodicLoop::PeriodicLoop(int64_t period_ns, int publish_every, int64_t spin_ns, Clock& clock)
    : clock_(clock),
      period_ns_(period_ns),
      publish_every_(publish_every < 1 ? 1 : publish_every),
      spin_ns_(std::clamp<int64_t>(spin_ns, 0, period_ns / 2)) {
  if (period_ns <= 0) throw std::invalid_argument("PeriodicLoop period must be positive, got " + std::to_string(period_ns) + " ns");
  stats_.period_s = static_cast<double>(period_ns) / kNsPerSec;
}

void PeriodicLoop::start() noexcept {
  start_ns_ = clock_.now_ns();
  next_deadline_ns_ = start_ns_ + period_ns_;
}

int64_t PeriodicLoop::wait() noexcept {
  if (spin_ns_ > 0) {
    clock_.sleep_until(next_deadline_ns_ - spin_ns_);
    while (clock_.now_ns() < next_deadline_ns_) {
    }
  } else {
    clock_.sleep_until(next_deadline_ns_);
  }
  woke_ns_ = clock_.now_ns();
  const int64_t latency = woke_ns_ - next_deadline_ns_;
  stats_.wake.add(latency);
  wake_hist_.add(latency);
  return next_deadline_ns_;
}

void PeriodicLoop::end_cycle() noexcept {
  const int64_t done = clock_.now_ns();
  stats_.exec.add(done - woke_ns_);
  ++stats_.cycles;
  next_deadline_ns_ += period_ns_;
  if (done > next_deadline_ns_) {
    ++stats_.overruns;
    const int64_t behind = (done - next_deadline_ns_) / period_ns_ + 1;
    stats_.missed_periods += static_cast<uint64_t>(behind);
    next_deadline_ns_ += behind * period_ns_;
  }
  if (stats_.cycles % static_cast<uint64_t>(publish_every_) == 0) publish();
}

void PeriodicLoop::publish() noexcept {
  const int64_t now = clock_.now_ns();
  stats_.elapsed_s = static_cast<double>(now - start_ns_) / kNsPerSec;
  // A bin's upper edge can lie above the largest sample: clamp to it.
  stats_.wake_p50_ns = std::min(wake_hist_.percentile_ns(0.50), stats_.wake.max_ns);
  stats_.wake_p99_ns = std::min(wake_hist_.percentile_ns(0.99), stats_.wake.max_ns);
  published_.publish(stats_, now);
}

}  // namespace rt
