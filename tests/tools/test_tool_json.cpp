// The tools' JSON, read back with nlohmann as scripts read it: nomad-sim's
// ground-truth log (through tests/common/truth_log.hpp, which the other
// suites use too), its recording's poses.jsonl, and navbench --json, with
// the keys and layout /work/shared/design/CONTRACTS.md promises.
#include <doctest/doctest.h>

#include <nlohmann/json.hpp>

#include <unistd.h>

#include <algorithm>
#include <csignal>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "fio/nomad_driver.hpp"
#include "rt/clock.hpp"
#include "test_paths.hpp"
#include "truth_log.hpp"

namespace {

std::string temp(const std::string& what) { return "/tmp/navd-test-tools-" + what + "-" + std::to_string(getpid()); }

std::string pty_of(testutil::ChildProcess& sim) {
  const std::string line = sim.read_line(5000);
  REQUIRE_MESSAGE(line.rfind("pty: ", 0) == 0, "nomad-sim said: " << line << sim.err());
  return line.substr(5);
}

void check_keys(const nlohmann::json& j, const std::vector<std::string>& keys) {
  for (const std::string& k : keys) CHECK_MESSAGE(j.contains(k), "missing key " << k << " in " << j.dump());
}

}  // namespace

TEST_CASE("truth log: one record per tick, every key, read back by testutil::read_truth") {
  const std::string path = temp("truth");
  testutil::ChildProcess sim(testutil::bin("nomad-sim"),
                             {"--truth", path, "--truth-hz", "50", "--start-x", "1.25", "--start-y", "-0.5",
                              "--start-heading", "90", "--duration", "0.5"});
  REQUIRE(sim.wait(10000) == 0);
  const auto lines = testutil::read_jsonl(path);
  REQUIRE(lines.size() >= 15);
  check_keys(lines.front(), {"t", "x", "y", "steer", "turret", "v", "vs", "vr", "odom_x", "odom_y", "timed_out", "bumpers"});
  CHECK(lines.front().at("timed_out").is_boolean());
  CHECK(lines.front().at("bumpers").is_number_unsigned());
  const auto log = testutil::read_truth(path);
  REQUIRE(log.size() == lines.size());
  for (std::size_t i = 1; i < log.size(); ++i) CHECK(log[i].t > log[i - 1].t);
  CHECK(log.back().x == doctest::Approx(1.25));
  CHECK(log.back().y == doctest::Approx(-0.5));
  CHECK(log.back().steer == doctest::Approx(M_PI / 2).epsilon(1e-5));
  CHECK(log.back().bumpers == 0u);
  unlink(path.c_str());
}

TEST_CASE("read_truth names the file, line and key of a bad record, and skips a line still being written") {
  const std::string path = temp("bad-truth");
  {
    std::ofstream out(path);
    out << R"({"t": 0.02, "x": 0, "y": 0, "steer": 0, "turret": 0, "v": 0, "vs": 0, "vr": 0, "odom_x": 0, )"
        << R"("odom_y": 0, "timed_out": false, "bumpers": 4})" << "\n";
    out << R"({"t": 0.04, "x": 0})";  // no newline: nomad-sim is still writing it
  }
  const auto log = testutil::read_truth(path);
  REQUIRE(log.size() == 1);
  CHECK(log[0].bumpers == 4u);
  std::ofstream(path, std::ios::app) << "\n" << R"({"t": 0.06})" << "\n";
  CHECK_THROWS_WITH(testutil::read_truth(path), doctest::Contains((path + ":2: [json.exception.out_of_range.403] key 'y' not found").c_str()));
  std::ofstream(path) << "t=0.02\n";
  CHECK_THROWS_WITH(testutil::read_truth(path), doctest::Contains((path + ":1: not a JSON object").c_str()));
  unlink(path.c_str());
}

TEST_CASE("truth log: the bumpers close when the robot drives into a wall") {
  const std::string path = temp("bump");
  // The corridor's east wall is at x = 21; the body's radius is 0.235 m.
  testutil::ChildProcess sim(testutil::bin("nomad-sim"),
                             {"--baud", "38400", "--world", NAVD_SOURCE_DIR "/tools/nomad-sim/worlds/corridor.yaml",
                              "--start-x", "20.6", "--start-y", "0", "--fps", "1", "--camera-socket",
                              temp("bump-camera"), "--truth", path});
  const std::string pty = pty_of(sim);
  fio::DriverConfig cfg;
  cfg.baud = 38400;
  fio::NomadDriver drv(cfg);
  REQUIRE(drv.connect(pty).ok());
  const int64_t end = rt::now_ns() + 2 * rt::kNsPerSec;
  while (rt::now_ns() < end) drv.drive(0.3, 0.0, 0.0, rt::now_ns());
  drv.stop();
  sim.signal(SIGTERM);
  REQUIRE(sim.wait(5000) == 0);
  const auto log = testutil::read_truth(path);
  REQUIRE_FALSE(log.empty());
  CHECK(log.front().bumpers == 0u);
  CHECK(log.back().bumpers == 1u);  // the front bumper: the base faces +x, the wall
  CHECK(log.back().x == doctest::Approx(21.0 - 0.235).epsilon(0.001));
  unlink(path.c_str());
}

TEST_CASE("recording: poses.jsonl has one object per frame, in the recorder's layout, naming files that exist") {
  const std::string dir = temp("record");
  std::filesystem::remove_all(dir);
  testutil::ChildProcess sim(testutil::bin("nomad-sim"),
                             {"--world", NAVD_SOURCE_DIR "/tools/nomad-sim/worlds/l_corner.yaml", "--record", dir,
                              "--fps", "10", "--duration", "0.6", "--camera-socket", dir + ".sock"});
  REQUIRE(sim.wait(10000) == 0);
  const auto poses = testutil::read_jsonl(dir + "/poses.jsonl");
  REQUIRE(poses.size() >= 3);
  for (const auto& p : poses) {
    const std::vector<std::string> layout = {"frame", "file",   "stamp_ns",        "t",    "x",      "y",
                                             "steer", "turret", "camera_position", "R_wc", "odom_x", "odom_y"};
    std::vector<std::string> keys;
    for (const auto& [k, v] : p.items()) keys.push_back(k);
    std::sort(keys.begin(), keys.end());
    std::vector<std::string> want = layout;
    std::sort(want.begin(), want.end());
    CHECK(keys == want);
    CHECK(std::filesystem::exists(dir + "/" + p.at("file").get<std::string>()));
    CHECK(p.at("camera_position").size() == 3);
    REQUIRE(p.at("R_wc").size() == 9);
    double det = 0;  // a rotation: determinant 1
    const auto& R = p.at("R_wc");
    auto r = [&](int i, int j) { return R.at(static_cast<std::size_t>(3 * i + j)).get<double>(); };
    det = r(0, 0) * (r(1, 1) * r(2, 2) - r(1, 2) * r(2, 1)) - r(0, 1) * (r(1, 0) * r(2, 2) - r(1, 2) * r(2, 0)) +
          r(0, 2) * (r(1, 0) * r(2, 1) - r(1, 1) * r(2, 0));
    CHECK(det == doctest::Approx(1.0).epsilon(1e-6));
  }
  // The text itself, as a script sees it: the recorder's keys first, in order.
  std::ifstream in(dir + "/poses.jsonl");
  std::string first;
  std::getline(in, first);
  CHECK(first.rfind(R"({"frame":)", 0) == 0);
  CHECK(first.find(R"("file":)") < first.find(R"("stamp_ns":)"));
  CHECK(first.find(R"("stamp_ns":)") < first.find(R"("t":)"));
  std::filesystem::remove_all(dir);
}

#ifdef NAVD_HAVE_NAVBENCH
namespace {

nlohmann::json navbench_json(const std::vector<std::string>& args) {
  testutil::ChildProcess p(testutil::bin("navbench"), args);
  const int status = p.wait(60000);
  INFO("stdout: " << p.out() << "\nstderr: " << p.err());
  REQUIRE(status == 0);
  const nlohmann::json j = nlohmann::json::parse(p.out(), nullptr, false);
  REQUIRE(j.is_object());
  return j;
}

}  // namespace

TEST_CASE("navbench link --json: one object with the contract's keys") {
  const auto j = navbench_json({"link", "--baud", "38400", "--seconds", "1", "--json"});
  check_keys(j, {"exchanges_per_s", "line_limit_per_s", "p99_ms", "bad_frames", "timeouts"});
  CHECK(j.at("exchanges_per_s").get<double>() > 0);
  CHECK(j.at("baud") == 38400);
  CHECK(j.at("timeouts").is_number_integer());  // a count is written as one
}

TEST_CASE("navbench rect --json: the images list, each rectangle with four [x, y] corners") {
  const std::string poster = temp("poster") + ".pgm";
  // A dark rectangle on a light page, as the finder expects a poster.
  {
    std::ofstream out(poster, std::ios::binary);
    out << "P5\n320 240\n255\n";
    for (int y = 0; y < 240; ++y)
      for (int x = 0; x < 320; ++x) out.put(static_cast<char>(x >= 80 && x < 240 && y >= 60 && y < 180 ? 30 : 220));
  }
  const auto j = navbench_json({"rect", "--frames", "1", "--images", poster, "--json"});
  check_keys(j, {"median_ms", "window_median_ms", "recall", "opencv_median_ms", "opencv_recall", "images"});
  REQUIRE(j.at("images").size() == 1);
  const auto& img = j.at("images").at(0);
  CHECK(img.at("path") == poster);
  CHECK(img.at("ms").get<double>() >= 0);
  REQUIRE(img.at("rectangles").size() >= 1);
  const auto& corners = img.at("rectangles").at(0).at("corners");
  REQUIRE(corners.size() == 4);
  for (const auto& c : corners) {
    REQUIRE(c.size() == 2);
    const double x = c.at(0).get<double>(), y = c.at(1).get<double>();
    CHECK((std::abs(x - 80) < 3 || std::abs(x - 239) < 3));
    CHECK((std::abs(y - 60) < 3 || std::abs(y - 179) < 3));
  }
  unlink(poster.c_str());
}

TEST_CASE("navbench track --json: an error over an empty set is null, never 0") {
  // One patch cannot be chosen on a flat image sequence, so nothing is tracked.
  const std::string dir = temp("flat");
  std::filesystem::create_directories(dir);
  for (int i = 0; i < 3; ++i) {
    std::ofstream out(dir + "/frame_" + std::to_string(i) + ".pgm", std::ios::binary);
    out << "P5\n64 48\n255\n" << std::string(64 * 48, '\x80');
  }
  const auto j = navbench_json({"track", "--frames", "3", "--patches", "2", "--sequence", dir, "--json"});
  check_keys(j, {"ours_ms_per_patch", "visp_ms_per_patch", "lk_ms_per_patch", "ours_err_px", "visp_err_px",
                 "lk_err_px", "ours_fb_err_px", "visp_fb_err_px", "lk_fb_err_px", "ours_seq_ms_per_patch",
                 "visp_seq_ms_per_patch", "lk_seq_ms_per_patch", "ours_seq_tracked", "visp_seq_tracked",
                 "lk_seq_tracked"});
  for (const char* key : {"ours_fb_err_px", "visp_fb_err_px", "lk_fb_err_px", "lk_seq_ms_per_patch", "lk_seq_tracked"})
    CHECK_MESSAGE(j.at(key).is_null(), key);
  std::filesystem::remove_all(dir);
}
#endif
