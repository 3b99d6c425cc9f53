// FramePool: see rt/frame_pool.hpp.
#include "rt/frame_pool.hpp"

#include <cstdio>
#include <cstdlib>
#include <limits>
#include <stdexcept>
#include <string>

namespace rt {

namespace {

// The pool's total size, refusing what a size_t or a Handle cannot count.
std::size_t storage_bytes(std::size_t slots, std::size_t bytes_per_slot) {
  if (slots < 1) throw std::invalid_argument("FramePool needs at least one slot");
  if (slots > std::numeric_limits<FramePool::Handle>::max()) {
    throw std::length_error("FramePool: " + std::to_string(slots) + " slots cannot be numbered by a handle");
  }
  if (bytes_per_slot != 0 && slots > std::numeric_limits<std::size_t>::max() / bytes_per_slot) {
    throw std::length_error("FramePool: " + std::to_string(slots) + " slots of " + std::to_string(bytes_per_slot) +
                            " bytes exceed the address space");
  }
  return slots * bytes_per_slot;
}

}  // namespace

FramePool::FramePool(std::size_t slots, std::size_t bytes_per_slot)
    : slots_count_(slots),
      bytes_per_slot_(bytes_per_slot),
      storage_(new uint8_t[storage_bytes(slots, bytes_per_slot)]()),
      slot_(new FrameSlot[slots]),
      owner_(new std::atomic<uint8_t>[slots]),
      free_(slots),
      filled_(slots) {
  for (std::size_t i = 0; i < slots; ++i) {
    slot_[i].data = storage_.get() + i * bytes_per_slot;
    slot_[i].capacity_bytes = bytes_per_slot;
    owner_[i].store(kFree, std::memory_order_relaxed);
    const bool pushed = free_.try_push(static_cast<Handle>(i));
    assert(pushed);
    (void)pushed;
  }
}

void FramePool::hand_over(Handle h, Owner from, Owner to) noexcept {
#ifndef NDEBUG
  uint8_t expected = from;
  if (h >= slots_count_ || !owner_[h].compare_exchange_strong(expected, to, std::memory_order_relaxed)) {
    std::fprintf(stderr, "FramePool: slot %u handed over from owner %d but is owned by %d\n", h, from,
                 h < slots_count_ ? owner_[h].load() : -1);
    std::abort();
  }
#else
  (void)h;
  (void)from;
  (void)to;
#endif
}

std::optional<FramePool::Handle> FramePool::acquire() noexcept {
  Handle h = 0;
  if (!free_.try_pop(h)) return std::nullopt;
  hand_over(h, kFree, kProducer);
  return h;
}

bool FramePool::submit(Handle h) noexcept {
  hand_over(h, kProducer, kInFlight);
  return filled_.try_push(h);
}

std::optional<FramePool::Handle> FramePool::receive() noexcept {
  Handle h = 0;
  if (!filled_.try_pop(h)) return std::nullopt;
  hand_over(h, kInFlight, kConsumer);
  return h;
}

void FramePool::release(Handle h) noexcept {
  hand_over(h, kConsumer, kFree);
  const bool pushed = free_.try_push(h);
  assert(pushed && "FramePool free ring cannot overflow: it holds every slot");
  (void)pushed;
}

}  // namespace rt
