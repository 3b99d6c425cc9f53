// Bounded single-producer single-consumer ring: the only channel between
// navd's real-time threads. Capacity is fixed at construction; nothing is
// allocated afterwards. Modelled on rigtorp/SPSCQueue: each index on its own
// cache line, each side caches the other side's index and re-reads it only
// when the ring looks full (producer) or empty (consumer), and ordering is
// carried by acquire/release on the index atomics themselves so that
// ThreadSanitizer can verify it.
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

template <typename T>
class SpscRing {
  // pop(), try_pop() and the destructor are noexcept and destroy elements.
  static_assert(std::is_nothrow_destructible_v<T>, "SpscRing<T>: T must be nothrow-destructible");

 public:
  // Throws std::invalid_argument for 0 and std::length_error when the slots
  // could not be counted in a size_t (the allocation would wrap).
  explicit SpscRing(std::size_t capacity) : slots_count_(slots_for(capacity)) {
    // One slot stays empty to tell full from empty; padding keeps the first
    // and last slot off the cache lines of neighbouring heap objects.
    slots_ = std::allocator<T>().allocate(slots_count_ + 2 * kPadding);
  }

  ~SpscRing() {
    while (front() != nullptr) pop();
    std::allocator<T>().deallocate(slots_, slots_count_ + 2 * kPadding);
  }

  SpscRing(const SpscRing&) = delete;
  SpscRing& operator=(const SpscRing&) = delete;

  template <typename... Args>
  [[nodiscard]] bool try_emplace(Args&&... args) noexcept(std::is_nothrow_constructible_v<T, Args&&...>) {
    const std::size_t write = write_idx_.load(std::memory_order_relaxed);
    const std::size_t next = write + 1 == slots_count_ ? 0 : write + 1;
    if (next == read_idx_cache_) {
      read_idx_cache_ = read_idx_.load(std::memory_order_acquire);
      if (next == read_idx_cache_) return false;
    }
    new (&slots_[write + kPadding]) T(std::forward<Args>(args)...);
    write_idx_.store(next, std::memory_order_release);
    return true;
  }

  [[nodiscard]] bool try_push(const T& v) noexcept(std::is_nothrow_copy_constructible_v<T>) { return try_emplace(v); }
  [[nodiscard]] bool try_push(T&& v) noexcept(std::is_nothrow_move_constructible_v<T>) {
    return try_emplace(std::move(v));
  }

  // Consumer: the oldest element, or nullptr when empty.
  [[nodiscard]] T* front() noexcept {
    const std::size_t read = read_idx_.load(std::memory_order_relaxed);
    if (read == write_idx_cache_) {
      write_idx_cache_ = write_idx_.load(std::memory_order_acquire);
      if (read == write_idx_cache_) return nullptr;
    }
    return &slots_[read + kPadding];
  }

  // Consumer: drops the element front() returned; front() must be non-null.
  void pop() noexcept {
    const std::size_t read = read_idx_.load(std::memory_order_relaxed);
    // Checked against the consumer's cached copy first: re-reading the
    // producer's index on every pop would pull its cache line across.
    if (read == write_idx_cache_) write_idx_cache_ = write_idx_.load(std::memory_order_acquire);
    assert(read != write_idx_cache_ && "pop() on an empty SpscRing");
    slots_[read + kPadding].~T();
    const std::size_t next = read + 1 == slots_count_ ? 0 : read + 1;
    read_idx_.store(next, std::memory_order_release);
  }

  [[nodiscard]] bool try_pop(T& out) noexcept(std::is_nothrow_move_assignable_v<T>) {
    const std::size_t read = read_idx_.load(std::memory_order_relaxed);
    if (read == write_idx_cache_) {
      write_idx_cache_ = write_idx_.load(std::memory_order_acquire);
      if (read == write_idx_cache_) return false;
    }
    T& slot = slots_[read + kPadding];
    out = std::move(slot);
    slot.~T();
    read_idx_.store(read + 1 == slots_count_ ? 0 : read + 1, std::memory_order_release);
    return true;
  }

  // Approximate when called concurrently; exact from either side when the
  // other is quiescent.
  std::size_t size() const noexcept {
    const std::ptrdiff_t diff = static_cast<std::ptrdiff_t>(write_idx_.load(std::memory_order_acquire)) -
                                static_cast<std::ptrdiff_t>(read_idx_.load(std::memory_order_acquire));
    return static_cast<std::size_t>(diff < 0 ? diff + static_cast<std::ptrdiff_t>(slots_count_) : diff);
  }
  bool empty() const noexcept { return size() == 0; }
  std::size_t capacity() const noexcept { return slots_count_ - 1; }

 private:
  static constexpr std::size_t kPadding = (kCacheLine - 1) / sizeof(T) + 1;

  static std::size_t slots_for(std::size_t capacity) {
    if (capacity < 1) throw std::invalid_argument("SpscRing capacity must be at least 1");
    // capacity + 1 slots and the padding at both ends, of sizeof(T) bytes each.
    constexpr std::size_t kMaxCapacity = std::numeric_limits<std::size_t>::max() / sizeof(T) - 2 * kPadding - 1;
    if (capacity > kMaxCapacity) {
      throw std::length_error("SpscRing capacity " + std::to_string(capacity) + " exceeds the largest possible, " +
                              std::to_string(kMaxCapacity));
    }
    return capacity + 1;
  }

  const std::size_t slots_count_;
  T* slots_ = nullptr;

  alignas(kCacheLine) std::atomic<std::size_t> write_idx_{0};
  alignas(kCacheLine) std::size_t read_idx_cache_ = 0;
  alignas(kCacheLine) std::atomic<std::size_t> read_idx_{0};
  alignas(kCacheLine) std::size_t write_idx_cache_ = 0;
  char tail_padding_[kCacheLine - sizeof(std::size_t)] = {};
};

}  // namespace rt
