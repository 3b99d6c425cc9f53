// navmap teach --confirm FILE: the operator's decisions about proposed
// convergences, read from a file. The reader on good, malformed and unknown
// lines; navmap refusing a bad file before it makes a map; teaching a
// recording that comes back to its start, where the decision in the file,
// not a score, says whether the run converges there; and the same asked of
// the operator at a terminal when no file is given.
#include <doctest/doctest.h>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include <poll.h>
#include <pty.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include "confirm_file.hpp"
#include "map_fixtures.hpp"
#include "tool_run.hpp"

namespace {

using fixtures::TempDir;
using testutil::Run;

const std::set<std::string> kFrames = {"frame_000001.pgm", "frame_000002.pgm", "frame_000771.pgm"};

std::string read(const std::string& text, navmap::Decisions& out) {
  std::istringstream in(text);
  return navmap::read_decisions(in, "ops.confirm", [](const std::string& f) { return kFrames.count(f) > 0; }, out);
}

}  // namespace

TEST_CASE("confirm file: decisions with comments and blank lines; each found once by its image and key scene") {
  navmap::Decisions d;
  const std::string e = read("# the loop's start, seen again\n"
                             "\n"
                             "accept frame_000771.pgm 4   # key scene 201 looks like key scene 4\n"
                             "  reject\tframe_000002.pgm 1\n"
                             "reject frame_000771.pgm 9\n",
                             d);
  REQUIRE_MESSAGE(e.empty(), e);
  REQUIRE(d.lines.size() == 3);
  CHECK(d.lines[0].accept);
  CHECK(d.lines[0].frame == "frame_000771.pgm");
  CHECK(d.lines[0].candidate == 4);
  CHECK(d.lines[0].line == 3);
  CHECK_FALSE(d.lines[1].accept);
  CHECK(d.lines[1].line == 4);
  // The same image proposed with another key scene is another decision.
  const navmap::Decision* a = d.take("frame_000771.pgm", 4);
  REQUIRE(a != nullptr);
  CHECK(a->accept);
  const navmap::Decision* r = d.take("frame_000771.pgm", 9);
  REQUIRE(r != nullptr);
  CHECK_FALSE(r->accept);
  CHECK(d.take("frame_000771.pgm", 5) == nullptr);
  CHECK(d.take("frame_000001.pgm", 4) == nullptr);
  CHECK(d.lines[0].used);
  CHECK_FALSE(d.lines[1].used);
  // The line navmap prints for a proposal reads back as the same decision.
  navmap::Decisions back;
  const std::string printed = navmap::decision_line(true, "frame_000001.pgm", 12, "score 0.43, 0.1 m apart") + "\n";
  REQUIRE(read(printed, back).empty());
  REQUIRE(back.lines.size() == 1);
  CHECK(back.lines[0].accept);
  CHECK(back.lines[0].candidate == 12);
}

TEST_CASE("confirm file: a malformed line or an unknown image or key scene id is named with its line") {
  struct Bad {
    const char* text;
    const char* message;
  };
  for (const Bad& b : {
           Bad{"accept frame_000001.pgm 4\nacept frame_000002.pgm 3\n", "ops.confirm: line 2: 'acept' is not a decision"},
           Bad{"\naccept frame_000001.pgm\n", "ops.confirm: line 2: accept takes the proposed key scene's image and the key scene it looks like, got 1 word"},
           Bad{"reject frame_000001.pgm 4 5\n", "ops.confirm: line 1: reject takes"},
           Bad{"accept frame_000001.pgm k4\n", "ops.confirm: line 1: 'k4' is not a key scene id"},
           Bad{"accept frame_000001.pgm 0\n", "ops.confirm: line 1: '0' is not a key scene id"},
           Bad{"accept frame_000001.pgm -3\n", "ops.confirm: line 1: '-3' is not a key scene id"},
           Bad{"accept frame_000001.pgm 4294967296\n", "ops.confirm: line 1: '4294967296' is not a key scene id"},
           Bad{"# ok\naccept frame_009999.pgm 4\n", "ops.confirm: line 2: 'frame_009999.pgm' is not an image of the recording"},
           Bad{"accept frame_000001.pgm 4\nreject frame_000001.pgm 4\n",
               "ops.confirm: line 2: frame_000001.pgm with key scene 4 was decided already on line 1"},
       }) {
    navmap::Decisions d;
    const std::string e = read(b.text, d);
    CHECK_MESSAGE(e.find(b.message) == 0, "got: " << e << "\nwanted: " << b.message);
  }
}

namespace {

// A recording that comes back to where it started: the camera pans along a
// textured wall with posters, 16 px a frame, the odometry driving 0.1 m a
// frame, and after `out` frames it shows the first `back` views again,
// 0.1 m a frame further on (a loop of the odometry's length).
void write_recording(const std::string& dir, int out, int back) {
  std::filesystem::create_directory(dir);
  constexpr int kW = 640, kH = 480, kStep = 16;
  cv::Mat noise(kH, kW + kStep * out, CV_32F);
  cv::RNG rng(8);
  rng.fill(noise, cv::RNG::UNIFORM, 0.0, 1.0);
  cv::GaussianBlur(noise, noise, {0, 0}, 3.0);
  cv::Mat wall;
  cv::normalize(noise, wall, 50, 200, cv::NORM_MINMAX, CV_8U);
  for (int x = 60; x + 120 < wall.cols; x += 230) {
    const cv::Rect poster(x, 130 + (x / 230 % 3) * 40, 120, 90);
    cv::rectangle(wall, poster, cv::Scalar(245), cv::FILLED);
    cv::rectangle(wall, {poster.x + 10, poster.y + 10, poster.width - 20, poster.height - 20}, cv::Scalar(30), cv::FILLED);
  }
  std::ofstream poses(dir + "/poses.jsonl");
  for (int i = 0; i < out + back; ++i) {
    const int view = i < out ? i : i - out;
    char name[32];
    std::snprintf(name, sizeof name, "frame_%06d.pgm", i + 1);
    REQUIRE(cv::imwrite(dir + "/" + name, wall(cv::Rect(kStep * view, 0, kW, kH))));
    nlohmann::json j = {{"frame", i + 1}, {"file", name}, {"t", 0.2 * i}, {"odom_x", 0.1 * i}, {"odom_y", 0.0},
                        {"steer", 0.0},   {"turret", 0.0}};
    poses << j.dump() << "\n";
  }
}

Run teach(const std::string& rec, const std::string& out, const std::string& confirm) {
  return testutil::run_tool("navmap", {"teach", "--sequence", rec, "--camera",
                                       NAVD_SOURCE_DIR "/tools/nomad-sim/cameras/nomad-camera.yaml", "--out", out,
                                       "--confirm", confirm, "--quiet"});
}

nlohmann::json info(const std::string& map) {
  const Run r = testutil::run_tool("navmap", {"info", "--json", map});
  REQUIRE(r.code == 0);
  return nlohmann::json::parse(r.out);
}

// The decision lines navmap printed for the proposals it made.
std::vector<std::string> proposals(const std::string& err) {
  std::vector<std::string> out;
  std::istringstream in(err);
  const std::string tag = "proposal, not merged: ";
  for (std::string line; std::getline(in, line);)
    if (const auto at = line.find(tag); at != std::string::npos) out.push_back(line.substr(at + tag.size()));
  return out;
}

}  // namespace

TEST_CASE("navmap teach --confirm FILE: the file's decision, not a score, makes the convergence; a bad file makes no map") {
  const TempDir dir;
  const std::string rec = dir.file("rec");
  constexpr int kOut = 40;
  write_recording(rec, kOut, 14);
  // Without decisions: each proposal listed as a line of the file, nothing merged.
  const Run never = teach(rec, dir.file("never.navmap"), "never");
  REQUIRE_MESSAGE(never.code == 0, never.err);
  const nlohmann::json unmerged = info(dir.file("never.navmap"));
  CHECK(unmerged["locations"].empty());
  // The operator's judgement, from what the images show: frame F comes back
  // to the view of frame F - kOut. The posters repeat along the wall, so a
  // look-alike may be proposed first: rejected; the first true one accepted.
  std::string accepts, rejects, frame;
  uint32_t candidate = 0;
  for (const std::string& line : proposals(never.err)) {
    std::istringstream words(line);
    std::string verb, viewed;
    uint32_t key = 0;
    words >> verb >> viewed >> key;
    const std::string candidate_frame = line.substr(line.find('(') + 1, line.find(')') - line.find('(') - 1);
    const bool same = std::stoi(viewed.substr(6, 6)) - kOut == std::stoi(candidate_frame.substr(6, 6));
    rejects += "reject " + viewed + " " + std::to_string(key) + "\n";
    if (!same) {
      accepts += "reject " + viewed + " " + std::to_string(key) + "\n";
      continue;
    }
    accepts += "# the start seen again\naccept " + viewed + " " + std::to_string(key) + "\n";
    frame = viewed, candidate = key;
    break;
  }
  REQUIRE_MESSAGE(candidate != 0, never.err);
  std::ofstream(dir.file("accept.confirm")) << accepts;
  const Run accepted = teach(rec, dir.file("accepted.navmap"), dir.file("accept.confirm"));
  REQUIRE_MESSAGE(accepted.code == 0, accepted.err);
  CHECK_MESSAGE(accepted.err.find("accept.confirm: line ") != std::string::npos, accepted.err);
  CHECK_MESSAGE(accepted.err.find(": accept " + frame + " " + std::to_string(candidate)) != std::string::npos,
                accepted.err);
  const nlohmann::json map = info(dir.file("accepted.navmap"));
  REQUIRE(map["locations"].size() == 1);
  CHECK(map["locations"][0]["kind"] == "convergence");
  const auto& members = map["locations"][0]["key_scenes"];
  REQUIRE(members.size() == 2);
  CHECK(members[0] == candidate);
  // The other member is the key scene taught from the image the line names.
  for (const auto& k : map["key_scenes"])
    if (k["id"] == members[1]) CHECK(k["frame"] == frame);
  // From there teaching follows what it taught: fewer key scenes recorded.
  CHECK(map["key_scenes"].size() < unmerged["key_scenes"].size());
  // Every proposal up to it rejected in the file: as never. A decision no
  // proposal met, after them, is named; the map taught without it stays.
  const std::size_t stale_line = static_cast<std::size_t>(std::count(rejects.begin(), rejects.end(), '\n')) + 1;
  std::ofstream(dir.file("reject.confirm")) << rejects << "accept " << frame << " " << candidate + 1000 << "\n";
  const Run rejected = teach(rec, dir.file("rejected.navmap"), dir.file("reject.confirm"));
  CHECK(rejected.code == 1);
  CHECK_MESSAGE(rejected.err.find("reject.confirm: line " + std::to_string(stale_line) + ": no proposal of key scene " +
                                  std::to_string(candidate + 1000) + " for " + frame + " came up") != std::string::npos,
                rejected.err);
  CHECK(info(dir.file("rejected.navmap"))["locations"].empty());
  // A bad file is refused by file and line before the map is made.
  std::ofstream(dir.file("bad.confirm")) << accepts << "accept frame_000999.pgm 2\n";
  const Run bad = teach(rec, dir.file("bad.navmap"), dir.file("bad.confirm"));
  CHECK(bad.code == 1);
  const std::size_t bad_line = static_cast<std::size_t>(std::count(accepts.begin(), accepts.end(), '\n')) + 1;
  CHECK_MESSAGE(bad.err.find("bad.confirm: line " + std::to_string(bad_line) +
                             ": 'frame_000999.pgm' is not an image of the recording") != std::string::npos,
                bad.err);
  CHECK_FALSE(std::filesystem::exists(dir.file("bad.navmap")));
}

namespace {

// navmap teach with no --confirm on a terminal (a pty), the operator at it.
struct TeachAtTerminal {
  pid_t pid = -1;
  int master = -1;
  std::string seen;  // everything navmap wrote to the terminal
  TeachAtTerminal(const std::string& rec, const std::string& out) {
    const std::string bin = testutil::bin("navmap");
    const std::string camera = NAVD_SOURCE_DIR "/tools/nomad-sim/cameras/nomad-camera.yaml";
    pid = forkpty(&master, nullptr, nullptr, nullptr);
    REQUIRE(pid >= 0);
    if (pid == 0) {
      execl(bin.c_str(), bin.c_str(), "teach", "--sequence", rec.c_str(), "--camera", camera.c_str(), "--out",
            out.c_str(), "--quiet", static_cast<char*>(nullptr));
      _exit(127);
    }
  }
  ~TeachAtTerminal() {
    if (pid > 0) {
      kill(pid, SIGKILL);
      waitpid(pid, nullptr, 0);
    }
    close(master);
  }
  // Reads the terminal until `text` appears after `from` or navmap ends
  // (the pty reads EIO once it has); where it starts, or npos.
  std::size_t until(const std::string& text, std::size_t from) {
    for (;;) {
      if (const auto at = seen.find(text, from); at != std::string::npos) return at;
      pollfd p{master, POLLIN, 0};
      if (poll(&p, 1, 60000) <= 0) return std::string::npos;
      char buf[4096];
      const ssize_t n = ::read(master, buf, sizeof buf);
      if (n <= 0) return std::string::npos;
      seen.append(buf, static_cast<std::size_t>(n));
    }
  }
  void type(const std::string& s) { REQUIRE(::write(master, s.data(), s.size()) == static_cast<ssize_t>(s.size())); }
  // navmap's exit status; a navmap still running a minute after its
  // terminal went quiet (say it printed a question late, on a loaded
  // machine, and waits on it) fails the test instead of hanging the suite.
  int wait_exit() {
    until("\x04 never printed", 0);  // drains the terminal to navmap's end
    int status = 0;
    for (int waited_ms = 0; waitpid(pid, &status, WNOHANG) == 0; waited_ms += 50) {
      REQUIRE_MESSAGE(waited_ms < 60000, "navmap teach still running: " << seen);
      usleep(50000);
    }
    pid = -1;
    return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  }
};

}  // namespace

TEST_CASE("navmap teach on a terminal asks the operator about each proposal, again until the answer is y or n") {
  const TempDir dir;
  const std::string rec = dir.file("rec");
  constexpr int kOut = 40;
  write_recording(rec, kOut, 14);
  TeachAtTerminal t(rec, dir.file("asked.navmap"));
  const std::string prompt = "accept? [y/n] ";
  std::size_t from = 0;
  int asked = 0;
  uint32_t accepted = 0;
  std::string accepted_frame;
  for (std::size_t at; (at = t.until(prompt, from)) != std::string::npos; from = at + prompt.size()) {
    // "... looks like key scene C (frame_X.pgm) ...; its image: DIR/frame_F.pgm"
    const std::string question = t.seen.substr(from, at - from);
    const auto like = question.rfind("looks like key scene ");
    const auto image = question.rfind("its image: ");
    REQUIRE_MESSAGE(like != std::string::npos, question);
    REQUIRE_MESSAGE(image != std::string::npos, question);
    const uint32_t candidate = static_cast<uint32_t>(std::stoul(question.substr(like + 21)));
    const std::string candidate_frame = question.substr(question.find('(', like) + 1, 16);
    const std::string viewed = question.substr(question.find("frame_", image), 16);
    if (asked++ == 0) {
      // Not an answer: asked again.
      t.type("maybe\n");
      const std::size_t again = t.until(prompt, at + prompt.size());
      REQUIRE(again != std::string::npos);
      at = again;
    }
    const bool same = std::stoi(viewed.substr(6, 6)) - kOut == std::stoi(candidate_frame.substr(6, 6));
    t.type(same && accepted == 0 ? "y\n" : "n\n");
    if (same && accepted == 0) accepted = candidate, accepted_frame = viewed;
  }
  REQUIRE(t.wait_exit() == 0);
  REQUIRE_MESSAGE(accepted != 0, t.seen);
  CHECK_MESSAGE(t.seen.find("accept " + accepted_frame + " " + std::to_string(accepted)) != std::string::npos, t.seen);
  const nlohmann::json map = info(dir.file("asked.navmap"));
  REQUIRE(map["locations"].size() == 1);
  CHECK(map["locations"][0]["key_scenes"][0] == accepted);
}
