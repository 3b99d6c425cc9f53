// The kill -9 test of the map store (issue 8): `navmap teach` over a short
// nomad-sim recording, killed with SIGKILL at seeded random moments, 100
// times. After each kill the map is reopened as navd reopens it
// (mapstore::MapFile::open: a torn tail is cut off with its one message):
// every key scene reported `durable ID` on stdout before the kill is there,
// in the order reported; nothing is half there (every record verifies, and
// check_map and `navmap check` pass on what is left).
//
// Iterations continue the same map in epochs of ten: each run re-teaches the
// recording onto what the last one left (as an operator restarting navmap
// teach after a crash would), so recovery followed by appending is killed
// too; every tenth iteration starts a fresh map. Half the kills come at a
// random time after the start, half just after a random durable line (the
// next record is then being encoded, written or fdatasync'ed).
#include <doctest/doctest.h>

#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <random>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "map_store/map_file.hpp"
#include "test_paths.hpp"

namespace {

namespace fs = std::filesystem;

constexpr uint64_t kSeed = 20261217;
constexpr int kIterations = 100;
constexpr int kEpoch = 10;       // iterations continuing one map
constexpr int kFrames = 30;      // of the recording kept: about 2 m of the corridor

// The shipped camera at half resolution: teaching four times faster.
constexpr const char* kHalfCamera = R"(%YAML:1.0
image_width: 320
image_height: 240
camera_matrix: !!opencv-matrix
  rows: 3
  cols: 3
  dt: d
  data: [ 260.0, 0.0, 159.75, 0.0, 260.0, 119.75, 0.0, 0.0, 1.0 ]
distortion_coefficients: !!opencv-matrix
  rows: 1
  cols: 5
  dt: d
  data: [ -0.08, 0.02, 0.0, 0.0, 0.0 ]
mount_height_m: 1.05
mount_forward_m: 0.12
tilt_deg: 0.0
)";

class Scratch {
 public:
  Scratch() {
    std::string t = (fs::temp_directory_path() / "navd-kill-XXXXXX").string();
    REQUIRE(::mkdtemp(t.data()) != nullptr);
    path_ = t;
  }
  ~Scratch() { fs::remove_all(path_); }
  std::string file(const std::string& name) const { return (path_ / name).string(); }

 private:
  fs::path path_;
};

// Records the corridor's route with nomad-sim, keeps its first kFrames
// frames (images and poses.jsonl lines).
void record(const std::string& dir, const std::string& camera) {
  testutil::ChildProcess sim(testutil::bin("nomad-sim"),
                             {"--world", std::string(NAVD_SOURCE_DIR) + "/tools/nomad-sim/worlds/corridor.yaml",
                              "--route", "main", "--record", dir, "--camera", camera, "--fps", "5"});
  REQUIRE_MESSAGE(sim.wait(120000) == 0, sim.err());
  std::ifstream in(dir + "/poses.jsonl");
  std::vector<std::string> keep;
  std::string line;
  while (std::getline(in, line) && static_cast<int>(keep.size()) < kFrames) keep.push_back(line);
  in.close();
  REQUIRE(static_cast<int>(keep.size()) == kFrames);
  std::ofstream(dir + "/poses.jsonl") << [&] {
    std::string s;
    for (const auto& l : keep) s += l + "\n";
    return s;
  }();
  // The images the kept lines name stay; the rest go.
  std::set<std::string> named;
  const std::regex file_key("\"file\":\"([^\"]+)\"");
  for (const auto& l : keep) {
    std::smatch m;
    REQUIRE(std::regex_search(l, m, file_key));
    named.insert(m[1]);
  }
  int images = 0;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    if (name == "poses.jsonl") continue;
    if (named.count(name) != 0)
      ++images;
    else
      fs::remove(e.path());
  }
  REQUIRE(images == kFrames);
}

// The ids of complete `durable ID` lines (a line cut by the kill is not one).
std::vector<uint32_t> durable_ids(const std::string& out) {
  std::vector<uint32_t> ids;
  std::size_t at = 0;
  for (std::size_t nl; (nl = out.find('\n', at)) != std::string::npos; at = nl + 1) {
    const std::string line = out.substr(at, nl - at);
    if (line.rfind("durable ", 0) == 0) ids.push_back(static_cast<uint32_t>(std::stoul(line.substr(8))));
  }
  return ids;
}

}  // namespace

TEST_CASE("navmap teach killed with SIGKILL 100 times: every key scene reported durable survives, in order, whole") {
  Scratch dir;
  const std::string camera = dir.file("half.yaml");
  std::ofstream(camera) << kHalfCamera;
  const std::string rec = dir.file("rec");
  record(rec, camera);
  const std::string map_path = dir.file("taught.navmap");

  // One whole run first: it must finish, and it times a run on this machine
  // (now, under this load), so that the timed kills spread over a run.
  // --confirm never: re-teaching the recording onto its own map proposes
  // convergences, and a run from a terminal must not stop to ask them.
  int whole_ms = 0;
  {
    const auto start = std::chrono::steady_clock::now();
    testutil::ChildProcess teach(testutil::bin("navmap"), {"teach", "--sequence", rec, "--camera", camera, "--out",
                                                           dir.file("whole.navmap"), "--confirm", "never", "--quiet"});
    REQUIRE_MESSAGE(teach.wait(60000) == 0, teach.err());
    whole_ms = static_cast<int>(std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now() - start).count());
    REQUIRE(!durable_ids(teach.out()).empty());
    MESSAGE("a whole run: " << durable_ids(teach.out()).size() << " key scenes durable in " << whole_ms << " ms");
  }

  std::mt19937_64 rng(kSeed);
  std::vector<uint32_t> reported;  // this epoch, in the order reported
  int killed = 0, finished = 0, torn = 0, durable_total = 0, runs_with_durable = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < kIterations; ++i) {
    if (i % kEpoch == 0) {
      fs::remove(map_path);
      reported.clear();
    }
    const bool by_line = i % 2 == 1;
    const int kill_ms = std::uniform_int_distribution<int>(0, whole_ms)(rng);
    const int after_lines = std::uniform_int_distribution<int>(1, 4)(rng);
    const int extra_us = std::uniform_int_distribution<int>(0, 20000)(rng);
    INFO("iteration " << i << " (seed " << kSeed << "): kill " << (by_line ? "after durable line " : "at ms ")
                      << (by_line ? after_lines : kill_ms));
    testutil::ChildProcess teach(testutil::bin("navmap"),
                                 {"teach", "--sequence", rec, "--camera", camera, "--out", map_path, "--confirm", "never",
                                  "--quiet"});
    const auto start = std::chrono::steady_clock::now();
    if (by_line) {
      // Just after the after_lines-th key scene of this run became durable.
      int lines = 0;
      while (lines < after_lines && std::chrono::steady_clock::now() - start < std::chrono::seconds(10)) {
        const std::string l = teach.read_line(50);
        if (l.rfind("durable ", 0) == 0) ++lines;
        if (teach.wait(0) >= 0) break;
      }
      std::this_thread::sleep_for(std::chrono::microseconds(extra_us));
    } else {
      while (std::chrono::steady_clock::now() - start < std::chrono::milliseconds(kill_ms)) {
        teach.drain();
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
      }
    }
    teach.signal(SIGKILL);
    const int code = teach.wait(10000);
    REQUIRE((code == 128 + SIGKILL || code == 0));
    (code == 0 ? finished : killed) += 1;
    const std::vector<uint32_t> now = durable_ids(teach.out());
    durable_total += static_cast<int>(now.size());
    runs_with_durable += now.empty() ? 0 : 1;
    reported.insert(reported.end(), now.begin(), now.end());

    if (!fs::exists(map_path)) {
      REQUIRE(reported.empty());  // killed before the map was created: nothing was promised
      continue;
    }
    // Reopen as navd does: recovery, a torn tail cut off with its message.
    {
      mapstore::Map map;
      mapstore::ReadReport report;
      mapstore::MapFile file;
      const mapstore::Status s = mapstore::MapFile::open(map_path, map, report, file);
      REQUIRE_MESSAGE(s.ok(), s.message << "\nnavmap stderr:\n" << teach.err());
      if (report.torn_tail) {
        ++torn;
        CHECK(report.note.find("torn tail at byte") != std::string::npos);
      }
      // Every key scene reported durable is there, in the order reported.
      std::size_t last = 0;
      for (std::size_t r = 0; r < reported.size(); ++r) {
        const auto it = std::find_if(map.key_scenes.begin(), map.key_scenes.end(),
                                     [&](const mapstore::KeyScene& k) { return k.id == reported[r]; });
        REQUIRE_MESSAGE(it != map.key_scenes.end(), "key scene " << reported[r] << " was reported durable and is gone");
        const std::size_t pos = static_cast<std::size_t>(it - map.key_scenes.begin());
        if (r > 0) CHECK(pos > last);
        last = pos;
      }
      // Nothing half there: each key scene whole, its sequence holding it.
      for (const auto& k : map.key_scenes) {
        CHECK(k.thumbnail.pixels.size() == static_cast<std::size_t>(k.thumbnail.width) * k.thumbnail.height);
        CHECK(k.thumbnail.width > 0);
        CHECK(!k.markers.empty());
        const auto* seq = map.sequence(k.sequence);
        REQUIRE(seq != nullptr);
      }
    }
    const mapstore::CheckResult c = mapstore::check_map(map_path);
    CHECK_MESSAGE(c.status.ok(), c.status.message);
    if (i % kEpoch == kEpoch - 1) {
      testutil::ChildProcess check(testutil::bin("navmap"), {"check", map_path});
      CHECK_MESSAGE(check.wait(30000) == 0, check.out() << check.err());
    }
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  MESSAGE(kIterations << " runs: " << killed << " killed, " << finished << " finished first; " << durable_total
                      << " key scenes reported durable (" << runs_with_durable << " runs reported some), " << torn
                      << " torn tails cut off; " << seconds << " s");
  // The loop must have killed teaching in the act, not only before or after it.
  CHECK(killed >= kIterations / 2);
  CHECK(runs_with_durable >= kIterations / 4);
}
