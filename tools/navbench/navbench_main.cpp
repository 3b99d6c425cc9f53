// navbench: performance targets measured against peers in the same run. One
// subcommand per benchmark; a human table by default, one JSON object with
// --json. Logs go to stderr so stdout stays machine-readable.
#include <exception>
#include <string>
#include <utility>
#include <vector>

#include "benches.hpp"

namespace {

struct Subcommand {
  const char* name;
  const char* help;
  navbench::Runner (*add)(CLI::App&);
};

constexpr Subcommand kSubcommands[] = {
    {"ring", "SPSC ring throughput and one-way latency beside boost::lockfree and\nmoodycamel", navbench::add_ring},
    {"loop", "periodic-loop wake latency (cyclictest-style)", navbench::add_loop},
    {"link", "Nomad 200 link: driver <-> nomad-sim exchanges/s vs the line-rate limit,\nlatency", navbench::add_link},
    {"render", "nomad-sim renderer frames/s at 640x480 on one core, grey and colour", navbench::add_render},
    {"rect",
     "rectangle finder: time and recall on rendered frames with ground truth,\n"
     "whole image and windowed, beside OpenCV squares and the paper;\ndetections in --images",
     navbench::add_rect},
    {"track",
     "SSD patch tracker beside ViSP's SSD inverse-compositional tracker and\n"
     "OpenCV LK, same patches and frames: rendered (ground truth), and\n--sequence DIR (forward-backward)",
     navbench::add_track},
    {"map",
     "map store: bytes per key scene and per metre of each world's taught\n"
     "route, journal push-to-durable latency, opening a synthetic 1 km map",
     navbench::add_map},
    {"predict",
     "planar-motion predictor on the paper's protocol in the simulator (SSD\n"
     "features on rendered frames) beside the paper and its four-point method;\n"
     "--points FILE: predictions from given observations",
     navbench::add_predict},
    {"repeat",
     "the closed loop in simulation: a world's route taught with the guide, then\n"
     "repeated to every place from perturbed starts (faults on even seeds);\n"
     "final error against the taught truth, handoffs, blocking; --plot OUT.png",
     navbench::add_repeat},
    {"step",
     "the whole tracking-loop step (every tracker, scene update, servo error)\n"
     "on rendered frames while teaching and repeating a route, p50/p99 against\n"
     "the camera period, one core",
     navbench::add_step},
};

}  // namespace

int main(int argc, char** argv) {
  CLI::App app("navbench: performance targets measured against peers in the same run.\nA table by default; with "
               "--json one JSON object on stdout (logs go to stderr).",
               "navbench");
  bool json = false;
  std::vector<std::pair<CLI::App*, navbench::Runner>> runs;
  for (const Subcommand& s : kSubcommands) {
    CLI::App* sub = app.add_subcommand(s.name, s.help);
    sub->add_flag("--json", json, "print one JSON object on stdout instead of the table");
    runs.emplace_back(sub, s.add(*sub));
  }
  if (auto code = tools::parse(app, argc, argv)) return *code;
  for (const auto& [sub, run] : runs) {
    if (!sub->parsed()) continue;
    try {
      return run(json);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "navbench %s: %s\n", sub->get_name().c_str(), e.what());
      return 2;
    }
  }
  std::fprintf(stderr, "navbench: which benchmark? (see navbench --help)\n");
  return 2;
}
