// Heartbeat and Supervisor. The supervisor speaks to a real datagram
// NOTIFY_SOCKET created by the test (READY, WATCHDOG only while every
// heartbeat advances, STATUS, STOPPING; silent without NOTIFY_SOCKET); time
// comes from a fake clock, so the judgement after the supervisor's own
// stall and the reported silences are checked exactly.
#include <doctest/doctest.h>

#include <atomic>
#include <cstdlib>
#include <string>
#include <thread>
#include <vector>

#include "fake_clock.hpp"
#include "notify_listener.hpp"
#include "rt/heartbeat.hpp"

namespace {

// The listener plus the environment a notifier reads: a 200 ms watchdog,
// so the supervisor ticks every 100 ms.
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

constexpr int64_t kTick = 100 * rt::kNsPerMs;  // half of WATCHDOG_USEC

// Two threads and their supervisor on one fake clock.
struct Rig {
  NotifySocket sock;
  testutil::FakeClock clock;
  rt::Notifier notifier;
  rt::Heartbeat tracking{"tracking", clock};
  rt::Heartbeat servo{"servo", clock};
  rt::Supervisor sup{notifier, {&tracking, &servo}, [] { return std::string("loops ok"); }, {}, clock};

  void both_beat() {
    tracking.beat();
    servo.beat();
  }
  // One supervision period in which both threads beat every 10 ms.
  void run_period() {
    for (int i = 0; i < 10; ++i) {
      clock.advance(kTick / 10);
      both_beat();
    }
  }
};

}  // namespace

TEST_CASE("a heartbeat returns the gap since its previous beat and keeps the longest") {
  testutil::FakeClock clock;
  rt::Heartbeat hb("servo", clock);
  CHECK(hb.count() == 0);
  CHECK(hb.beat() == 0);
  clock.advance(50 * rt::kNsPerMs);
  CHECK(hb.beat() == 50 * rt::kNsPerMs);
  clock.advance(3 * rt::kNsPerSec);
  CHECK(hb.beat() == 3 * rt::kNsPerSec);
  clock.advance(50 * rt::kNsPerMs);
  CHECK(hb.beat() == 50 * rt::kNsPerMs);
  CHECK(hb.count() == 4);
  CHECK(hb.last_beat_ns() == clock.peek());
  CHECK(hb.longest_gap_ns() == 3 * rt::kNsPerSec);
}

TEST_CASE("WATCHDOG=1 is sent only while every heartbeat advances") {
  Rig rig;
  REQUIRE(rig.notifier.enabled());
  CHECK(rig.notifier.watchdog_usec() == 200000);
  CHECK(rig.sup.tick_period_ns() == kTick);

  rig.notifier.ready();
  rig.run_period();
  CHECK(rig.sup.tick().empty());
  CHECK(rig.sup.last_report().judged);
  auto msgs = rig.sock.drain();
  CHECK(count(msgs, "READY=1") == 1);
  CHECK(count(msgs, "WATCHDOG=1") == 1);
  CHECK(count(msgs, "STATUS=loops ok") == 1);

  // The servo thread stalls: the tracking heartbeat still moves, but the
  // supervisor must withhold the ping.
  for (int i = 0; i < 10; ++i) {
    rig.clock.advance(kTick / 10);
    rig.tracking.beat();
  }
  auto stalled = rig.sup.tick();
  REQUIRE(stalled.size() == 1);
  CHECK(stalled[0] == "servo");
  msgs = rig.sock.drain();
  CHECK(count(msgs, "WATCHDOG=1") == 0);
  CHECK(count(msgs, "STATUS=loops ok | stalled: servo") == 1);
  CHECK(rig.sup.withheld() == 1);
  const rt::TickReport& r = rig.sup.last_report();
  REQUIRE(r.silences.size() == 2);
  CHECK(r.silences[1].name == "servo");
  CHECK(r.silences[1].silent_ns == kTick);
  CHECK(r.silences[0].silent_ns == 0);

  rig.run_period();
  CHECK(rig.sup.tick().empty());
  rig.notifier.stopping();
  msgs = rig.sock.drain();
  CHECK(count(msgs, "WATCHDOG=1") == 1);
  CHECK(count(msgs, "STOPPING=1") == 1);
  CHECK(rig.sup.pings() == 2);
}

TEST_CASE("after the whole process was frozen, the late tick re-baselines instead of reporting every thread stalled") {
  Rig rig;
  rig.run_period();
  REQUIRE(rig.sup.tick().empty());
  rig.sock.drain();
  // SIGSTOP for 3 s: nothing runs. On SIGCONT the supervisor, whose
  // deadline passed long ago, ticks before either thread's next cycle.
  rig.clock.advance(3 * rt::kNsPerSec);
  CHECK(rig.sup.tick().empty());
  const rt::TickReport& r = rig.sup.last_report();
  CHECK(r.late);
  CHECK_FALSE(r.judged);
  CHECK(r.gap_ns == 3 * rt::kNsPerSec);
  // ...but the freeze is not hidden: both threads were silent for 3 s.
  REQUIRE(r.silences.size() == 2);
  for (const auto& s : r.silences) CHECK(s.silent_ns == 3 * rt::kNsPerSec);
  CHECK(rig.sup.withheld() == 0);
  CHECK(count(rig.sock.drain(), "STATUS=loops ok") == 1);

  // The threads resume: the next tick judges them alive, and reports the
  // freeze once more with its full length, now that it has ended.
  rig.run_period();
  CHECK(rig.sup.tick().empty());
  CHECK(rig.sup.last_report().judged);
  CHECK(rig.sup.last_report().longest_silence()->silent_ns == 3 * rt::kNsPerSec + kTick / 10);
  rig.run_period();
  CHECK(rig.sup.tick().empty());
  CHECK(rig.sup.last_report().longest_silence()->silent_ns == 0);
}

TEST_CASE("a thread that really stopped is still reported one period after the supervisor's own stall") {
  Rig rig;
  rig.run_period();
  REQUIRE(rig.sup.tick().empty());
  rig.clock.advance(3 * rt::kNsPerSec);
  CHECK(rig.sup.tick().empty());  // late: re-baselined
  for (int i = 0; i < 10; ++i) {
    rig.clock.advance(kTick / 10);
    rig.tracking.beat();  // the servo thread never came back
  }
  const auto stalled = rig.sup.tick();
  REQUIRE(stalled.size() == 1);
  CHECK(stalled[0] == "servo");
  CHECK(rig.sup.last_report().silences[1].silent_ns == 3 * rt::kNsPerSec + kTick);
}

TEST_CASE("only the first of a run of late ticks re-baselines: a supervisor that is always late cannot hide a stall") {
  Rig rig;
  rig.run_period();
  REQUIRE(rig.sup.tick().empty());
  rig.clock.advance(2 * kTick);
  rig.tracking.beat();
  CHECK(rig.sup.tick().empty());
  CHECK(rig.sup.last_report().late);
  rig.clock.advance(2 * kTick);
  rig.tracking.beat();
  const auto stalled = rig.sup.tick();
  CHECK(rig.sup.last_report().late);
  CHECK(rig.sup.last_report().judged);
  REQUIRE(stalled.size() == 1);
  CHECK(stalled[0] == "servo");
}

TEST_CASE("a burst of early catch-up ticks neither judges nor pings; the window keeps growing until it can judge") {
  Rig rig;
  rig.run_period();
  REQUIRE(rig.sup.tick().empty());
  rig.sock.drain();
  for (int i = 0; i < 3; ++i) {
    rig.clock.advance(kTick / 100);
    CHECK(rig.sup.tick().empty());
    CHECK_FALSE(rig.sup.last_report().judged);
  }
  CHECK(rig.sup.pings() == 1);
  CHECK(count(rig.sock.drain(), "WATCHDOG=1") == 0);
  rig.clock.advance(kTick / 2);
  rig.servo.beat();  // the tracking thread has not beaten since the last judged tick
  const auto stalled = rig.sup.tick();
  CHECK(rig.sup.last_report().judged);
  REQUIRE(stalled.size() == 1);
  CHECK(stalled[0] == "tracking");
}

TEST_CASE("a stall that began and ended between two ticks is still reported, once, with its length") {
  NotifySocket sock;
  setenv("WATCHDOG_USEC", "10000000", 1);  // a 10 s watchdog ticks every 5 s: longer than a 2 s motion timeout
  testutil::FakeClock clock;
  rt::Notifier notifier;
  rt::Heartbeat camera("camera", clock);
  rt::Heartbeat servo("servo", clock);
  rt::Supervisor sup(notifier, {&camera, &servo}, nullptr, {}, clock);
  REQUIRE(sup.tick_period_ns() == 5 * rt::kNsPerSec);
  auto beat_every_10ms = [&](int64_t for_ns, bool servo_too) {
    for (int64_t t = 0; t < for_ns; t += 10 * rt::kNsPerMs) {
      clock.advance(10 * rt::kNsPerMs);
      camera.beat();
      if (servo_too) servo.beat();
    }
  };
  beat_every_10ms(rt::kNsPerSec, true);
  beat_every_10ms(3 * rt::kNsPerSec, false);  // the servo thread stalls for 3 s...
  beat_every_10ms(rt::kNsPerSec, true);       // ...and recovers before the tick
  CHECK(sup.tick().empty());
  const rt::TickReport& r = sup.last_report();
  CHECK(r.judged);
  REQUIRE(r.silences.size() == 2);
  CHECK(r.silences[0].silent_ns == 10 * rt::kNsPerMs);  // the camera's ordinary cycle
  CHECK(r.silences[1].silent_ns == 3 * rt::kNsPerSec + 10 * rt::kNsPerMs);
  CHECK(r.longest_silence() == &r.silences[1]);
  beat_every_10ms(5 * rt::kNsPerSec, true);
  CHECK(sup.tick().empty());
  CHECK(sup.last_report().silences[1].silent_ns == 0);
}

TEST_CASE("a thread that never beat is not started rather than silent, and is reported stalled") {
  NotifySocket sock;
  testutil::FakeClock clock;
  rt::Notifier notifier;
  rt::Heartbeat camera("camera", clock);
  rt::Supervisor sup(notifier, {&camera}, nullptr, {}, clock);
  clock.advance(kTick);
  const auto stalled = sup.tick();
  REQUIRE(stalled.size() == 1);
  CHECK_FALSE(sup.last_report().silences[0].started);
  CHECK(sup.last_report().silences[0].silent_ns == 0);
}

TEST_CASE("beats from another thread are seen with their stamps (real clock)") {
  rt::Heartbeat hb("worker");
  std::atomic<bool> stop{false};
  std::thread worker([&] {
    while (!stop.load()) {
      hb.beat();
      std::this_thread::sleep_for(std::chrono::microseconds(200));
    }
  });
  uint64_t last_count = 0;
  int64_t last_stamp = 0;
  bool monotonic = true;
  while (last_count < 50) {
    const uint64_t c = hb.count();
    const int64_t stamp = hb.last_beat_ns();
    if (c > 0) monotonic = monotonic && c >= last_count && stamp >= last_stamp && stamp <= rt::now_ns();
    last_count = c;
    last_stamp = stamp;
    std::this_thread::sleep_for(std::chrono::microseconds(100));
  }
  stop = true;
  worker.join();
  CHECK(monotonic);
  CHECK(hb.longest_gap_ns() > 0);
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
  rt::Supervisor sup(notifier, {&hb}, nullptr, {500 * rt::kNsPerMs});
  CHECK(sup.tick_period_ns() == 500 * rt::kNsPerMs);
}
