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

int bench_loop(const Args& args, bool json) {
  const double hz = args.number("--hz", 100);
  const double seconds = args.number("--seconds", 10);
  const bool want_fifo = !args.has("--no-fifo");
  const bool load = args.has("--load");
  const double spin_us = args.number("--spin-us", 0);
  if (hz <= 0 || hz > 100000 || seconds <= 0) {
    std::fprintf(stderr, "navbench loop: --hz must be in (0, 100000] and --seconds positive\n");
    return 2;
  }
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

}  // namespace navbench
