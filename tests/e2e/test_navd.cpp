// navd as a process: systemd notify protocol against a real datagram socket
// (READY, WATCHDOG, STATUS, STOPPING), orderly stop on SIGTERM, and clear
// errors for bad command lines and configurations.
#include <doctest/doctest.h>

#include <sys/stat.h>
#include <unistd.h>

#include <csignal>
#include <fstream>
#include <string>
#include <vector>

#include "notify_listener.hpp"
#include "test_paths.hpp"

namespace {

// Runs navd to its end while reading its notifications, as systemd does: a
// unix datagram queue holds only a few messages and a full one blocks the
// sender. Returns navd's exit code; the messages land in msgs.
int run_notified(testutil::ChildProcess& navd, testutil::NotifyListener& sock, std::vector<std::string>& msgs) {
  int rc = -1;
  for (int i = 0; i < 400 && rc == -1; ++i) {
    rc = navd.wait(50);
    for (auto& m : sock.drain()) msgs.push_back(m);
  }
  return rc;
}

}  // namespace

TEST_CASE("navd speaks the systemd notify protocol: READY first, WATCHDOG while healthy, STOPPING last") {
  testutil::NotifyListener sock("e2e");
  testutil::ChildProcess navd(testutil::bin("navd"), {"--duration", "1.5"},
                              {{"NOTIFY_SOCKET", sock.path()}, {"WATCHDOG_USEC", "400000"}});
  std::vector<std::string> msgs;
  REQUIRE(run_notified(navd, sock, msgs) == 0);
  REQUIRE(!msgs.empty());
  CHECK(msgs.front() == "READY=1");
  CHECK(msgs.back() == "STOPPING=1");
  int watchdogs = 0, statuses = 0;
  for (const auto& m : msgs) {
    watchdogs += m == "WATCHDOG=1";
    statuses += m.rfind("STATUS=", 0) == 0;
  }
  // 1.5 s at a 200 ms ping interval: about 7 pings; allow for start-up.
  CHECK(watchdogs >= 4);
  CHECK(statuses >= 4);
  CHECK(navd.out().find("tracking") != std::string::npos);
}

TEST_CASE("a quiet camera with a long stall timeout does not hold back the watchdog") {
  // One frame every 5 s and camera.stall_timeout_s 8: the capture thread must
  // still beat often enough for WATCHDOG=1 at every 0.5 s tick.
  const std::string dir = "/tmp/navd-e2e-slowcam-" + std::to_string(getpid());
  mkdir(dir.c_str(), 0755);
  for (const char* name : {"a.pgm", "b.pgm"}) {
    std::ofstream f(dir + "/" + name, std::ios::binary);
    f << "P5\n160 120\n255\n" << std::string(160 * 120, '\x80');
  }
  const std::string cfg = dir + "/navd.yaml";
  std::ofstream(cfg) << "%YAML:1.0\ncamera:\n  source: sequence\n  device: " << dir
                     << "\n  width: 160\n  height: 120\n  fps: 0.2\n  stall_timeout_s: 8\ncontrol:\n  socket: " << dir
                     << "/control.sock\nmap:\n  file: " << dir << "/map.navmap\nlock_memory: false\n";
  testutil::NotifyListener sock("slowcam");
  testutil::ChildProcess navd(testutil::bin("navd"), {"--config", cfg, "--duration", "3.5"},
                              {{"NOTIFY_SOCKET", sock.path()}, {"WATCHDOG_USEC", "1000000"}});
  std::vector<std::string> msgs;
  REQUIRE(run_notified(navd, sock, msgs) == 0);
  int watchdogs = 0;
  for (const auto& m : msgs) watchdogs += m == "WATCHDOG=1";
  INFO(navd.err());
  CHECK(watchdogs >= 5);  // 3.5 s at 0.5 s ticks: about 7
  CHECK(navd.err().find("made no progress") == std::string::npos);
  for (const char* name : {"a.pgm", "b.pgm", "navd.yaml"}) unlink((dir + "/" + name).c_str());
  rmdir(dir.c_str());
}

TEST_CASE("SIGTERM stops navd in order and it prints its loop statistics") {
  testutil::ChildProcess navd(testutil::bin("navd"), {});
  // Signal once it runs: loading its libraries alone can take most of a
  // second on a loaded machine, and until main() blocks SIGTERM it kills.
  for (int i = 0; i < 200 && navd.err().find("running") == std::string::npos; ++i) {
    usleep(50 * 1000);
    navd.drain();
  }
  navd.signal(SIGTERM);
  REQUIRE(navd.wait(5000) == 0);
  CHECK(navd.err().find("stopping") != std::string::npos);
  CHECK(navd.out().find("servo") != std::string::npos);
  CHECK(navd.out().find("camera:") != std::string::npos);
}

TEST_CASE("bad command lines and configurations fail with a message naming what and where") {
  {
    testutil::ChildProcess p(testutil::bin("navd"), {"--bogus"});
    CHECK(p.wait(5000) == 2);
    CHECK(p.err().find("navd: The following argument was not expected: --bogus") != std::string::npos);
  }
  {
    testutil::ChildProcess p(testutil::bin("navd"), {"--duration", "soon"});
    CHECK(p.wait(5000) == 2);
    CHECK(p.err().find("--duration: must be a number of seconds from 0 to 100000000, got 'soon'") !=
          std::string::npos);
  }
  // Values whose conversion to nanoseconds would be undefined are refused.
  for (const char* bad : {"nan", "inf", "1e300", "-1"}) {
    testutil::ChildProcess p(testutil::bin("navd"), {"--duration", bad});
    CHECK(p.wait(5000) == 2);
    CHECK(p.err().find(std::string("got '") + bad + "'") != std::string::npos);
  }
  {
    // A flag's value is never taken from the next flag.
    testutil::ChildProcess p(testutil::bin("navd"), {"--config", "--check-config"});
    CHECK(p.wait(5000) == 2);
  }
  {
    const std::string cfg = "/tmp/navd-e2e-bad-" + std::to_string(getpid()) + ".yaml";
    std::ofstream(cfg) << "%YAML:1.0\nservo:\n  fifo_priority: 120\n";
    testutil::ChildProcess p(testutil::bin("navd"), {"--config", cfg});
    CHECK(p.wait(5000) == 1);
    CHECK(p.err().find(cfg + ": key 'servo.fifo_priority' must be in [0, 99], got 120") != std::string::npos);
    unlink(cfg.c_str());
  }
  {
    // A serial wait as long as half the watchdog interval would let a slow
    // robot make systemd restart navd: refused at start, naming both.
    const std::string cfg = "/tmp/navd-e2e-wd-" + std::to_string(getpid()) + ".yaml";
    std::ofstream(cfg) << "%YAML:1.0\nrobot:\n  port: /dev/null\n  reply_timeout_ms: 600\ncontrol:\n  socket: " << cfg
                       << ".sock\nmap:\n  file: " << cfg << ".navmap\n";
    testutil::NotifyListener sock("wd");
    testutil::ChildProcess p(testutil::bin("navd"), {"--config", cfg},
                             {{"NOTIFY_SOCKET", sock.path()}, {"WATCHDOG_USEC", "1000000"}});
    CHECK(p.wait(5000) == 1);
    CHECK(p.err().find("key 'robot.reply_timeout_ms' (600 ms) must be under half the systemd watchdog interval "
                       "(WatchdogSec, 1000 ms)") != std::string::npos);
    unlink(cfg.c_str());
  }
  {
    testutil::ChildProcess p(testutil::bin("navd"), {"--help"});
    CHECK(p.wait(5000) == 0);
    CHECK(p.out().find("--config") != std::string::npos);
    CHECK(p.out().find("--duration SECONDS") != std::string::npos);
  }
}
