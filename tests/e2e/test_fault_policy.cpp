// The fault policy on a moving robot, with real processes: nomad-sim (robot,
// world, ground truth), navd, and navctl driving at 0.3 m/s. Distances and
// stop times come from the simulator's truth log, never from navd's own view.
// Each case prints the figures it measured (stop latency, distance ratio).
#include <doctest/doctest.h>

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <csignal>
#include <fstream>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "test_paths.hpp"
#include "truth_log.hpp"

namespace {

using namespace std::chrono_literals;
using testutil::ChildProcess;
using testutil::TruthLine;

std::string tmp(const std::string& what) { return "/tmp/navd-fp-" + what + "-" + std::to_string(getpid()); }

// One simulator + navd pair, torn down in order (navd first, it stops the robot).
struct Rig {
  std::string tag, link, truth, socket, config;
  std::unique_ptr<ChildProcess> sim, navd;

  explicit Rig(const std::string& t) : tag(t) {
    link = tmp(tag + "-pty");
    truth = tmp(tag + "-truth.jsonl");
    socket = tmp(tag + "-control.sock");
    config = tmp(tag + ".yaml");
  }
  ~Rig() {
    if (navd) {
      navd->signal(SIGTERM);
      navd->wait(5000);
    }
    if (sim) {
      sim->signal(SIGTERM);
      sim->wait(5000);
    }
    unlink(truth.c_str());
    unlink(config.c_str());
  }

  void start_sim(std::vector<std::string> extra) {
    std::vector<std::string> args{"--baud", "38400", "--link", link, "--truth", truth};
    args.insert(args.end(), extra.begin(), extra.end());
    sim = std::make_unique<ChildProcess>(testutil::bin("nomad-sim"), args);
    REQUIRE(sim->read_line(5000).rfind("pty: ", 0) == 0);
  }

  void start_navd(const std::string& robot_extra = "", bool wait_link = true) {
    std::ofstream f(config);
    f << "%YAML:1.0\nrobot:\n  port: \"" << link << "\"\n  baud: 38400\n" << robot_extra
      << "camera:\n  width: 160\n  height: 120\ncontrol:\n  socket: \"" << socket << "\"\nmap:\n  file: \"" << socket << ".navmap\"\nlock_memory: false\n";
    f.close();
    navd = std::make_unique<ChildProcess>(testutil::bin("navd"), std::vector<std::string>{"--config", config});
    if (wait_link) REQUIRE_MESSAGE(until([&] { return status().value("link_up", false); }, 8000), navd_log());
  }

  // Runs navctl to completion; returns its exit code, output in *out.
  int navctl(std::vector<std::string> args, std::string* out = nullptr, int timeout_ms = 15000) {
    args.insert(args.begin(), {"--socket", socket});
    ChildProcess p(testutil::bin("navctl"), args);
    const int rc = p.wait(timeout_ms);
    if (out) *out = p.out() + p.err();
    return rc;
  }

  nlohmann::json status() {
    if (navd) navd->drain();
    std::string out;
    if (navctl({"--json", "status"}, &out, 5000) != 0) return nlohmann::json::object();
    const auto j = nlohmann::json::parse(out, nullptr, false);
    return j.is_object() ? j : nlohmann::json::object();
  }

  // navctl drive --for in the background, as an operator holding the stick.
  std::unique_ptr<ChildProcess> drive_for(double trans, double seconds) {
    return std::make_unique<ChildProcess>(
        testutil::bin("navctl"), std::vector<std::string>{"--socket", socket, "drive", "--trans", std::to_string(trans),
                                                          "--steer", "0", "--turret", "0", "--for",
                                                          std::to_string(seconds)});
  }

  std::vector<TruthLine> truth_log() { return testutil::read_truth(truth); }
  double sim_time() {
    const auto t = truth_log();
    return t.empty() ? 0.0 : t.back().t;
  }
  std::string navd_log() {
    navd->drain();
    return navd->err();
  }

  static bool until(const std::function<bool()>& pred, int timeout_ms) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
    while (std::chrono::steady_clock::now() < end) {
      if (pred()) return true;
      std::this_thread::sleep_for(50ms);
    }
    return pred();
  }
};

double max_speed_between(const std::vector<TruthLine>& log, double from, double to) {
  double v = 0;
  for (const auto& l : log)
    if (l.t >= from && l.t <= to) v = std::max(v, std::abs(l.v));
  return v;
}

// The first time after `from` at which the robot is at rest.
double stopped_at(const std::vector<TruthLine>& log, double from) {
  for (const auto& l : log)
    if (l.t >= from && std::abs(l.v) < 1e-6) return l.t;
  return 1e9;
}

}  // namespace

TEST_CASE("hang-up while driving: reported, the robot stops by its motion timeout, the fault latches until clear") {
  Rig rig("hangup");
  // The hang-up comes at simulator time 4.0 s; on a loaded machine navd and
  // navctl may take a while to start, so the drive must be up to speed first.
  rig.start_sim({"--hangup-at", "4.0", "--hangup-for", "1.5"});
  rig.start_navd();
  auto op = rig.drive_for(0.3, 9.0);
  REQUIRE(Rig::until([&] { return !rig.truth_log().empty() && rig.truth_log().back().v > 0.25; }, 10000));
  REQUIRE_MESSAGE(rig.sim_time() < 4.0, "navd and navctl took too long to start: no drive before the hang-up");
  // After the hang-up the robot coasts on its last command until conf_tm
  // (2 s) stops it.
  REQUIRE(Rig::until([&] { return rig.sim_time() > 5.6; }, 10000));
  REQUIRE(Rig::until([&] { return rig.status().value("state", "") == "fault"; }, 6000));
  const nlohmann::json s = rig.status();
  CHECK(s["fault"].get<std::string>().find("link lost") != std::string::npos);
  // While the link is down no odometry is invented: its sequence stands still.
  std::this_thread::sleep_for(200ms);
  const nlohmann::json later = rig.status();
  if (!s.value("link_up", true) && !later.value("link_up", true))
    CHECK(later["odometry"]["seq"] == s["odometry"]["seq"]);
  // The line is back: navd reconnects, but the robot stays stopped.
  REQUIRE_MESSAGE(Rig::until([&] { return rig.status().value("link_up", false); }, 8000), rig.navd_log());
  CHECK(rig.status().value("state", "") == "fault");
  op->wait(10000);
  CHECK(op->err().find("refused") != std::string::npos);  // the operator's drive was refused once latched
  std::string out;
  CHECK(rig.navctl({"drive", "--trans", "0.2", "--steer", "0", "--turret", "0"}, &out) == 1);
  CHECK(out.find("fault is latched") != std::string::npos);
  std::this_thread::sleep_for(700ms);
  const auto log = rig.truth_log();
  const double stop = stopped_at(log, 4.0);
  MESSAGE("hang-up at 4.0 s, robot at rest at " << stop << " s (motion timeout 2 s)");
  CHECK(max_speed_between(log, 3.5, 3.99) > 0.25);  // it was driving
  CHECK(stop > 4.0);
  CHECK(stop <= 4.0 + 2.0 + 0.5);  // motion timeout plus braking at 0.762 m/s^2
  CHECK(max_speed_between(log, stop, log.back().t) < 1e-6);
  // clear, then the operator drives again.
  CHECK(rig.navctl({"clear"}) == 0);
  CHECK(rig.status().value("state", "") == "idle");
  auto op2 = rig.drive_for(0.3, 1.5);
  const double t_clear = rig.sim_time();
  op2->wait(5000);
  std::this_thread::sleep_for(300ms);
  CHECK(max_speed_between(rig.truth_log(), t_clear, 1e9) > 0.2);
  const std::string lines = rig.navd_log();
  CHECK(lines.find("FAULT (link lost)") != std::string::npos);
  CHECK(lines.find("robot link: connect attempt") != std::string::npos);
  CHECK(lines.find("robot link: connected") != std::string::npos);
  CHECK(lines.find("cleared by the operator") != std::string::npos);
}

TEST_CASE("a lossy line: the robot keeps moving, link quality shows, and the loss is logged") {
  double clean = 0;
  for (const auto& fault : std::vector<std::vector<std::string>>{
           {}, {"--drop-bytes", "0.01"}, {"--drop-bytes", "0.02"}, {"--flip-bits", "0.01"}}) {
    Rig rig("lossy");
    std::vector<std::string> args = fault;
    args.insert(args.end(), {"--seed", "3"});
    rig.start_sim(args);
    rig.start_navd();
    const double t0 = rig.sim_time();
    auto op = rig.drive_for(0.3, 3.0);
    double worst_quality = 1.0;
    while (op->wait(100) == -1) worst_quality = std::min(worst_quality, rig.status().value("link_quality", 1.0));
    std::this_thread::sleep_for(800ms);
    const double d = testutil::path_length(rig.truth_log(), t0);
    const std::string what = fault.empty() ? "clean" : fault[0] + " " + fault[1];
    if (fault.empty()) {
      clean = d;
      MESSAGE("clean line: " << d << " m in 3 s at 0.3 m/s");
      CHECK(d > 0.75);
      continue;
    }
    MESSAGE(what << ": " << d << " m, " << d / clean * 100 << "% of the clean run; worst link quality "
                 << worst_quality);
    CHECK(d >= 0.7 * clean);
    CHECK(worst_quality < 1.0);
    CHECK(rig.status().value("state", "") == "idle");  // losses are not a lost link
    const std::string lines = rig.navd_log();
    CHECK_MESSAGE(lines.find("robot link degraded") != std::string::npos, lines);
  }
}

TEST_CASE("navd frozen (SIGSTOP) while driving: the robot's own timeout stops it, and it stays stopped until clear") {
  Rig rig("freeze");
  rig.start_sim({});
  rig.start_navd();
  auto op = rig.drive_for(0.3, 12.0);
  REQUIRE(Rig::until([&] { return !rig.truth_log().empty() && rig.truth_log().back().v > 0.25; }, 10000));
  const double frozen_at = rig.sim_time();
  rig.navd->signal(SIGSTOP);
  std::this_thread::sleep_for(3000ms);
  const double thawed_at = rig.sim_time();
  rig.navd->signal(SIGCONT);
  REQUIRE(Rig::until([&] { return rig.status().value("state", "") == "fault"; }, 3000));
  std::this_thread::sleep_for(1500ms);
  const auto log = rig.truth_log();
  const double stop = stopped_at(log, frozen_at);
  MESSAGE("frozen at " << frozen_at << " s, at rest at " << stop << " s, thawed at " << thawed_at << " s");
  CHECK(max_speed_between(log, frozen_at - 0.5, frozen_at) > 0.25);
  CHECK(stop <= frozen_at + 2.0 + 0.6);
  CHECK(max_speed_between(log, thawed_at, log.back().t) < 1e-6);  // it did not drive on after the thaw
  const nlohmann::json s = rig.status();
  CHECK(s["fault"].get<std::string>().find("stall") != std::string::npos);
  op->wait(10000);
  CHECK(rig.navctl({"clear"}) == 0);
  CHECK(rig.status().value("state", "") == "idle");
  const std::string lines = rig.navd_log();
  CHECK(lines.find("did not run for") != std::string::npos);
  CHECK(lines.find("made no progress since the last check") == std::string::npos);  // no false alarms
}

TEST_CASE("driving at the corridor's end wall: the sonars hold it short; without them the bumper stops it and latches") {
  // The east wall stands at x = 21 m; the robot's body is 0.235 m in radius.
  {
    Rig rig("sonar");
    rig.start_sim({"--world", NAVD_SOURCE_DIR "/tools/nomad-sim/worlds/corridor.yaml", "--start-x", "19.3"});
    rig.start_navd();
    auto op = rig.drive_for(0.3, 8.0);
    op->wait(12000);
    std::this_thread::sleep_for(300ms);
    const auto log = rig.truth_log();
    const double gap = 21.0 - log.back().x - 0.235;
    MESSAGE("sonar hold: stopped " << gap << " m short of the wall");
    CHECK(log.back().x > 19.8);  // it did drive toward the wall
    CHECK(gap >= 0.25);
    uint32_t bumpers = 0;
    for (const auto& l : log) bumpers |= l.bumpers;
    CHECK(bumpers == 0);
    CHECK(rig.navd_log().find("hold: obstacle") != std::string::npos);
    CHECK(rig.status().value("state", "") == "idle");
  }
  {
    Rig rig("bumper");
    rig.start_sim({"--world", NAVD_SOURCE_DIR "/tools/nomad-sim/worlds/corridor.yaml", "--start-x", "19.8"});
    rig.start_navd("  sonar_hold: false\n");
    auto op = rig.drive_for(0.3, 6.0);
    REQUIRE(Rig::until([&] { return rig.status().value("state", "") == "fault"; }, 10000));
    op->wait(8000);
    const nlohmann::json s = rig.status();
    CHECK(s["fault"].get<std::string>().find("bumper") != std::string::npos);
    CHECK(s["bumpers"].get<uint32_t>() != 0);
    // Cleared with the bumper still closed: motion into the contact stays refused...
    CHECK(rig.navctl({"clear"}) == 0);
    const double x_contact = rig.truth_log().back().x;
    auto into = rig.drive_for(0.2, 1.0);
    bool refused_into_contact = false;
    while (into->wait(50) == -1) {
      const nlohmann::json holds = rig.status()["holds"];
      refused_into_contact = refused_into_contact || std::find(holds.begin(), holds.end(), "bumper_contact") != holds.end();
    }
    std::this_thread::sleep_for(200ms);
    CHECK(refused_into_contact);
    CHECK(std::abs(rig.truth_log().back().x - x_contact) < 0.003);
    // ...and motion away from it is allowed, which releases the bumper.
    auto away = rig.drive_for(-0.1, 1.5);
    away->wait(4000);
    std::this_thread::sleep_for(300ms);
    CHECK(rig.truth_log().back().x < x_contact - 0.05);
    CHECK(rig.status()["bumpers"].get<uint32_t>() == 0);
    const std::string lines = rig.navd_log();
    CHECK(lines.find("bumper contact") != std::string::npos);
    CHECK(lines.find("bumper released") != std::string::npos);
  }
}

TEST_CASE("start-up with the robot absent: navd waits, connects when it appears, and exits 0 on SIGTERM") {
  Rig rig("absent");
  rig.start_navd("", false);
  std::this_thread::sleep_for(5000ms);
  CHECK(rig.navd->wait(0) == -1);  // still running
  CHECK_FALSE(rig.status().value("link_up", true));
  rig.start_sim({});
  CHECK(Rig::until([&] { return rig.status().value("link_up", false); }, 8000));
  rig.navd->signal(SIGTERM);
  CHECK(rig.navd->wait(5000) == 0);
  const std::string lines = rig.navd->err();
  CHECK(lines.find("robot link: connect attempt 1 failed") != std::string::npos);
  CHECK(lines.find("robot link: connected") != std::string::npos);
  rig.navd.reset();
}
