// FramePool: zero-copy hand-over by index, exhaustion, and every frame
// arriving once across two threads.
#include <doctest/doctest.h>

#include <sys/wait.h>
#include <unistd.h>

#include <csignal>
#include <cstring>
#include <set>
#include <stdexcept>
#include <thread>

#include "backoff.hpp"
#include "rt/frame_pool.hpp"

TEST_CASE("acquire exhausts the pool, release makes a slot available again") {
  rt::FramePool pool(3, 64);
  std::set<rt::FramePool::Handle> got;
  for (int i = 0; i < 3; ++i) {
    auto h = pool.acquire();
    REQUIRE(h.has_value());
    got.insert(*h);
  }
  CHECK(got.size() == 3);
  CHECK_FALSE(pool.acquire().has_value());
  for (auto h : got) REQUIRE(pool.submit(h));
  auto r = pool.receive();
  REQUIRE(r.has_value());
  pool.release(*r);
  CHECK(pool.acquire().has_value());
}

TEST_CASE("a pool whose size would wrap, or whose slots a handle cannot number, is refused") {
  CHECK_THROWS_AS(rt::FramePool(0, 64), std::invalid_argument);
  CHECK_THROWS_AS(rt::FramePool(std::size_t{1} << 33, 1), std::length_error);  // handles are 32-bit
  // 2^31 slots of 2^33 bytes is 2^64 bytes: the product wraps to 0.
  CHECK_THROWS_WITH_AS(rt::FramePool(std::size_t{1} << 31, std::size_t{1} << 33),
                       doctest::Contains("exceed the address space"), std::length_error);
}

TEST_CASE("slot memory is distinct and stable") {
  rt::FramePool pool(4, 100);
  for (rt::FramePool::Handle i = 0; i < 4; ++i) {
    CHECK(pool.slot(i).capacity_bytes == 100);
    if (i > 0) CHECK(pool.slot(i).data == pool.slot(i - 1).data + 100);
  }
}

TEST_CASE("two threads: each frame's pixels and metadata arrive intact, once, in order") {
  rt::FramePool pool(4, 256);
  constexpr uint64_t kFrames = 5000;  // each round trip of 4 slots can cost a wake-up under load
  std::thread camera([&] {
    testutil::Backoff exhausted;
    for (uint64_t seq = 1; seq <= kFrames;) {
      auto h = pool.acquire();
      if (!h) {
        exhausted.pause();
        continue;
      }
      exhausted.reset();
      auto& s = pool.slot(*h);
      std::memset(s.data, static_cast<int>(seq & 0xff), s.capacity_bytes);
      s.meta.seq = seq;
      REQUIRE(pool.submit(*h));
      ++seq;
    }
  });
  uint64_t expected = 1;
  bool ok = true;
  testutil::Backoff empty;
  while (expected <= kFrames) {
    auto h = pool.receive();
    if (!h) {
      empty.pause();
      continue;
    }
    empty.reset();
    auto& s = pool.slot(*h);
    ok = ok && s.meta.seq == expected && s.data[0] == static_cast<uint8_t>(expected & 0xff) &&
         s.data[255] == static_cast<uint8_t>(expected & 0xff);
    pool.release(*h);
    ++expected;
  }
  camera.join();
  CHECK(ok);
}

TEST_CASE("releasing a slot twice aborts (ownership check)") {
#ifdef NDEBUG
  MESSAGE("ownership checks are compiled out with NDEBUG");
#else
  // Run in a child so the abort is observed, not suffered.
  const pid_t pid = fork();
  REQUIRE(pid >= 0);
  if (pid == 0) {
    std::signal(SIGABRT, SIG_DFL);  // doctest's crash handler would swallow it
    rt::FramePool pool(2, 8);
    auto h = pool.acquire();
    (void)pool.submit(*h);
    auto r = pool.receive();
    pool.release(*r);
    pool.release(*r);
    _exit(0);
  }
  int status = 0;
  waitpid(pid, &status, 0);
  CHECK(WIFSIGNALED(status));
  CHECK(WTERMSIG(status) == SIGABRT);
#endif
}
