// Bounded single-producer single-consumer ring: the only channel between
// navd's real-time threads. Capacity is fixed at construction; nothing is
// allocated afterwards. Each slot carries a flag, full or empty, set by the
// producer when it has constructed the element and cleared by the consumer
// when it has destroyed it: a side reads only the slot it works on and never
// the other side's index, so the only lines the two threads share are the
// slots' (rt/README.md measures why this beats cached indices). Ordering is
// carried by acquire/release on the flags themselves so that ThreadSanitizer
// can verify it.
#pragma once

#include <atomic>
#include <cassert>
#include <cstddef>
#include <limits>
#include <memory>
#include <new>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>

#include "rt/cache_line.hpp"

namespace rt {

// What a ring counts about itself, per side. The default counts nothing and
// takes no space; RingBlockCounter counts the calls that found the ring full
// (producer) or empty (consumer). Each side's count sits on that side's own
// cache line.
struct NoRingProbe {
  struct Side {
    void blocked() noexcept {}
  };
};

struct RingBlockCounter {
  struct Side {
    std::size_t blocked_calls = 0;
    void blocked() noexcept { ++blocked_calls; }
  };
};

template <typename T, typename Probe = NoRingProbe>
class SpscRing {
  // pop(), try_pop() and the destructor are noexcept and destroy elements.
  static_assert(std::is_nothrow_destructible_v<T>, "SpscRing<T>: T must be nothrow-destructible");

  struct Slot {
    alignas(T) unsigned char storage[sizeof(T)];  // the element, while full
    std::atomic<bool> full{false};
    T* get() noexcept { return std::launder(reinterpret_cast<T*>(storage)); }
  };

 public:
  // Throws std::invalid_argument for 0 and std::length_error when the slots
  // could not be counted in a size_t (the allocation would wrap).
  explicit SpscRing(std::size_t capacity) : slots_count_(slots_for(capacity)) {
    // Whole cache lines of our own: no slot shares a line with a neighbouring
    // heap object.
    slots_ = static_cast<Slot*>(::operator new(bytes(), std::align_val_t{kAlign}));
    for (std::size_t i = 0; i < slots_count_; ++i) new (&slots_[i]) Slot();
  }

  ~SpscRing() {
    while (front() != nullptr) pop();
    for (std::size_t i = 0; i < slots_count_; ++i) slots_[i].~Slot();
    ::operator delete(slots_, bytes(), std::align_val_t{kAlign});
  }

  SpscRing(const SpscRing&) = delete;
  SpscRing& operator=(const SpscRing&) = delete;

  template <typename... Args>
  [[nodiscard]] bool try_emplace(Args&&... args) noexcept(std::is_nothrow_constructible_v<T, Args&&...>) {
    Slot& slot = slots_[write_];
    if (slot.full.load(std::memory_order_acquire)) {
      producer_probe_.blocked();
      return false;
    }
    new (slot.storage) T(std::forward<Args>(args)...);
    slot.full.store(true, std::memory_order_release);
    write_ = write_ + 1 == slots_count_ ? 0 : write_ + 1;
    written_.store(written_.load(std::memory_order_relaxed) + 1, std::memory_order_release);
    return true;
  }

  [[nodiscard]] bool try_push(const T& v) noexcept(std::is_nothrow_copy_constructible_v<T>) { return try_emplace(v); }
  [[nodiscard]] bool try_push(T&& v) noexcept(std::is_nothrow_move_constructible_v<T>) {
    return try_emplace(std::move(v));
  }

  // Consumer: the oldest element, or nullptr when empty.
  [[nodiscard]] T* front() noexcept {
    Slot& slot = slots_[read_];
    if (!slot.full.load(std::memory_order_acquire)) {
      consumer_probe_.blocked();
      return nullptr;
    }
    return slot.get();
  }

  // Consumer: drops the element front() returned; front() must be non-null.
  void pop() noexcept {
    Slot& slot = slots_[read_];
    assert(slot.full.load(std::memory_order_acquire) && "pop() on an empty SpscRing");
    release(slot);
  }

  [[nodiscard]] bool try_pop(T& out) noexcept(std::is_nothrow_move_assignable_v<T>) {
    Slot& slot = slots_[read_];
    if (!slot.full.load(std::memory_order_acquire)) {
      consumer_probe_.blocked();
      return false;
    }
    out = std::move(*slot.get());
    release(slot);
    return true;
  }

  // Approximate when called concurrently; exact from either side when the
  // other is quiescent.
  std::size_t size() const noexcept {
    const std::size_t read = read_count_.load(std::memory_order_acquire);
    const std::size_t written = written_.load(std::memory_order_acquire);
    return written >= read ? written - read : 0;
  }
  bool empty() const noexcept { return size() == 0; }
  std::size_t capacity() const noexcept { return slots_count_; }

  // The probe's counts; read them when both sides are quiescent.
  const typename Probe::Side& producer_probe() const noexcept { return producer_probe_; }
  const typename Probe::Side& consumer_probe() const noexcept { return consumer_probe_; }

 private:
  static constexpr std::size_t kAlign = alignof(Slot) > kCacheLine ? alignof(Slot) : kCacheLine;

  static std::size_t slots_for(std::size_t capacity) {
    if (capacity < 1) throw std::invalid_argument("SpscRing capacity must be at least 1");
    // capacity slots of sizeof(Slot) bytes, rounded up to whole cache lines.
    constexpr std::size_t kMaxCapacity = (std::numeric_limits<std::size_t>::max() - kAlign) / sizeof(Slot);
    if (capacity > kMaxCapacity) {
      throw std::length_error("SpscRing capacity " + std::to_string(capacity) + " exceeds the largest possible, " +
                              std::to_string(kMaxCapacity));
    }
    return capacity;
  }
  std::size_t bytes() const noexcept {
    return (slots_count_ * sizeof(Slot) + kAlign - 1) / kAlign * kAlign;
  }

  void release(Slot& slot) noexcept {
    slot.get()->~T();
    slot.full.store(false, std::memory_order_release);
    read_ = read_ + 1 == slots_count_ ? 0 : read_ + 1;
    read_count_.store(read_count_.load(std::memory_order_relaxed) + 1, std::memory_order_release);
  }

  const std::size_t slots_count_;
  Slot* slots_ = nullptr;

  // Each side's position and its count of elements passed, for size(): the
  // other side never reads them on its own paths.
  alignas(kCacheLine) std::size_t write_ = 0;
  std::atomic<std::size_t> written_{0};
  [[no_unique_address]] typename Probe::Side producer_probe_;
  alignas(kCacheLine) std::size_t read_ = 0;
  std::atomic<std::size_t> read_count_{0};
  [[no_unique_address]] typename Probe::Side consumer_probe_;
  char tail_padding_[kCacheLine - 2 * sizeof(std::size_t)] = {};
};

}  // namespace rt
