// Preallocated image buffers handed between the camera thread (producer) and
// the tracking loop (consumer) by index, through two SPSC rings: filled slots
// go forward, released slots come back. Pixels are never copied between
// threads. Builds with assertions check ownership on every hand-over, so a
// slot used after release or released twice aborts loudly.
#pragma once

#include <atomic>
#include <cassert>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <optional>

#include "rt/spsc_ring.hpp"

namespace rt {

enum class PixelFormat : uint8_t { Gray8 = 0, Bgr8 = 1 };

inline int bytes_per_pixel(PixelFormat f) { return f == PixelFormat::Bgr8 ? 3 : 1; }

struct FrameMeta {
  uint64_t seq = 0;
  int64_t stamp_ns = 0;  // capture time, monotonic
  int width = 0;
  int height = 0;
  PixelFormat format = PixelFormat::Gray8;
};

struct FrameSlot {
  FrameMeta meta;
  uint8_t* data = nullptr;
  std::size_t capacity_bytes = 0;
};

class FramePool {
 public:
  using Handle = uint32_t;

  // Throws std::invalid_argument for no slots and std::length_error when
  // the slots cannot be numbered or their bytes counted.
  FramePool(std::size_t slots, std::size_t bytes_per_slot);
  FramePool(const FramePool&) = delete;
  FramePool& operator=(const FramePool&) = delete;

  // Producer side.
  std::optional<Handle> acquire() noexcept;  // empty when every slot is in use
  [[nodiscard]] bool submit(Handle h) noexcept;  // false only if the filled ring is full (cannot happen by construction)

  // Consumer side.
  std::optional<Handle> receive() noexcept;
  void release(Handle h) noexcept;

  FrameSlot& slot(Handle h) noexcept {
    assert(h < slots_count_);
    return slot_[h];
  }
  std::size_t size() const noexcept { return slots_count_; }
  std::size_t bytes_per_slot() const noexcept { return bytes_per_slot_; }

 private:
  enum Owner : uint8_t { kFree, kProducer, kInFlight, kConsumer };
  void hand_over(Handle h, Owner from, Owner to) noexcept;

  const std::size_t slots_count_;
  const std::size_t bytes_per_slot_;
  std::unique_ptr<uint8_t[]> storage_;
  std::unique_ptr<FrameSlot[]> slot_;
  std::unique_ptr<std::atomic<uint8_t>[]> owner_;
  SpscRing<Handle> free_;    // consumer -> producer
  SpscRing<Handle> filled_;  // producer -> consumer
};

}  // namespace rt
