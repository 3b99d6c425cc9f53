// LatestValue (triple buffer): freshness, skipped counts, and no torn reads
// across two threads.
#include <doctest/doctest.h>

#include <atomic>
#include <cstdint>
#include <set>
#include <thread>

#include "backoff.hpp"
#include "rt/latest_value.hpp"

namespace {
struct Pair {
  uint64_t a = 0;
  uint64_t b = 0;  // always == a * 3 when written whole
};
}  // namespace

TEST_CASE("nothing published: seq 0 and not fresh") {
  rt::LatestValue<int> lv;
  auto r = lv.read();
  CHECK(r.item->seq == 0);
  CHECK_FALSE(r.fresh);
}

TEST_CASE("reader sees the newest value once, then stale; skipped counts overwritten values") {
  rt::LatestValue<int> lv;
  lv.publish(10, 1);
  auto r1 = lv.read();
  CHECK(r1.fresh);
  CHECK(r1.item->value == 10);
  CHECK(r1.item->seq == 1);
  CHECK(r1.skipped == 0);
  auto r2 = lv.read();
  CHECK_FALSE(r2.fresh);
  CHECK(r2.item->value == 10);
  lv.publish(11, 2);
  lv.publish(12, 3);
  lv.publish(13, 4);
  auto r3 = lv.read();
  CHECK(r3.fresh);
  CHECK(r3.item->value == 13);
  CHECK(r3.item->stamp_ns == 4);
  CHECK(r3.skipped == 2);
}

TEST_CASE("two threads: values are never torn and sequence numbers only grow") {
  rt::LatestValue<Pair> lv;
  constexpr uint64_t kWrites = 300000;
  std::atomic<bool> done{false};
  std::thread writer([&] {
    for (uint64_t i = 1; i <= kWrites; ++i) lv.publish(Pair{i, i * 3}, static_cast<int64_t>(i));
    done.store(true);
  });
  uint64_t last_seq = 0;
  uint64_t seen = 0;
  uint64_t skipped = 0;
  bool ok = true;
  testutil::Backoff stale;
  for (;;) {
    const bool finished = done.load();
    auto r = lv.read();
    if (r.fresh) {
      ok = ok && r.item->value.b == r.item->value.a * 3 && r.item->seq > last_seq &&
           r.item->value.a == r.item->seq;
      last_seq = r.item->seq;
      ++seen;
      skipped += r.skipped;
      stale.reset();
    } else if (finished) {
      break;
    } else {
      stale.pause();
    }
  }
  writer.join();
  CHECK(ok);
  CHECK(last_seq == kWrites);
  CHECK(seen + skipped == kWrites);
}

TEST_CASE("the three slots are on cache lines of their own, so writer and reader never share one") {
  rt::LatestValue<int> lv;
  std::set<std::uintptr_t> slots;
  slots.insert(reinterpret_cast<std::uintptr_t>(lv.read().item));
  for (int i = 1; i <= 4; ++i) {
    lv.publish(i, i);
    slots.insert(reinterpret_cast<std::uintptr_t>(lv.read().item));
  }
  REQUIRE(slots.size() == 3);
  std::uintptr_t prev = 0;
  for (std::uintptr_t a : slots) {
    CHECK(a % rt::kCacheLine == 0);
    if (prev != 0) CHECK(a - prev >= rt::kCacheLine);
    prev = a;
  }
}
