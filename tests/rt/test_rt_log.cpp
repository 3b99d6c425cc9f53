// LogChannel: formatting into fixed events, FIFO drain, overflow counted
// without blocking, each event's own time handed to the sink; and the
// conversion of that monotonic stamp to wall-clock text.
#include <doctest/doctest.h>

#include <chrono>
#include <string>
#include <thread>
#include <vector>

#include "rt/clock.hpp"
#include "rt/rt_log.hpp"

TEST_CASE("events drain in order with their text and level") {
  rt::LogChannel ch("servo", 8);
  CHECK(ch.log(rt::LogLevel::Warn, "overrun %d of %s", 3, "servo"));
  CHECK(ch.log(rt::LogLevel::Info, "ok"));
  std::vector<std::string> got;
  const std::size_t n = ch.drain([&](const std::string& src, const rt::LogEvent& e) {
    got.push_back(src + ":" + std::to_string(static_cast<int>(e.level)) + ":" + e.text);
  });
  CHECK(n == 2);
  REQUIRE(got.size() == 2);
  CHECK(got[0] == "servo:2:overrun 3 of servo");
  CHECK(got[1] == "servo:1:ok");
}

TEST_CASE("a full ring drops and counts, never blocks; long text is truncated, not overflowed") {
  rt::LogChannel ch("tracking", 2);
  CHECK(ch.log(rt::LogLevel::Info, "a"));
  CHECK(ch.log(rt::LogLevel::Info, "b"));
  CHECK_FALSE(ch.log(rt::LogLevel::Info, "c"));
  CHECK_FALSE(ch.log(rt::LogLevel::Info, "d"));
  CHECK(ch.dropped() == 2);
  ch.drain([](const std::string&, const rt::LogEvent&) {});
  const std::string longtext(500, 'x');
  CHECK(ch.log(rt::LogLevel::Error, "%s", longtext.c_str()));
  std::size_t len = 0;
  ch.drain([&](const std::string&, const rt::LogEvent& e) { len = std::string(e.text).size(); });
  CHECK(len == sizeof(rt::LogEvent::text) - 1);
}

TEST_CASE("the sink gets the time each event was logged at, not the time it was drained") {
  rt::LogChannel ch("servo", 8);
  const int64_t t0 = rt::now_ns();
  CHECK(ch.log(rt::LogLevel::Info, "first"));
  const int64_t t1 = rt::now_ns();
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  const int64_t t2 = rt::now_ns();
  CHECK(ch.log(rt::LogLevel::Info, "second"));
  const int64_t t3 = rt::now_ns();
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  const int64_t drained_at = rt::now_ns();
  std::vector<int64_t> stamps;
  ch.drain([&](const std::string&, const rt::LogEvent& e) { stamps.push_back(e.stamp_ns); });
  REQUIRE(stamps.size() == 2);
  CHECK(stamps[0] >= t0);
  CHECK(stamps[0] <= t1);
  CHECK(stamps[1] >= t2);
  CHECK(stamps[1] <= t3);
  CHECK(stamps[1] < drained_at);
}

TEST_CASE("a monotonic stamp becomes the wall-clock time it was taken at") {
  using namespace std::chrono;
  const system_clock::time_point wall_now{seconds(946684800) + microseconds(345678)};  // 2000-01-01T00:00:00.345678Z
  const int64_t mono_now = 5000 * rt::kNsPerSec;
  CHECK(rt::to_wall_clock(mono_now, mono_now, wall_now) == wall_now);
  CHECK(rt::to_wall_clock(mono_now - 1500 * rt::kNsPerMs, mono_now, wall_now) == wall_now - milliseconds(1500));
  CHECK(rt::wall_clock_text(wall_now) == "2000-01-01T00:00:00.345678Z");
  CHECK(rt::wall_clock_text(rt::to_wall_clock(mono_now - 400 * rt::kNsPerMs, mono_now, wall_now)) ==
        "1999-12-31T23:59:59.945678Z");
  CHECK(rt::wall_clock_text(system_clock::time_point{microseconds(-1)}) == "1969-12-31T23:59:59.999999Z");
  // Against the real clocks: a stamp taken now reads as now (generous bound).
  const auto diff = rt::to_wall_clock(rt::now_ns()) - system_clock::now();
  CHECK(duration_cast<milliseconds>(diff).count() > -1000);
  CHECK(duration_cast<milliseconds>(diff).count() < 1000);
}
