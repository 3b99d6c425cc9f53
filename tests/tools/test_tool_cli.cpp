// The tools' command lines (CLI11 through tools/common/cli): every flag
// scripts and tests pass is still there, --help works on every binary and
// subcommand, and a bad value or a flag where a value belongs is refused
// with exit status 2 and a message naming the flag.
#include <doctest/doctest.h>

#include <string>
#include <vector>

#include "tool_run.hpp"

namespace {

using testutil::Run;

Run run(const std::string& binary, const std::vector<std::string>& args) {
  return testutil::run_tool(binary, args, 20000);
}

}  // namespace

TEST_CASE("nomad-sim --help documents every flag") {
  const Run r = run("nomad-sim", {"--help"});
  REQUIRE(r.code == 0);
  for (const char* flag : {"--baud", "--link", "--start-x", "--start-y", "--start-heading", "--odom-noise",
                           "--odom-slip", "--seed", "--world", "--camera", "--camera-socket", "--fps", "--colour",
                           "--supersample", "--noise", "--blur", "--exposure-drift", "--drop-frames", "--snapshot",
                           "--record", "--truth", "--truth-hz", "--drop-bytes", "--flip-bits", "--delay-ms",
                           "--hangup-at", "--hangup-for", "--duration", "--help"})
    CHECK_MESSAGE(r.out.find(std::string(flag) + " ") != std::string::npos, flag);
}

TEST_CASE("nomad-sim refuses a flag in place of a value, a bad number, and an unknown flag") {
  struct Case {
    std::vector<std::string> args;
    std::string message;
  };
  const std::vector<Case> cases = {
      {{"--truth", "--baud", "9600"}, "nomad-sim: --truth: needs a value, got the flag '--baud'"},
      {{"--link", "--duration", "1"}, "nomad-sim: --link: needs a value, got the flag '--duration'"},
      {{"--baud", "abc"}, "nomad-sim: --baud: 'abc' is not a whole number"},
      {{"--baud", "-1"}, "nomad-sim: --baud: '-1' is not in [0, 4000000]"},
      {{"--duration", "nan"}, "nomad-sim: --duration: 'nan' is not in [0, 1e+09]"},
      {{"--duration", "1e999"}, "nomad-sim: --duration: '1e999' is not in [0, 1e+09]"},
      {{"--drop-bytes", "1.5"}, "nomad-sim: --drop-bytes: '1.5' is not in [0, 1]"},
      {{"--seed", "-1"}, "nomad-sim: --seed: '-1' is not in [0, 4294967295]"},
      {{"--fps", "30fps"}, "nomad-sim: --fps: '30fps' is not a number"},
      {{"--truth"}, "nomad-sim: --truth: 1 required FILE missing"},
      {{"--bogus"}, "nomad-sim: The following argument was not expected: --bogus"},
  };
  for (const Case& c : cases) {
    const Run r = run("nomad-sim", c.args);
    INFO(c.args.front() << " -> " << r.err);
    CHECK(r.code == 2);
    CHECK(r.err.find(c.message) != std::string::npos);
    CHECK(r.out.find("pty:") == std::string::npos);  // refused before it opened anything
  }
}

TEST_CASE("nomad-sim takes negative numbers as values") {
  const Run r = run("nomad-sim", {"--start-x", "-1.5", "--start-heading", "-90", "--duration", "0.2"});
  CHECK(r.code == 0);
  CHECK(r.out.rfind("pty: ", 0) == 0);
}

#ifdef NAVD_HAVE_NAVBENCH
TEST_CASE("navbench --help lists every subcommand; each has its own --help with its flags") {
  const Run top = run("navbench", {"--help"});
  REQUIRE(top.code == 0);
  const std::vector<std::pair<std::string, std::vector<std::string>>> subs = {
      {"ring", {"--items", "--repeats"}},
      {"loop", {"--hz", "--seconds", "--no-fifo", "--load", "--spin-us"}},
      {"link", {"--baud", "--seconds"}},
      {"render", {"--worlds", "--camera", "--frames"}},
      {"rect", {"--frames", "--images", "--raw", "--seed"}},
      {"track", {"--sequence", "--frames", "--patches"}},
  };
  for (const auto& [name, flags] : subs) {
    CHECK_MESSAGE(top.out.find("  " + name + " ") != std::string::npos, name);
    const Run r = run("navbench", {name, "--help"});
    CHECK(r.code == 0);
    CHECK(r.out.find("Usage: navbench " + name) != std::string::npos);
    for (const std::string& flag : flags) CHECK_MESSAGE(r.out.find(flag + " ") != std::string::npos, name << " " << flag);
    CHECK(r.out.find("--json") != std::string::npos);
  }
}

TEST_CASE("navbench refuses bad command lines with exit status 2, naming the subcommand and flag") {
  struct Case {
    std::vector<std::string> args;
    std::string message;
  };
  const std::vector<Case> cases = {
      {{}, "navbench: which benchmark?"},
      {{"bogus"}, "navbench: The following argument was not expected: bogus"},
      {{"link", "--baud", "abc"}, "navbench link: --baud: 'abc' is not a whole number"},
      {{"link", "--baud", "5000"}, "navbench link: --baud: 5000 not in {4800,9600,19200,38400}"},
      {{"link", "--seconds", "--json"}, "navbench link: --seconds: '--json' is not a number"},
      {{"rect", "--images", "--json"}, "navbench rect: --images: needs a value, got the flag '--json'"},
      {{"loop", "--hz", "inf"}, "navbench loop: --hz: 'inf' is not in [0.01, 100000]"},
      {{"ring", "--items", "2e7x"}, "navbench ring: --items: '2e7x' is not a whole number"},
      {{"ring", "--hz"}, "navbench ring: The following argument was not expected: --hz"},
      {{"repeat", "--world", NAVD_SOURCE_DIR "/tools/nomad-sim/worlds/corridor.yaml", "--prediction-age", "0"},
       "navbench repeat: --prediction-age: '0' is not in [1, 8]"},
      {{"repeat", "--world", NAVD_SOURCE_DIR "/tools/nomad-sim/worlds/corridor.yaml", "--prediction-age", "9"},
       "navbench repeat: --prediction-age: '9' is not in [1, 8]"},
      {{"repeat", "--world", NAVD_SOURCE_DIR "/tools/nomad-sim/worlds/corridor.yaml", "--command-latency", "2"},
       "navbench repeat: --command-latency: '2' is not in [0, 1]"},
  };
  for (const Case& c : cases) {
    const Run r = run("navbench", c.args);
    INFO((c.args.empty() ? std::string("(none)") : c.args.back()) << " -> " << r.err);
    CHECK(r.code == 2);
    CHECK(r.err.find(c.message) != std::string::npos);
    CHECK(r.out.empty());
  }
}
#endif
