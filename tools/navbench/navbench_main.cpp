// navbench: performance targets measured against peers in the same run. One
// subcommand per benchmark; a human table by default, one JSON object with
// --json. Logs go to stderr so stdout stays machine-readable.
#include <cstdio>
#include <cstring>
#include <functional>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include "benches.hpp"

namespace {

struct Subcommand {
  std::function<int(const tools::Args&, bool)> run;
  std::vector<std::string> flags;
  const char* help;
};

const std::map<std::string, Subcommand>& subcommands() {
  static const std::map<std::string, Subcommand> table = {
      {"track", {navbench::bench_track, {"--sequence", "--frames", "--patches"},
                 "SSD patch tracker beside ViSP's SSD inverse-compositional tracker and OpenCV LK, same patches\n"
                 "      and frames: rendered (ground truth), and --sequence DIR (forward-backward)\n"
                 "      [--frames N (60)] [--patches N (20)]"}},
      {"ring", {navbench::bench_ring, {"--items", "--repeats"},
                "SPSC ring throughput and one-way latency beside boost::lockfree and moodycamel\n"
                "      [--items N (2e7)] [--repeats R (5)]"}},
      {"loop", {navbench::bench_loop, {"--hz", "--seconds", "--no-fifo", "--load", "--spin-us"},
                "periodic-loop wake latency (cyclictest-style)\n"
                "      [--hz H (100)] [--seconds S (10)] [--no-fifo] [--load] [--spin-us U (0)]"}},
      {"link", {navbench::bench_link, {"--baud", "--seconds"},
                "Nomad 200 link: driver <-> nomad-sim exchanges/s vs the line-rate limit, latency\n"
                "      [--baud B (9600)] [--seconds S (5)]"}},
      {"render", {navbench::bench_render, {"--worlds", "--camera", "--frames"},
                  "nomad-sim renderer frames/s at 640x480 on one core, grey and colour\n"
                  "      [--worlds DIR] [--camera FILE] [--frames N (300 per world)]"}},
      {"rect", {navbench::bench_rect, {"--frames", "--images", "--raw", "--seed"},
                "rectangle finder: time and recall on rendered frames with ground truth, whole image and\n"
                "      windowed, beside OpenCV squares and the paper  [--frames N (20 per world)] [--images PATH...]\n"
                "      [--raw: without the camera calibration] [--seed N: another labelled set]"}},
  };
  return table;
}

void usage(FILE* to) {
  std::fprintf(to, "usage: navbench SUBCOMMAND [flags] [--json]\n\nsubcommands:\n");
  for (const auto& [name, sub] : subcommands()) std::fprintf(to, "  %-6s %s\n", name.c_str(), sub.help);
  std::fprintf(to, "\n--json prints one JSON object on stdout instead of the table.\n");
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2 || !std::strcmp(argv[1], "--help") || !std::strcmp(argv[1], "-h")) {
    usage(argc < 2 ? stderr : stdout);
    return argc < 2 ? 2 : 0;
  }
  const auto it = subcommands().find(argv[1]);
  if (it == subcommands().end()) {
    std::fprintf(stderr, "navbench: unknown subcommand '%s'\n", argv[1]);
    usage(stderr);
    return 2;
  }
  tools::Args args(argc, argv, 2);
  if (args.has("--help")) {
    std::printf("navbench %s: %s\n", it->first.c_str(), it->second.help);
    return 0;
  }
  std::vector<std::string> known = it->second.flags;
  known.push_back("--json");
  if (const std::string bad = args.unknown(known); !bad.empty()) {
    std::fprintf(stderr, "navbench %s: unknown flag '%s' (see navbench %s --help)\n", argv[1], bad.c_str(), argv[1]);
    return 2;
  }
  try {
    return it->second.run(args, args.has("--json"));
  } catch (const std::exception& e) {
    std::fprintf(stderr, "navbench %s: %s\n", argv[1], e.what());
    return 2;
  }
}
