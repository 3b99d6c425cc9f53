// SpscRing: ordering and exactly-once delivery across two threads, element
// lifetimes, and the full/empty edges.
#include <doctest/doctest.h>

#include <algorithm>
#include <cstdint>
#include <stdexcept>
#include <thread>
#include <vector>

#include "backoff.hpp"
#include "rt/spsc_ring.hpp"

namespace {

// Counts live instances so the test can prove each element is constructed
// and destroyed exactly once.
struct Tracked {
  static inline int live = 0;
  static inline int constructed = 0;
  int v = 0;
  explicit Tracked(int x) : v(x) { ++live; ++constructed; }
  Tracked(const Tracked& o) : v(o.v) { ++live; ++constructed; }
  Tracked(Tracked&& o) noexcept : v(o.v) { ++live; ++constructed; }
  Tracked& operator=(const Tracked&) = default;
  Tracked& operator=(Tracked&&) = default;
  ~Tracked() { --live; }
};

}  // namespace

TEST_CASE("empty ring: front is null, try_pop fails") {
  rt::SpscRing<int> r(4);
  CHECK(r.front() == nullptr);
  int x = 0;
  CHECK_FALSE(r.try_pop(x));
  CHECK(r.empty());
  CHECK(r.capacity() == 4);
}

TEST_CASE("full ring refuses the push past capacity, then accepts after a pop") {
  for (std::size_t cap : {1u, 2u, 3u, 7u, 64u}) {
    rt::SpscRing<int> r(cap);
    for (std::size_t i = 0; i < cap; ++i) REQUIRE(r.try_push(static_cast<int>(i)));
    CHECK(r.size() == cap);
    CHECK_FALSE(r.try_push(-1));
    REQUIRE(r.front() != nullptr);
    CHECK(*r.front() == 0);
    r.pop();
    CHECK(r.try_push(99));
    CHECK_FALSE(r.try_push(100));
    for (std::size_t i = 1; i < cap; ++i) {
      int x = -1;
      REQUIRE(r.try_pop(x));
      CHECK(x == static_cast<int>(i));
    }
    int last = 0;
    REQUIRE(r.try_pop(last));
    CHECK(last == 99);
    CHECK(r.empty());
  }
}

TEST_CASE("capacity zero is rejected") { CHECK_THROWS_AS(rt::SpscRing<int>(0), std::invalid_argument); }

TEST_CASE("a capacity whose slot count would wrap around size_t is refused, not allocated short") {
  constexpr std::size_t kMax = SIZE_MAX;
  CHECK_THROWS_AS(rt::SpscRing<int>{kMax}, std::length_error);      // rounding up to a cache line wraps
  CHECK_THROWS_AS(rt::SpscRing<int>{kMax - 1}, std::length_error);
  CHECK_THROWS_AS(rt::SpscRing<int>{kMax / sizeof(int)}, std::length_error);  // bytes wrap
  CHECK_THROWS_WITH_AS(rt::SpscRing<double>{kMax / 2}, doctest::Contains("exceeds the largest possible"),
                       std::length_error);
}

TEST_CASE("the consumer's operations cannot throw") {
  rt::SpscRing<Tracked> r(2);
  static_assert(noexcept(r.pop()));
  static_assert(noexcept(r.front()));
  Tracked out(0);
  static_assert(noexcept(r.try_pop(out)));
  CHECK(r.empty());
}

TEST_CASE("each element is constructed and destroyed exactly once, including those left in the ring") {
  Tracked::live = 0;
  Tracked::constructed = 0;
  {
    rt::SpscRing<Tracked> r(8);
    for (int round = 0; round < 7; ++round) {
      REQUIRE(r.try_emplace(round));
      REQUIRE(r.try_emplace(round + 100));
      r.pop();
    }
    CHECK(Tracked::live == static_cast<int>(r.size()));
  }
  CHECK(Tracked::live == 0);
  CHECK(Tracked::constructed == 14);
}

TEST_CASE("two threads: every item delivered exactly once and in order, for many capacities") {
  for (std::size_t cap : {1u, 2u, 3u, 5u, 16u, 127u, 1024u}) {
    // About five hundred rounds of full and empty per capacity: on a loaded
    // machine each round can cost a wake-up of a millisecond or more.
    const int kItems = static_cast<int>(std::min<std::size_t>(500 * cap, 50000));
    rt::SpscRing<int> r(cap);
    std::thread producer([&] {
      testutil::Backoff full;
      for (int i = 0; i < kItems; ++i) {
        while (!r.try_push(i)) full.pause();
        full.reset();
      }
    });
    int expected = 0;
    bool in_order = true;
    testutil::Backoff empty;
    while (expected < kItems) {
      if (int* f = r.front()) {
        in_order = in_order && *f == expected;
        r.pop();
        ++expected;
        empty.reset();
      } else {
        empty.pause();
      }
    }
    producer.join();
    CHECK(in_order);
    CHECK(r.empty());
  }
}

TEST_CASE("the block counter: each side counts the calls that found the ring full or empty, and only those") {
  rt::SpscRing<int, rt::RingBlockCounter> r(4);
  for (int i = 0; i < 4; ++i) REQUIRE(r.try_push(i));
  CHECK(r.producer_probe().blocked_calls == 0);
  CHECK_FALSE(r.try_push(4));
  CHECK_FALSE(r.try_emplace(4));
  CHECK(r.producer_probe().blocked_calls == 2);

  int x = -1;
  for (int i = 0; i < 4; ++i) REQUIRE(r.try_pop(x));
  CHECK(x == 3);
  CHECK(r.consumer_probe().blocked_calls == 0);
  CHECK(r.front() == nullptr);
  CHECK_FALSE(r.try_pop(x));
  CHECK(r.consumer_probe().blocked_calls == 2);
  CHECK(r.producer_probe().blocked_calls == 2);
}

TEST_CASE("size() counts across the wrap of the slots") {
  rt::SpscRing<int> r(3);
  for (int round = 0; round < 10; ++round) {
    REQUIRE(r.try_push(round));
    REQUIRE(r.try_push(round));
    CHECK(r.size() == 2);
    int x = 0;
    REQUIRE(r.try_pop(x));
    REQUIRE(r.try_pop(x));
    CHECK(r.empty());
  }
}
