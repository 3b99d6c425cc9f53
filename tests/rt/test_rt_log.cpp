// LogChannel: formatting into fixed events, FIFO drain, and overflow counted
// without blocking.
#include <doctest/doctest.h>

#include <string>
#include <vector>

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
