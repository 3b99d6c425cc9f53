// Supervisor against a real datagram NOTIFY_SOCKET created by the test:
// READY, WATCHDOG only while every heartbeat advances, STATUS, STOPPING;
// silent without NOTIFY_SOCKET.
#include <doctest/doctest.h>

#include <cstdlib>
#include <string>
#include <vector>

#include "notify_listener.hpp"
#include "rt/heartbeat.hpp"

namespace {

// The listener plus the environment a notifier reads.
class NotifySocket {
 public:
  NotifySocket() {
    setenv("NOTIFY_SOCKET", listener_.path().c_str(), 1);
    setenv("WATCHDOG_USEC", "200000", 1);
    unsetenv("WATCHDOG_PID");
  }
  ~NotifySocket() {
    unsetenv("NOTIFY_SOCKET");
    unsetenv("WATCHDOG_USEC");
  }
  std::vector<std::string> drain() { return listener_.drain(20); }

 private:
  testutil::NotifyListener listener_{"rt"};
};

int count(const std::vector<std::string>& msgs, const std::string& m) {
  int n = 0;
  for (const auto& s : msgs) n += s == m;
  return n;
}

}  // namespace

TEST_CASE("WATCHDOG=1 is sent only while every heartbeat advances") {
  NotifySocket sock;
  rt::Notifier notifier;
  REQUIRE(notifier.enabled());
  CHECK(notifier.watchdog_usec() == 200000);
  rt::Heartbeat tracking("tracking");
  rt::Heartbeat servo("servo");
  rt::Supervisor sup(notifier, {&tracking, &servo}, [] { return std::string("loops ok"); });
  CHECK(sup.tick_period_ns() == 100000000);

  notifier.ready();
  tracking.beat();
  servo.beat();
  CHECK(sup.tick().empty());
  auto msgs = sock.drain();
  CHECK(count(msgs, "READY=1") == 1);
  CHECK(count(msgs, "WATCHDOG=1") == 1);
  CHECK(count(msgs, "STATUS=loops ok") == 1);

  // The servo thread stalls: the tracking heartbeat still moves, but the
  // supervisor must withhold the ping.
  tracking.beat();
  auto stalled = sup.tick();
  REQUIRE(stalled.size() == 1);
  CHECK(stalled[0] == "servo");
  msgs = sock.drain();
  CHECK(count(msgs, "WATCHDOG=1") == 0);
  CHECK(count(msgs, "STATUS=loops ok | stalled: servo") == 1);
  CHECK(sup.withheld() == 1);

  tracking.beat();
  servo.beat();
  CHECK(sup.tick().empty());
  notifier.stopping();
  msgs = sock.drain();
  CHECK(count(msgs, "WATCHDOG=1") == 1);
  CHECK(count(msgs, "STOPPING=1") == 1);
  CHECK(sup.pings() == 2);
}

TEST_CASE("without NOTIFY_SOCKET the notifier is silent") {
  unsetenv("NOTIFY_SOCKET");
  rt::Notifier notifier;
  CHECK_FALSE(notifier.enabled());
  CHECK(notifier.watchdog_usec() == 0);
  notifier.ready();
  notifier.watchdog();
  CHECK(notifier.sent() == 0);
  rt::Heartbeat hb("x");
  rt::Supervisor sup(notifier, {&hb}, nullptr);
  CHECK(sup.tick_period_ns(500) == 500000000);
}
