// navbench loop: wake latency of rt::PeriodicLoop at a given rate, with
// SCHED_FIFO when permitted (--no-fifo to compare), optionally with a CPU hog
// on every core (--load), measured as cyclictest does.
#include <atomic>
#include <thread>
#include <vector>

#include "benches.hpp"
#include "rt/clock.hpp"
#include "rt/periodic_loop.hpp"
#include "rt/thread_policy.hpp"

namespace navbench {
namespace {

struct Options {
  double hz = 100, seconds = 10, spin_us = 0;
  bool no_fifo = false, load = false;
};

int run(const Options& opt, bool json) {
  const auto& [hz, seconds, spin_us, no_fifo, load] = opt;
  const bool want_fifo = !no_fifo;
  std::atomic<bool> stop_hogs{false};
  std::vector<std::thread> hogs;
  if (load) {
    // One spinning, memory-touching hog per CPU at normal priority.
    const unsigned n = std::max(1u, std::thread::hardware_concurrency());
    for (unsigned c = 0; c < n; ++c)
      hogs.emplace_back([&, c] {
        rt::apply_thread_policy({"hog", static_cast<int>(c), 0});
        std::vector<uint64_t> buf(1 << 20);
        uint64_t i = 0;
        while (!stop_hogs.load(std::memory_order_relaxed)) {
          buf[(i * 4099) & (buf.size() - 1)] += i;
          ++i;
        }
      });
  }
  rt::PolicyOutcome policy;
  rt::LoopStats stats;
  std::thread loop_thread([&] {
    policy = rt::apply_thread_policy({"bench-loop", static_cast<int>(1 % std::max(1u, std::thread::hardware_concurrency())),
                                      want_fifo ? 80 : 0});
    rt::PeriodicLoop loop(static_cast<int64_t>(rt::kNsPerSec / hz), 10, static_cast<int64_t>(spin_us * rt::kNsPerUs));
    std::atomic<bool> stop{false};
    const int64_t end = rt::now_ns() + static_cast<int64_t>(seconds * rt::kNsPerSec);
    loop.run(stop, [&](int64_t deadline) {
      if (deadline >= end) stop = true;
    });
    stats = loop.stats();
  });
  loop_thread.join();
  stop_hogs = true;
  for (auto& h : hogs) h.join();

  Report rep("loop: " + std::to_string(static_cast<int>(hz)) + " Hz for " + std::to_string(seconds) + " s" +
             (load ? ", CPU hog on every core" : ", idle") + (policy.fifo ? ", SCHED_FIFO 80" : ", normal scheduling") +
             (spin_us > 0 ? ", spinning the last " + std::to_string(static_cast<int>(spin_us)) + " us" : ""));
  rep.add("p50_us", stats.wake_p50_ns / 1e3, "us");
  rep.add("p99_us", stats.wake_p99_ns / 1e3, "us");
  rep.add("max_us", stats.wake.max_ns / 1e3, "us");
  rep.add("mean_us", stats.wake.mean_ns / 1e3, "us");
  rep.add("min_us", stats.wake.min_ns / 1e3, "us");
  rep.add("cycles", static_cast<double>(stats.cycles));
  rep.add("overruns", static_cast<double>(stats.overruns));
  rep.add("missed_periods", static_cast<double>(stats.missed_periods));
  rep.add_bool("fifo", policy.fifo);
  rep.add_bool("load", load);
  rep.add("spin_us", spin_us, "us");
  if (!policy.warning.empty()) rep.note("note: " + policy.warning);
  rep.print(json);
  return 0;
}

}  // namespace

Runner add_loop(CLI::App& sub) {
  auto opt = std::make_shared<Options>();
  sub.add_option("--hz", opt->hz, "loop rate (default 100)")->check(tools::real_in(0.01, 100000));
  sub.add_option("--seconds", opt->seconds, "how long (default 10)")->check(tools::real_in(0.01, 86400));
  sub.add_flag("--no-fifo", opt->no_fifo, "normal scheduling instead of SCHED_FIFO 80");
  sub.add_flag("--load", opt->load, "a CPU hog on every core");
  sub.add_option("--spin-us", opt->spin_us, "spin the last U us before each deadline (default 0)")
      ->check(tools::real_in(0, 1e6));
  return [opt](bool json) { return run(*opt, json); };
}

}  // namespace navbench
