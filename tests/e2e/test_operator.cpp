// nomad-sim --operate against a real navd, as two processes: the simulated
// guide teaches navd the corridor's route through navd's control socket
// (teach start, drive, mark at each place, teach stop) and writes each mark's
// true pose; afterwards navd is idle again after teaching, and the map file
// holds the route's places in order. Real time: about a minute.
#include <doctest/doctest.h>

#include <unistd.h>

#include <cmath>
#include <csignal>
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "test_paths.hpp"
#include "truth_log.hpp"

namespace {

std::string run_file(const std::string& what) { return "/tmp/navd-e2e-op-" + std::to_string(getpid()) + "." + what; }

// The output of one of our command-line tools, run to its end.
std::string output_of(const std::string& binary, const std::vector<std::string>& args) {
  testutil::ChildProcess p(testutil::bin(binary), args);
  REQUIRE_MESSAGE(p.wait(20000) == 0, binary << " failed: " << p.err());
  return p.out();
}

}  // namespace

TEST_CASE("nomad-sim --operate teaches navd the corridor route through the control socket") {
  const std::string pty = run_file("pty"), camera = run_file("camera"), sock = run_file("sock"),
                    map = run_file("navmap"), marks = run_file("marks.jsonl"), cfg = run_file("yaml");
  unlink(map.c_str());
  {
    std::ofstream f(cfg);
    f << "%YAML:1.0\ncamera:\n  source: sim\n  device: \"" << camera << "\"\nrobot:\n  port: \"" << pty
      << "\"\n  baud: 38400\n  motion_timeout_s: 2\ncontrol:\n  socket: \"" << sock << "\"\nmap:\n  file: \"" << map
      << "\"\nlock_memory: false\n";
  }
  testutil::ChildProcess sim(testutil::bin("nomad-sim"),
                             {"--baud", "38400", "--link", pty, "--world",
                              std::string(NAVD_SOURCE_DIR) + "/tools/nomad-sim/worlds/corridor.yaml",
                              "--camera-socket", camera, "--route", "main", "--operate", sock, "--marks-out", marks});
  REQUIRE(sim.read_line(5000).rfind("pty: ", 0) == 0);
  REQUIRE(sim.read_line(5000).rfind("camera: ", 0) == 0);
  testutil::ChildProcess navd(testutil::bin("navd"), {"--config", cfg});

  // The 19 m route at 0.4 m/s with three stops: about 55 s of teaching.
  std::string taught;
  for (int waited = 0; waited < 180 && taught.empty(); ++waited) {
    taught = sim.read_line(1000);
    navd.drain();
    sim.drain();
    if (sim.wait(0) >= 0) break;  // the guide gave up
  }
  INFO("nomad-sim stderr:\n" << sim.err() << "\nnavd stderr (tail):\n"
                             << navd.err().substr(navd.err().size() > 4000 ? navd.err().size() - 4000 : 0));
  REQUIRE_MESSAGE(taught.rfind("taught: route main, 3 marks", 0) == 0, "nomad-sim's last line: " << taught);

  const auto status = nlohmann::json::parse(output_of("navctl", {"--socket", sock, "--json", "status"}));
  CHECK(status["state"] == "idle");
  CHECK(status["note"].get<std::string>().rfind("teach -> idle: operator", 0) == 0);
  CHECK(sim.err().find("navd: teach (idle -> teach: operator") != std::string::npos);
  // Every refusal navd gave the guide, one line each (none expected).
  std::string refusals;
  const std::string& log = sim.err();
  for (std::size_t at = log.find("-> refused"); at != std::string::npos; at = log.find("-> refused", at + 1)) {
    const std::size_t begin = log.rfind('\n', at) + 1;  // npos + 1 == 0: the first line
    refusals += log.substr(begin, log.find('\n', at) - begin) + "\n";
  }
  CHECK_MESSAGE(refusals.empty(), "navd refused:\n" << refusals);

  // The marks' true poses: where the route's places are.
  const std::vector<nlohmann::json> poses = testutil::read_jsonl(marks);
  REQUIRE(poses.size() == 3);
  const std::vector<std::pair<std::string, double>> places = {{"lab-door", 5.0}, {"kitchen", 10.0},
                                                              {"corridor-end", 19.0}};
  for (std::size_t i = 0; i < places.size(); ++i) {
    CHECK(poses[i]["place"] == places[i].first);
    CHECK(std::abs(poses[i]["x"].get<double>() - places[i].second) < 0.05);
    CHECK(std::abs(poses[i]["y"].get<double>()) < 0.05);
  }

  navd.signal(SIGTERM);
  CHECK(navd.wait(10000) == 0);
  sim.signal(SIGTERM);
  CHECK(sim.wait(5000) == 0);
  const auto info = nlohmann::json::parse(output_of("navmap", {"info", "--json", map}));
  REQUIRE(info["places"].size() == 3);
  for (std::size_t i = 0; i < places.size(); ++i) CHECK(info["places"][i]["name"] == places[i].first);
  CHECK(info["key_scenes"].size() > 20);
  for (const std::string& f : {map, marks, cfg}) unlink(f.c_str());
}
