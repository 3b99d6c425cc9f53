// navd driving nomad-sim over a real pty, as two processes: the servo stage
// exchanges with the robot every cycle, survives a hang-up by reconnecting
// (the loss latched as a fault), stops the robot on shutdown, and keeps trying
// a robot port that is not there, saying why.
#include <doctest/doctest.h>

#include <fcntl.h>
#include <unistd.h>

#include <csignal>
#include <fstream>
#include <regex>
#include <string>

#include "test_paths.hpp"

namespace {

std::string config_for(const std::string& port, const std::string& tag, const std::string& camera_socket = "") {
  const std::string path = "/tmp/navd-e2e-" + tag + "-" + std::to_string(getpid()) + ".yaml";
  std::ofstream f(path);
  f << "%YAML:1.0\ncamera:\n";
  if (camera_socket.empty()) f << "  width: 160\n  height: 120\n";
  else f << "  source: sim\n  device: \"" << camera_socket << "\"\n  stall_timeout_s: 0.4\n";
  f << "robot:\n  port: \"" << port << "\"\n  baud: 38400\n  motion_timeout_s: 2\ncontrol:\n  socket: /tmp/navd-e2e-"
    << tag << "-" << getpid() << ".sock\nmap:\n  file: /tmp/navd-e2e-" << tag << "-" << getpid()
    << ".navmap\nlock_memory: false\n";
  return path;
}

// Reads navd's stderr until `what` appears or timeout_ms passes.
bool wait_for_log(testutil::ChildProcess& p, const std::string& what, int timeout_ms) {
  for (int waited = 0; waited < timeout_ms; waited += 50) {
    p.drain();
    if (p.err().find(what) != std::string::npos) return true;
    usleep(50 * 1000);
  }
  return false;
}

unsigned long long counter(const std::string& text, const std::string& what) {
  std::smatch m;
  REQUIRE_MESSAGE(std::regex_search(text, m, std::regex("(\\d+) " + what)), "no '" << what << "' in: " << text);
  return std::stoull(m[1]);
}

}  // namespace

TEST_CASE("navd's servo stage drives nomad-sim and rides out a hang-up") {
  const std::string link = "/tmp/navd-e2e-pty-" + std::to_string(getpid());
  const std::string inject = "/tmp/navd-e2e-inject-" + std::to_string(getpid());
  testutil::ChildProcess sim(testutil::bin("nomad-sim"), {"--baud", "38400", "--link", link, "--inject", inject});
  REQUIRE(sim.read_line(5000).rfind("pty: ", 0) == 0);
  const std::string cfg = config_for(link, "sim");
  testutil::ChildProcess navd(testutil::bin("navd"), {"--config", cfg, "--duration", "6"});
  // The hang-up once navd is connected and exchanging, not at a fixed time
  // after the simulator started: on a loaded machine navd may connect later
  // than that and never see the loss.
  REQUIRE(wait_for_log(navd, "robot link: connected", 8000));
  usleep(800 * 1000);
  {
    const int fd = ::open(inject.c_str(), O_WRONLY | O_NONBLOCK | O_CLOEXEC);
    REQUIRE(fd >= 0);
    const std::string line = "hangup 1.0\n";
    CHECK(::write(fd, line.data(), line.size()) == static_cast<ssize_t>(line.size()));
    ::close(fd);
  }
  REQUIRE(navd.wait(15000) == 0);
  INFO("navd stdout:\n" << navd.out() << "\nnavd stderr:\n" << navd.err());
  CHECK(navd.err().find("robot link: connected on " + link) != std::string::npos);
  CHECK(navd.err().find("FAULT (link lost): robot link lost: hang-up") != std::string::npos);
  CHECK(navd.err().find("after the loss") != std::string::npos);
  CHECK(navd.err().find("robot stopped for shutdown: ok") != std::string::npos);
  CHECK(counter(navd.out(), "exchanges") > 40);
  CHECK(counter(navd.out(), "reconnects") >= 1);
  CHECK(counter(navd.out(), "link failures") >= 1);
  sim.signal(SIGTERM);
  sim.wait(3000);
  unlink(cfg.c_str());
}

TEST_CASE("a robot port that is not there: navd keeps trying, saying why, and stops cleanly") {
  // Under systemd a robot switched on after navd must simply be found.
  const std::string cfg = config_for("/dev/nonexistent-nomad", "noport");
  testutil::ChildProcess navd(testutil::bin("navd"), {"--config", cfg, "--duration", "1.5"});
  CHECK(navd.wait(8000) == 0);
  CHECK(navd.err().find("robot link: connect attempt 1 failed: /dev/nonexistent-nomad: cannot open: No such file or "
                        "directory; next attempt in 0.1 s") != std::string::npos);
  CHECK(navd.err().find("robot link: connect attempt 3 failed") != std::string::npos);
  CHECK(navd.err().find("robot stop for shutdown not sent: the link is down") != std::string::npos);
  unlink(cfg.c_str());
}

TEST_CASE("navd sees through nomad-sim's camera; a frozen simulator is a camera stall and a degraded link, both recovered") {
  const std::string link = "/tmp/navd-e2e-pty2-" + std::to_string(getpid());
  const std::string cam = "/tmp/navd-e2e-cam-" + std::to_string(getpid());
  testutil::ChildProcess sim(testutil::bin("nomad-sim"),
                             {"--baud", "38400", "--link", link, "--world",
                              NAVD_SOURCE_DIR "/tools/nomad-sim/worlds/corridor.yaml", "--camera-socket", cam});
  REQUIRE(sim.read_line(5000).rfind("pty: ", 0) == 0);
  REQUIRE(sim.read_line(5000) == "camera: " + cam);
  const std::string cfg = config_for(link, "simcam", cam);
  testutil::ChildProcess navd(testutil::bin("navd"), {"--config", cfg, "--duration", "6"});
  // Freeze only once navd is connected and seeing (start-up takes a while on
  // a loaded machine), and long enough after that for the link to be judged.
  REQUIRE(wait_for_log(navd, "robot link: connected", 8000));
  usleep(800 * 1000);
  sim.signal(SIGSTOP);  // the whole simulator freezes: no frames, no replies
  usleep(1200 * 1000);
  sim.signal(SIGCONT);
  REQUIRE(navd.wait(15000) == 0);
  INFO("navd stdout:\n" << navd.out() << "\nnavd stderr:\n" << navd.err());
  CHECK(navd.err().find("camera: nomad-sim stream " + cam) != std::string::npos);
  CHECK(navd.err().find("camera stalled") != std::string::npos);
  CHECK(navd.err().find("camera recovered") != std::string::npos);
  // 1.2 s of silence is under robot.link_lost_s (1.5 s): a degraded link,
  // logged as it starts and ends, not a lost one.
  CHECK(navd.err().find("robot link degraded") != std::string::npos);
  CHECK(navd.err().find("robot link recovered") != std::string::npos);
  CHECK(navd.err().find("FAULT") == std::string::npos);
  CHECK(counter(navd.out(), "frames used") > 50);
  CHECK(counter(navd.out(), "stalls") >= 1);
  sim.signal(SIGTERM);
  sim.wait(5000);
  unlink(cfg.c_str());
}
