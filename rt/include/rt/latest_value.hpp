// Latest-value (triple) buffer: one writer publishes "the most recent state",
// one reader takes the newest without ever waiting for the writer or seeing a
// torn value. Every value carries a sequence number and a timestamp, so the
// reader can tell fresh from stale and count the values it never saw.
// Three slots: the writer owns one, the reader owns one, the third ("middle")
// is swapped atomically with a "new data" bit, as in boost's spsc_value.
// Each slot, the shared index, and each side's private state sit on cache
// lines of their own, so the writer filling its slot never invalidates the
// line the reader is reading.
#pragma once

#include <atomic>
#include <cstdint>

#include "rt/cache_line.hpp"

namespace rt {

template <typename T>
struct Stamped {
  T value{};
  uint64_t seq = 0;       // 1 for the first published value; 0 = nothing yet
  int64_t stamp_ns = 0;   // producer's monotonic time for this value
};

template <typename T>
class LatestValue {
 public:
  struct Read {
    const Stamped<T>* item;  // never null; item->seq == 0 until the first publish
    bool fresh;              // published since the previous read()
    uint64_t skipped;        // values published but overwritten before this read
  };

  LatestValue() = default;
  LatestValue(const LatestValue&) = delete;
  LatestValue& operator=(const LatestValue&) = delete;

  // Writer side.
  void publish(const T& value, int64_t stamp_ns) noexcept {
    Stamped<T>& slot = slots_[write_idx_].item;
    slot.value = value;
    slot.seq = ++published_;
    slot.stamp_ns = stamp_ns;
    const uint8_t old = middle_.exchange(static_cast<uint8_t>(write_idx_ | kFresh), std::memory_order_acq_rel);
    write_idx_ = old & kIndexMask;
  }

  // Reader side.
  Read read() noexcept {
    bool fresh = false;
    if (middle_.load(std::memory_order_relaxed) & kFresh) {
      const uint8_t old = middle_.exchange(read_idx_, std::memory_order_acq_rel);
      read_idx_ = old & kIndexMask;
      fresh = true;
    }
    const Stamped<T>& item = slots_[read_idx_].item;
    uint64_t skipped = 0;
    if (fresh) {
      skipped = item.seq - last_seq_ - 1;
      last_seq_ = item.seq;
    }
    return Read{&item, fresh, skipped};
  }

 private:
  static constexpr uint8_t kFresh = 0x4;
  static constexpr uint8_t kIndexMask = 0x3;

  struct alignas(kCacheLine) Slot {
    Stamped<T> item;
  };

  Slot slots_[3];
  alignas(kCacheLine) std::atomic<uint8_t> middle_{1};
  alignas(kCacheLine) uint8_t write_idx_ = 0;
  uint64_t published_ = 0;  // writer only
  alignas(kCacheLine) uint8_t read_idx_ = 2;
  uint64_t last_seq_ = 0;  // reader only
};

}  // namespace rt
