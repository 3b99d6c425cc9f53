// navbench link: exchanges per second between our Nomad 200 driver and
// nomad-sim over a real pty at an emulated line rate, beside the limit the
// line rate allows for the same bytes, with command latency percentiles.
#include <unistd.h>

#include <algorithm>
#include <csignal>
#include <filesystem>
#include <vector>

#include "benches.hpp"
#include "child_process.hpp"
#include "fio/nomad_driver.hpp"
#include "rt/clock.hpp"
#include "rt/loop_stats.hpp"

namespace navbench {
namespace {

std::string sibling(const std::string& name) {
  return (std::filesystem::read_symlink("/proc/self/exe").parent_path() / name).string();
}

struct Options {
  int baud = 9600;
  double seconds = 5;
};

int run(const Options& opt, bool json) {
  const auto& [baud, seconds] = opt;
  tools::ChildProcess sim(sibling("nomad-sim"), {"--baud", std::to_string(baud)});
  const std::string line = sim.read_line(5000);
  if (line.rfind("pty: ", 0) != 0) {
    std::fprintf(stderr, "navbench link: nomad-sim did not start: %s\n", sim.err().c_str());
    return 1;
  }
  fio::DriverConfig cfg;
  cfg.baud = baud;
  fio::NomadDriver drv(cfg);
  if (auto st = drv.connect(line.substr(5)); !st) {
    std::fprintf(stderr, "navbench link: %s\n", st.error().message.c_str());
    return 1;
  }
  const auto before = drv.counters();
  // Back-to-back velocity commands, as the servo thread sends them.
  std::vector<int64_t> latency;
  const int64_t start = rt::now_ns();
  const int64_t end = start + static_cast<int64_t>(seconds * rt::kNsPerSec);
  while (rt::now_ns() < end) {
    const int64_t t0 = rt::now_ns();
    if (drv.drive(0.0, 0.0, 0.0, t0) == fio::LinkStatus::Ok) latency.push_back(rt::now_ns() - t0);
  }
  const double elapsed = static_cast<double>(rt::now_ns() - start) / rt::kNsPerSec;
  const auto& c = drv.counters();
  sim.signal(SIGTERM);
  sim.wait(3000);

  // Bytes one exchange puts on the wire: the vm frame and its state reply.
  uint8_t frame[fio::nomad::kMaxFrame];
  const std::size_t cmd_bytes = fio::nomad::encode(fio::nomad::vm(0, 0, 0), frame);
  const std::size_t reply_bytes =
      fio::nomad::encode(fio::nomad::state_packet(fio::nomad::kVm, fio::nomad::State{}, cfg.mask), frame);
  const double wire_s = static_cast<double>(cmd_bytes + reply_bytes) * 10.0 / baud;
  std::sort(latency.begin(), latency.end());
  auto pct = [&](double q) {
    return latency.empty() ? 0.0 : latency[static_cast<std::size_t>(q * static_cast<double>(latency.size() - 1))] / 1e6;
  };
  const double rate = static_cast<double>(latency.size()) / elapsed;
  Report rep("link: driver <-> nomad-sim over a pty at " + std::to_string(baud) + " baud, " +
             std::to_string(cmd_bytes) + "-byte vm + " + std::to_string(reply_bytes) + "-byte state per exchange");
  rep.add("exchanges_per_s", rate, "/s");
  rep.add("line_limit_per_s", 1.0 / wire_s, "/s");
  rep.add("fraction_of_line_limit", rate * wire_s);
  rep.add("p50_ms", pct(0.50), "ms");
  rep.add("p99_ms", pct(0.99), "ms");
  rep.add("max_ms", latency.empty() ? 0.0 : latency.back() / 1e6, "ms");
  rep.add("transmission_ms", wire_s * 1e3, "ms");
  rep.add("p99_vs_transmission", pct(0.99) / (wire_s * 1e3), "x");
  rep.add("bad_frames", static_cast<double>(c.rejected_frames - before.rejected_frames + c.unexpected_replies -
                                            before.unexpected_replies));
  rep.add("timeouts", static_cast<double>(c.timeouts - before.timeouts));
  rep.add("exchanges", static_cast<double>(latency.size()));
  rep.add("baud", baud);
  rep.print(json);
  return 0;
}

}  // namespace

Runner add_link(CLI::App& sub) {
  auto opt = std::make_shared<Options>();
  sub.add_option("--baud", opt->baud, "line rate: 4800, 9600, 19200 or 38400 (default 9600)")
      ->check(tools::whole_in(4800, 38400).description(""))
      ->check(CLI::IsMember({4800, 9600, 19200, 38400}));
  sub.add_option("--seconds", opt->seconds, "how long (default 5)")->check(tools::real_in(0.1, 3600));
  return [opt](bool json) { return run(*opt, json); };
}

}  // namespace navbench
