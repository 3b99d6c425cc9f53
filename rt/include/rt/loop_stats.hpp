// Constant-memory statistics of a periodic loop, measured as cyclictest does:
// wake latency = actual wake time - intended absolute wake time. A fixed
// histogram gives percentiles without storing samples.
#pragma once

#include <array>
#include <cstdint>

namespace rt {

// Bins: 1 us wide below 1 ms, 100 us wide from 1 ms to 100 ms, then one
// overflow bin. Percentiles report the bin's upper edge (conservative).
class LatencyHistogram {
 public:
  static constexpr int kFineBins = 1000;
  static constexpr int kCoarseBins = 990;
  static constexpr int kBins = kFineBins + kCoarseBins + 1;

  void add(int64_t ns) noexcept;
  uint64_t count() const noexcept { return count_; }
  // q in [0, 1]; 0 when empty.
  int64_t percentile_ns(double q) const noexcept;
  void clear() noexcept;

 private:
  std::array<uint32_t, kBins> bins_{};
  uint64_t count_ = 0;
};

struct Summary {
  int64_t min_ns = 0;
  int64_t max_ns = 0;
  double mean_ns = 0.0;
  uint64_t n = 0;

  void add(int64_t ns) noexcept {
    if (n == 0 || ns < min_ns) min_ns = ns;
    if (n == 0 || ns > max_ns) max_ns = ns;
    ++n;
    mean_ns += (static_cast<double>(ns) - mean_ns) / static_cast<double>(n);
  }
};

// What a loop publishes to the non-real-time reporter.
struct LoopStats {
  uint64_t cycles = 0;
  uint64_t overruns = 0;        // cycles whose body ended after the next deadline
  uint64_t missed_periods = 0;  // deadlines skipped instead of run late in a burst
  double period_s = 0.0;
  double elapsed_s = 0.0;
  Summary wake;                 // wake latency
  Summary exec;                 // body execution time
  int64_t wake_p50_ns = 0;
  int64_t wake_p99_ns = 0;

  double rate_hz() const { return elapsed_s > 0 ? static_cast<double>(cycles) / elapsed_s : 0.0; }
};

}  // namespace rt
