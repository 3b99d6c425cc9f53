// The driver against nomad-sim over a real pty, as separate processes:
// handshake, a velocity profile compared with ground truth, the robot's own
// motion timeout, garbage and bit flips survived, and a hang-up detected and
// recovered from when the simulator comes back.
#include <doctest/doctest.h>

#include <unistd.h>

#include <cmath>
#include <csignal>
#include <fstream>
#include <string>
#include <vector>

#include "test_paths.hpp"
#include "fio/nomad_driver.hpp"
#include "rt/clock.hpp"

namespace {

struct TruthLine {
  double t = 0, x = 0, y = 0, steer = 0, v = 0, odom_x = 0, odom_y = 0;
  bool timed_out = false;
};

double field(const std::string& line, const std::string& key) {
  const auto p = line.find("\"" + key + "\": ");
  REQUIRE(p != std::string::npos);
  return std::stod(line.substr(p + key.size() + 4));
}

std::vector<TruthLine> read_truth(const std::string& path) {
  std::vector<TruthLine> out;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line.back() != '}') continue;  // a line still being written
    TruthLine t;
    t.t = field(line, "t");
    t.x = field(line, "x");
    t.y = field(line, "y");
    t.steer = field(line, "steer");
    t.v = field(line, "v");
    t.odom_x = field(line, "odom_x");
    t.odom_y = field(line, "odom_y");
    t.timed_out = line.find("\"timed_out\": true") != std::string::npos;
    out.push_back(t);
  }
  return out;
}

std::string pty_of(testutil::ChildProcess& sim) {
  const std::string line = sim.read_line(5000);
  REQUIRE_MESSAGE(line.rfind("pty: ", 0) == 0, "nomad-sim said: " << line << sim.err());
  return line.substr(5);
}

std::string temp(const std::string& what) { return "/tmp/navd-test-" + what + "-" + std::to_string(getpid()); }

void sleep_ms(int ms) { usleep(static_cast<useconds_t>(ms) * 1000); }

}  // namespace

TEST_CASE("handshake, then a velocity profile: odometry matches ground truth") {
  const std::string truth = temp("truth");
  testutil::ChildProcess sim(testutil::bin("nomad-sim"), {"--baud", "38400", "--truth", truth});
  fio::DriverConfig cfg;
  cfg.baud = 38400;
  fio::NomadDriver drv(cfg);
  const std::string pty = pty_of(sim);
  auto st = drv.connect(pty);
  REQUIRE_MESSAGE(st.ok(), (st.ok() ? std::string() : st.error().message));
  CHECK(drv.counters().exchanges == 3);  // ct, conf_tm, ac

  // Forward at 0.3 m/s while steering left, then straight, 20 Hz commands.
  const int64_t t0 = rt::now_ns();
  for (int i = 0; i < 60; ++i) {
    const double steer = i < 30 ? 0.4 : 0.0;
    CHECK(drv.drive(0.3, steer, steer, rt::now_ns()) == fio::LinkStatus::Ok);
    rt::sleep_until(t0 + (i + 1) * 50 * rt::kNsPerMs);
  }
  CHECK(drv.stop() == fio::LinkStatus::Ok);
  sleep_ms(1200);  // let it decelerate and the truth log catch up
  REQUIRE(drv.refresh() == fio::LinkStatus::Ok);
  sleep_ms(100);
  const auto lines = read_truth(truth);
  REQUIRE(lines.size() > 10);
  const TruthLine& last = lines.back();
  CHECK(std::abs(last.v) < 1e-9);
  const fio::RobotState& s = drv.state();
  INFO("driver x " << s.x_m << " y " << s.y_m << " truth x " << last.x << " y " << last.y);
  CHECK(last.x > 0.5);     // it really moved
  CHECK(last.y > 0.05);    // and turned left
  CHECK(std::abs(s.x_m - last.x) < 0.005);   // quantisation: 1/10 in = 2.5 mm
  CHECK(std::abs(s.y_m - last.y) < 0.005);
  CHECK(std::abs(s.steer_rad - last.steer) < 0.002);
  CHECK(drv.counters().timeouts == 0);
  CHECK(drv.counters().rejected_frames == 0);
  sim.signal(SIGTERM);
  CHECK(sim.wait(3000) == 0);
  unlink(truth.c_str());
}

TEST_CASE("the robot's motion timeout stops it when the driver falls silent") {
  const std::string truth = temp("truth-timeout");
  testutil::ChildProcess sim(testutil::bin("nomad-sim"), {"--baud", "38400", "--truth", truth});
  fio::DriverConfig cfg;
  cfg.baud = 38400;
  cfg.motion_timeout_s = 1.0;
  fio::NomadDriver drv(cfg);
  REQUIRE(drv.connect(pty_of(sim)).ok());
  for (int i = 0; i < 20; ++i) {
    REQUIRE(drv.drive(0.25, 0.0, 0.0, rt::now_ns()) == fio::LinkStatus::Ok);
    sleep_ms(50);
  }
  // Silence: no command for 2.5 s. The robot must stop about 1 s in.
  sleep_ms(2500);
  const auto lines = read_truth(truth);
  REQUIRE(!lines.empty());
  CHECK(lines.back().timed_out);
  CHECK(std::abs(lines.back().v) < 1e-9);
  bool moving_before = false;
  for (const auto& l : lines) moving_before = moving_before || l.v > 0.2;
  CHECK(moving_before);
  CHECK(sim.err().find("motion timeout") == std::string::npos);  // stderr is read on wait
  sim.signal(SIGTERM);
  sim.wait(3000);
  CHECK(sim.err().find("motion timeout (1 s without a command)") != std::string::npos);
  unlink(truth.c_str());
}

TEST_CASE("garbage and bit flips on the line are counted and survived") {
  testutil::ChildProcess sim(testutil::bin("nomad-sim"),
                             {"--baud", "38400", "--flip-bits", "0.01", "--drop-bytes", "0.005", "--seed", "5"});
  fio::DriverConfig cfg;
  cfg.baud = 38400;
  cfg.reply_timeout_ms = 100;
  fio::NomadDriver drv(cfg);
  const std::string pty = pty_of(sim);
  // The handshake itself may meet a corrupted reply; retry like the daemon does.
  bool connected = false;
  for (int i = 0; i < 10 && !connected; ++i) connected = drv.connect(pty).ok();
  REQUIRE(connected);
  int ok = 0;
  for (int i = 0; i < 200; ++i) {
    if (drv.refresh() == fio::LinkStatus::Ok) ++ok;
  }
  const auto& c = drv.counters();
  INFO("ok " << ok << " rejected " << c.rejected_frames << " timeouts " << c.timeouts << " garbage " << c.garbage_bytes);
  CHECK(ok > 100);
  CHECK(c.rejected_frames + c.timeouts + c.unexpected_replies > 0);
  CHECK(drv.connected());
  sim.signal(SIGTERM);
  sim.wait(3000);
}

TEST_CASE("a hang-up is detected and the driver reconnects when the simulator returns") {
  const std::string link = temp("link");
  testutil::ChildProcess sim(testutil::bin("nomad-sim"),
                             {"--baud", "38400", "--link", link, "--hangup-at", "1.0", "--hangup-for", "1.0"});
  pty_of(sim);
  fio::DriverConfig cfg;
  cfg.baud = 38400;
  fio::NomadDriver drv(cfg);
  REQUIRE(drv.connect(link).ok());
  bool saw_hangup = false;
  fio::LinkStatus last = fio::LinkStatus::NotConnected;
  const int64_t end = rt::now_ns() + 4 * rt::kNsPerSec;
  while (rt::now_ns() < end) {
    drv.reconnect_if_due(rt::now_ns());
    last = drv.refresh();
    saw_hangup = saw_hangup || last == fio::LinkStatus::HangUp;
    sleep_ms(20);
  }
  CHECK(saw_hangup);
  CHECK(drv.counters().hangups >= 1);
  CHECK(drv.counters().reconnects >= 1);
  CHECK(last == fio::LinkStatus::Ok);
  CHECK(drv.connected());
  sim.signal(SIGTERM);
  sim.wait(3000);
}

TEST_CASE("opening a path that is not there, or not a tty, names it and the reason") {
  fio::NomadDriver drv(fio::DriverConfig{});
  auto missing = drv.connect("/dev/nonexistent-nomad");
  REQUIRE_FALSE(missing.ok());
  CHECK(missing.error().message == "/dev/nonexistent-nomad: cannot open: No such file or directory");
  auto notty = drv.connect("/dev/null");
  REQUIRE_FALSE(notty.ok());
  CHECK(notty.error().message.find("/dev/null: not a serial line") == 0);
  CHECK(drv.refresh() == fio::LinkStatus::NotConnected);
}
