// navd's real-time threads do not allocate once warm: the tracking loop and
// the servo thread are counted (by thread name) while the robot drives under
// teleop, dry and against nomad-sim over a real pty. A malloc replacement in
// this test binary counts every allocation, operator new, OpenCV's and C's.
#include <doctest/doctest.h>

#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <csignal>
#include <thread>

#include "alloc_counter.hpp"
#include "daemon_config.hpp"
#include "pipeline/daemon.hpp"
#include "test_paths.hpp"

namespace {

using namespace std::chrono_literals;

// Allocations the compiler may not elide (it may drop a new/delete pair).
void* volatile g_sink = nullptr;
void allocate_some(int n) {
  for (int i = 0; i < n; ++i) {
    g_sink = std::malloc(32);
    std::free(g_sink);
  }
}


// Drives for `seconds`, renewing the teleop command as an operator would,
// and returns the allocations the two real-time threads made meanwhile.
uint64_t allocations_while_driving(pipeline::Daemon& d, double seconds) {
  for (int i = 0; i < 10; ++i) {  // warm up: every path once (drive, deadman, holds)
    REQUIRE(d.drive(0.2, 0.1, 0.1).empty());
    std::this_thread::sleep_for(100ms);
  }
  testutil::CountAllocations count({"navd-servo", "navd-tracking"});
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  while (std::chrono::steady_clock::now() < end) {
    CHECK(d.drive(0.2, 0.1, 0.1).empty());
    std::this_thread::sleep_for(100ms);
  }
  return count.count();
}

}  // namespace

TEST_CASE("the counter sees allocations of the threads it is asked about, and only theirs") {
  if (!testutil::alloc_counting_available()) return;
  testutil::CountAllocations count({"navd-test-alloc"});
  std::thread named([] {
    pthread_setname_np(pthread_self(), "navd-test-alloc");
    allocate_some(5);
  });
  named.join();
  std::thread other([] { allocate_some(5); });
  other.join();
  CHECK(count.count() == 5);
}

TEST_CASE("dry run: the tracking loop and the servo thread do not allocate while the robot drives") {
  if (!testutil::alloc_counting_available()) return;
  pipeline::Daemon d(testutil::small_daemon_config(), fio::make_synthetic_source({160, 120, 50.0}),
                     std::make_unique<pipeline::HoldStillNavigator>());
  REQUIRE(d.start().ok());
  const uint64_t n = allocations_while_driving(d, 2.0);
  CHECK(d.status().servo.moving);
  CHECK(d.status().tracking.frames_used > 50);
  CHECK(n == 0);
}

TEST_CASE("against nomad-sim over a pty: the servo thread's exchanges do not allocate") {
  if (!testutil::alloc_counting_available()) return;
  testutil::ChildProcess sim(testutil::bin("nomad-sim"), {"--baud", "38400"});
  const std::string line = sim.read_line(5000);
  REQUIRE(line.rfind("pty: ", 0) == 0);
  pipeline::NavdConfig c = testutil::small_daemon_config();
  c.robot.port = line.substr(5);
  c.robot.link.baud = 38400;
  c.robot.sonar_hold = false;
  c.robot.link.mask.sonar = 0;
  c.servo.rate_hz = 20;
  c.robot.link.reply_timeout_ms = 60;
  pipeline::Daemon d(c, fio::make_synthetic_source({160, 120, 50.0}), std::make_unique<pipeline::HoldStillNavigator>(),
                     std::make_unique<fio::NomadDriver>(c.robot.link));
  REQUIRE(d.start().ok());
  for (int i = 0; i < 100 && !d.status().servo.link_up; ++i) std::this_thread::sleep_for(50ms);
  REQUIRE(d.status().servo.link_up);
  const uint64_t n = allocations_while_driving(d, 2.0);
  const pipeline::DaemonStatus s = d.status();
  CHECK(s.servo.moving);
  CHECK(s.servo.exchanges > 30);
  CHECK(n == 0);
  d.stop();
  sim.signal(SIGTERM);
  sim.wait(3000);
}
