// The driver against nomad-sim over a real pty, as separate processes:
// handshake, a velocity profile compared with ground truth, the robot's own
// motion timeout, garbage and bit flips survived, and a hang-up detected and
// recovered from when the simulator comes back. And against a scripted robot
// on a pty of the test's own, for the replies nomad-sim never gives: states
// of another sensor mask, NAKs, and for what goes on the wire after a
// non-finite command or with a given motion timeout.
#include <doctest/doctest.h>

#include <fcntl.h>
#include <poll.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <csignal>
#include <fstream>
#include <limits>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "test_paths.hpp"
#include "truth_log.hpp"
#include "fio/nomad_driver.hpp"
#include "rt/clock.hpp"

namespace {

using testutil::read_truth;
using testutil::TruthLine;

std::string pty_of(testutil::ChildProcess& sim) {
  const std::string line = sim.read_line(5000);
  REQUIRE_MESSAGE(line.rfind("pty: ", 0) == 0, "nomad-sim said: " << line << sim.err());
  return line.substr(5);
}

std::string temp(const std::string& what) { return "/tmp/navd-test-" + what + "-" + std::to_string(getpid()); }

void sleep_ms(int ms) { usleep(static_cast<useconds_t>(ms) * 1000); }

// A robot played by the test on the master side of a real pty: it answers
// every command with a state packet of `reply_mask`, or with a NAK, and
// records what it was sent.
class ScriptedRobot {
 public:
  std::atomic<bool> nak{false};
  fio::nomad::SensorMask reply_mask = fio::nomad::SensorMask::odometry_only();
  std::atomic<bool> wrong_mask{false};

  ScriptedRobot() {
    master_ = posix_openpt(O_RDWR | O_NOCTTY);
    REQUIRE(master_ >= 0);
    REQUIRE(grantpt(master_) == 0);
    REQUIRE(unlockpt(master_) == 0);
    path_ = ptsname(master_);
    thread_ = std::thread([this] { run(); });
  }
  ~ScriptedRobot() {
    stop_ = true;
    thread_.join();
    close(master_);
  }
  const std::string& path() const { return path_; }
  std::vector<fio::nomad::Packet> received() {
    std::lock_guard<std::mutex> lock(mutex_);
    return received_;
  }

 private:
  void run() {
    fio::nomad::Decoder decoder;
    uint8_t buf[256];
    while (!stop_) {
      pollfd p{master_, POLLIN, 0};
      if (poll(&p, 1, 20) <= 0 || !(p.revents & POLLIN)) continue;
      const ssize_t n = read(master_, buf, sizeof buf);
      if (n <= 0) continue;
      decoder.feed(
          buf, static_cast<std::size_t>(n),
          [&](const fio::nomad::Packet& cmd) {
            {
              std::lock_guard<std::mutex> lock(mutex_);
              received_.push_back(cmd);
            }
            fio::nomad::SensorMask mask = reply_mask;
            if (wrong_mask) mask.sonar = 0xffff;  // a robot configured with another mask
            fio::nomad::Packet reply;
            if (nak && cmd.type == fio::nomad::kVm) reply.type = fio::nomad::kNak;
            else reply = fio::nomad::state_packet(cmd.type, fio::nomad::State{}, mask);
            uint8_t frame[fio::nomad::kMaxFrame];
            const std::size_t len = fio::nomad::encode(reply, frame);
            REQUIRE(write(master_, frame, len) == static_cast<ssize_t>(len));
          },
          [](fio::nomad::Reject, std::size_t) {});
    }
  }
  int master_ = -1;
  std::string path_;
  std::atomic<bool> stop_{false};
  std::mutex mutex_;
  std::vector<fio::nomad::Packet> received_;
  std::thread thread_;
};

fio::DriverConfig scripted_config() {
  fio::DriverConfig cfg;
  cfg.baud = 38400;
  cfg.reply_timeout_ms = 200;
  return cfg;
}

}  // namespace

TEST_CASE("a state reply of the wrong size is a failed exchange with its own reason, not a success") {
  ScriptedRobot robot;
  fio::NomadDriver drv(scripted_config());
  REQUIRE(drv.connect(robot.path()).ok());
  REQUIRE(drv.drive(0.1, 0.0, 0.0, rt::now_ns()) == fio::LinkStatus::Ok);
  const uint64_t seq = drv.state().seq;
  robot.wrong_mask = true;
  CHECK(drv.drive(0.1, 0.0, 0.0, rt::now_ns()) == fio::LinkStatus::BadReply);
  CHECK(drv.refresh() == fio::LinkStatus::BadReply);
  CHECK(drv.counters().bad_replies == 2);
  CHECK(drv.state().seq == seq);  // the stale state is not renewed
  CHECK(std::string(drv.last_error()).find("does not match the sensor mask") != std::string::npos);
  CHECK(fio::link_failed(fio::LinkStatus::BadReply));
  // A robot on another mask from the start fails the handshake, saying why.
  drv.disconnect();
  fio::NomadDriver other(scripted_config());
  auto st = other.connect(robot.path());
  REQUIRE_FALSE(st.ok());
  CHECK(st.error().message.find("handshake failed at sensor mask (ct): bad reply") != std::string::npos);
}

TEST_CASE("a NAK is a failed exchange that names the refused command") {
  ScriptedRobot robot;
  fio::NomadDriver drv(scripted_config());
  REQUIRE(drv.connect(robot.path()).ok());
  robot.nak = true;
  CHECK(drv.drive(0.1, 0.0, 0.0, rt::now_ns()) == fio::LinkStatus::Nak);
  CHECK(std::string(drv.last_error()).find("the robot refused vm (NAK)") != std::string::npos);
  CHECK(drv.counters().naks == 1);
}

TEST_CASE("a non-finite command is refused before the wire and the robot is told to stop") {
  ScriptedRobot robot;
  fio::NomadDriver drv(scripted_config());
  REQUIRE(drv.connect(robot.path()).ok());
  const double nan = std::numeric_limits<double>::quiet_NaN();
  REQUIRE(drv.drive(0.2, 0.0, 0.0, rt::now_ns()) == fio::LinkStatus::Ok);
  const std::size_t before = robot.received().size();
  CHECK(drv.drive(nan, 0.0, 0.0, rt::now_ns()) == fio::LinkStatus::Rejected);
  CHECK(drv.drive(0.1, std::numeric_limits<double>::infinity(), 0.0, rt::now_ns()) == fio::LinkStatus::Rejected);
  CHECK_FALSE(fio::link_failed(fio::LinkStatus::Rejected));
  CHECK(drv.counters().rejected_commands == 2);
  sleep_ms(50);
  auto sent = robot.received();
  REQUIRE(sent.size() == before + 2);
  CHECK(sent[before].type == fio::nomad::kSt);
  CHECK(sent[before + 1].type == fio::nomad::kSt);
  // Nothing stays latched: the next finite command goes out as vm, slewed
  // up from rest (the stop reset the slew).
  sleep_ms(100);
  CHECK(drv.drive(0.2, 0.0, 0.0, rt::now_ns()) == fio::LinkStatus::Ok);
  sleep_ms(50);
  sent = robot.received();
  REQUIRE(sent.back().type == fio::nomad::kVm);
  const int trans = fio::nomad::from_sign_magnitude(static_cast<uint16_t>(sent.back().payload[0] |
                                                                          sent.back().payload[1] << 8));
  CHECK(trans == 0);  // the first command after a stop starts from rest
}

TEST_CASE("the motion timeout goes out as whole seconds, and 0 (no timeout) is refused") {
  ScriptedRobot robot;
  fio::DriverConfig cfg = scripted_config();
  cfg.motion_timeout_s = 3;
  fio::NomadDriver drv(cfg);
  REQUIRE(drv.connect(robot.path()).ok());
  sleep_ms(50);
  bool saw = false;
  for (const auto& p : robot.received())
    if (p.type == fio::nomad::kConfTm) {
      saw = true;
      CHECK(p.payload[0] == 3);
    }
  CHECK(saw);
  drv.disconnect();
  cfg.motion_timeout_s = 0;
  fio::NomadDriver off(cfg);
  auto st = off.connect(robot.path());
  REQUIRE_FALSE(st.ok());
  CHECK(st.error().message == "motion timeout must be 1 to 255 whole seconds, got 0");
}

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
  cfg.motion_timeout_s = 1;
  fio::NomadDriver drv(cfg);
  REQUIRE(drv.connect(pty_of(sim)).ok());
  for (int i = 0; i < 20; ++i) {
    REQUIRE(drv.drive(0.25, 0.0, 0.0, rt::now_ns()) == fio::LinkStatus::Ok);
    sleep_ms(50);
  }
  // Silence: no command for 2.5 s. Commands went out for 1 s from the start
  // of motion, so the robot must time out about 2 s after it started: not
  // before the timeout, not much after it.
  sleep_ms(2500);
  const auto lines = read_truth(truth);
  REQUIRE(!lines.empty());
  CHECK(lines.back().timed_out);
  CHECK(std::abs(lines.back().v) < 1e-9);
  double first_moving = -1, first_timed_out = -1;
  for (const auto& l : lines) {
    if (l.v > 1e-3 && first_moving < 0) first_moving = l.t;
    if (l.timed_out && first_timed_out < 0) first_timed_out = l.t;
  }
  REQUIRE(first_moving >= 0);
  REQUIRE(first_timed_out >= 0);
  INFO("moving from " << first_moving << " s, timed out at " << first_timed_out << " s");
  CHECK(first_timed_out - first_moving > 1.8);
  CHECK(first_timed_out - first_moving < 2.6);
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
  CHECK(c.rejected_frames + c.timeouts + c.bad_replies > 0);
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
  int reconnects = 0;
  fio::ReconnectBackoff backoff;
  fio::LinkStatus last = fio::LinkStatus::NotConnected;
  const int64_t end = rt::now_ns() + 4 * rt::kNsPerSec;
  while (rt::now_ns() < end) {
    if (!drv.connected() && backoff.due(rt::now_ns())) {
      if (drv.connect(link).ok()) {
        ++reconnects;
        backoff.succeeded();
      } else {
        backoff.failed(rt::now_ns());
      }
    }
    last = drv.refresh();
    saw_hangup = saw_hangup || last == fio::LinkStatus::HangUp;
    sleep_ms(20);
  }
  CHECK(saw_hangup);
  CHECK(drv.counters().hangups >= 1);
  CHECK(reconnects >= 1);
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

TEST_CASE("reconnect backoff doubles from 100 ms to 5 s and resets on success") {
  fio::ReconnectBackoff b;
  CHECK(b.due(0));
  CHECK(b.failed(0) == 100 * rt::kNsPerMs);
  CHECK_FALSE(b.due(50 * rt::kNsPerMs));
  CHECK(b.due(100 * rt::kNsPerMs));
  int64_t d = 0;
  for (int i = 0; i < 10; ++i) d = b.failed(0);
  CHECK(d == 5 * rt::kNsPerSec);
  b.succeeded();
  CHECK(b.due(0));
  CHECK(b.failed(0) == 100 * rt::kNsPerMs);
}

TEST_CASE("one exchange's wire time follows the baud rate and the sensor mask") {
  fio::DriverConfig c;
  c.baud = 9600;
  c.mask = fio::nomad::SensorMask::odometry_only();
  // vm: 12 bytes; state with bumpers, pose and velocities: 30 bytes.
  CHECK(fio::exchange_wire_seconds(c) == doctest::Approx(42 * 10.0 / 9600));
  c.mask.sonar = 0xffff;  // 16 more bytes
  CHECK(fio::exchange_wire_seconds(c) == doctest::Approx(58 * 10.0 / 9600));
  c.baud = 38400;
  CHECK(fio::exchange_wire_seconds(c) == doctest::Approx(58 * 10.0 / 38400));
}
