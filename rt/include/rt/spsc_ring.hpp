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
#include <memory>
#include <new>
#include <stdexcept>
#include <type_traits>
#include <utility>

namespace rt {

// 128, not 64: x86 prefetches cache lines in adjacent pairs, so two indices
// 64 bytes apart can still share traffic (crossbeam and folly pad to 128).
inline constexpr std::size_t kCacheLine = 128;

template <typename T>
class SpscRing {
 public:
  explicit SpscRing(std::size_t capacity) : slots_count_(capacity + 1) {
    if (capacity < 1) throw std::invalid_argument("SpscRing capacity must be at least 1");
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

  const std::size_t slots_count_;
  T* slots_ = nullptr;

  alignas(kCacheLine) std::atomic<std::size_t> write_idx_{0};
  alignas(kCacheLine) std::size_t read_idx_cache_ = 0;
  alignas(kCacheLine) std::atomic<std::size_t> read_idx_{0};
  alignas(kCacheLine) std::size_t write_idx_cache_ = 0;
  char tail_padding_[kCacheLine - sizeof(std::size_t)] = {};
};

}  // namespace rt
