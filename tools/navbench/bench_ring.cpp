// navbench ring: throughput and one-way latency of rt::SpscRing beside
// boost::lockfree::spsc_queue and moodycamel::ReaderWriterQueue, with the same
// item type and capacity, producer and consumer pinned to two cores, in one run.
// Many short trials, the three queues interleaved in a rotating order after a
// warm-up, so that the machine's changing load falls on all alike; medians
// with their range, and, for ours, how often each side found the ring full or
// empty (rt::RingBlockCounter). rt/README.md reads these figures.
#include <boost/lockfree/spsc_queue.hpp>
#include <pthread.h>
#include <readerwriterqueue.h>
#include <sched.h>
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <fstream>
#include <limits>
#include <thread>
#include <vector>

#include "benches.hpp"
#include "rt/clock.hpp"
#include "rt/spsc_ring.hpp"

namespace navbench {
namespace {

using Item = uint64_t;
constexpr std::size_t kCapacity = 1024;

// Adapters give the three queues one push/pop vocabulary; occupancy() is what
// the consumer sees now (the queue's own approximate size).
template <typename Probe>
struct OursWith {
  rt::SpscRing<Item, Probe> q{kCapacity};
  bool push(Item v) { return q.try_push(v); }
  bool pop(Item& v) { return q.try_pop(v); }
  std::size_t occupancy() const { return q.size(); }
};
using Ours = OursWith<rt::NoRingProbe>;
using OursCounted = OursWith<rt::RingBlockCounter>;
struct Boost {
  boost::lockfree::spsc_queue<Item> q{kCapacity};
  bool push(Item v) { return q.push(v); }
  bool pop(Item& v) { return q.pop(v); }
  std::size_t occupancy() const { return q.read_available(); }
};
// Holds at least kCapacity items; its blocks of 512 let it hold a few more.
struct Moodycamel {
  moodycamel::ReaderWriterQueue<Item> q{kCapacity};
  bool push(Item v) { return q.try_enqueue(v); }
  bool pop(Item& v) { return q.try_dequeue(v); }
  std::size_t occupancy() const { return q.size_approx(); }
};

struct Options {
  uint64_t items = 200000;  // per trial
  int repeats = 21;
  uint64_t trips = 5000;
  bool pause = false;  // spin with the pause instruction while the queue is full or empty
  bool fifo = false;
};

// The calling thread on one CPU (or any, cpu < 0), SCHED_FIFO or normal. A
// new thread inherits its creator's policy, so the producer (the main thread)
// returns to normal scheduling on both CPUs before it starts the consumer.
void place(int cpu, bool fifo) {
  cpu_set_t set;
  CPU_ZERO(&set);
  const int cpus = static_cast<int>(std::thread::hardware_concurrency());
  for (int c = 0; c < cpus; ++c)
    if (cpu < 0 || c == cpu % cpus) CPU_SET(c, &set);
  pthread_setaffinity_np(pthread_self(), sizeof set, &set);
  sched_param param{};
  param.sched_priority = fifo ? 10 : 0;
  pthread_setschedparam(pthread_self(), fifo ? SCHED_FIFO : SCHED_OTHER, &param);
}

long context_switches() {
  rusage u{};
  getrusage(RUSAGE_THREAD, &u);
  return u.ru_nvcsw + u.ru_nivcsw;
}

inline void wait_a_little(bool pause) {
#if defined(__x86_64__) || defined(__i386__)
  if (pause) __builtin_ia32_pause();
#else
  (void)pause;
#endif
}

struct Trial {
  double items_per_s = 0;
  double occupancy = 0;       // mean of the consumer's samples, one per 1024 items
  double switches = 0;        // context switches of both threads during the trial
  double producer_blocked = std::numeric_limits<double>::quiet_NaN();  // per item; ours counted only
  double consumer_blocked = std::numeric_limits<double>::quiet_NaN();
};

template <typename Q>
Trial throughput(const Options& opt) {
  auto q = std::make_unique<Q>();
  const uint64_t items = opt.items;
  std::atomic<int> stage{0};
  long consumer_switches = 0;
  double occupancy_sum = 0;
  uint64_t samples = 0;
  place(-1, false);
  std::thread consumer([&] {
    place(1, opt.fifo);
    const long s0 = context_switches();
    stage = 1;
    while (stage.load() != 2) {
    }
    Item v = 0;
    uint64_t expect = 0;
    while (expect < items) {
      if (!q->pop(v)) {
        wait_a_little(opt.pause);
        continue;
      }
      if (v != expect) std::abort();
      if ((++expect & 1023) == 0) {
        occupancy_sum += static_cast<double>(q->occupancy());
        ++samples;
      }
    }
    consumer_switches = context_switches() - s0;
  });
  place(0, opt.fifo);
  while (stage.load() != 1) {
  }
  const long s0 = context_switches();
  stage = 2;
  const int64_t t0 = rt::now_ns();
  for (uint64_t i = 0; i < items; ++i)
    while (!q->push(i)) wait_a_little(opt.pause);
  consumer.join();
  const int64_t t1 = rt::now_ns();
  const long producer_switches = context_switches() - s0;
  place(-1, false);
  Trial t;
  t.items_per_s = static_cast<double>(items) / (static_cast<double>(t1 - t0) / rt::kNsPerSec);
  t.occupancy = samples > 0 ? occupancy_sum / static_cast<double>(samples) : std::nan("");
  t.switches = static_cast<double>(producer_switches + consumer_switches);
  if constexpr (std::is_same_v<Q, OursCounted>) {
    const double n = static_cast<double>(items);
    t.producer_blocked = static_cast<double>(q->q.producer_probe().blocked_calls) / n;
    t.consumer_blocked = static_cast<double>(q->q.consumer_probe().blocked_calls) / n;
  }
  return t;
}

// Round trip through two queues, halved: one-way latency without clock skew.
template <typename Q>
double one_way_ns(const Options& opt) {
  auto there = std::make_unique<Q>();
  auto back = std::make_unique<Q>();
  const uint64_t trips = opt.trips;
  std::atomic<bool> ready{false};
  place(-1, false);
  std::thread echo([&] {
    place(1, opt.fifo);
    ready = true;
    Item v = 0;
    for (uint64_t i = 0; i < trips; ++i) {
      while (!there->pop(v)) wait_a_little(opt.pause);
      while (!back->push(v)) wait_a_little(opt.pause);
    }
  });
  place(0, opt.fifo);
  while (!ready.load()) {
  }
  const int64_t t0 = rt::now_ns();
  Item v = 0;
  for (uint64_t i = 0; i < trips; ++i) {
    while (!there->push(i)) wait_a_little(opt.pause);
    while (!back->pop(v)) wait_a_little(opt.pause);
  }
  const int64_t t1 = rt::now_ns();
  echo.join();
  place(-1, false);
  return static_cast<double>(t1 - t0) / static_cast<double>(trips) / 2.0;
}

struct Series {
  std::vector<double> items_per_s, occupancy, switches, one_way_ns;
  std::vector<double> producer_blocked, consumer_blocked;
  void add(const Trial& t) {
    items_per_s.push_back(t.items_per_s);
    occupancy.push_back(t.occupancy);
    switches.push_back(t.switches);
    producer_blocked.push_back(t.producer_blocked);
    consumer_blocked.push_back(t.consumer_blocked);
  }
};

double median(const std::vector<double>& v) { return percentile(v, 0.5); }
double lowest(const std::vector<double>& v) { return percentile(v, 0.0); }
double highest(const std::vector<double>& v) { return percentile(v, 1.0); }

std::vector<double> ratios(const std::vector<double>& a, const std::vector<double>& b) {
  std::vector<double> r;
  for (std::size_t i = 0; i < a.size() && i < b.size(); ++i) r.push_back(a[i] / b[i]);
  return r;
}

double load_average() {
  std::ifstream f("/proc/loadavg");
  double one = std::nan("");
  f >> one;
  return one;
}

int run(const Options& opt, bool json) {
  // With --fifo a bug that left both threads spinning would hold both CPUs;
  // the kernel's real-time throttling leaves others 5%, this ends the run.
  if (opt.fifo) alarm(600);
  const double load_before = load_average();
  enum { kOurs, kBoost, kMoodycamel, kOursCounted, kQueues };
  std::array<Series, kQueues> s;
  auto trial = [&](int which, bool keep) {
    Trial t;
    switch (which) {
      case kOurs: t = throughput<Ours>(opt); break;
      case kBoost: t = throughput<Boost>(opt); break;
      case kMoodycamel: t = throughput<Moodycamel>(opt); break;
      default: t = throughput<OursCounted>(opt); break;
    }
    if (keep) s[static_cast<std::size_t>(which)].add(t);
  };
  for (int w = 0; w < kQueues; ++w) trial(w, false);  // warm-up: pages, caches, CPU clocks
  for (int r = 0; r < opt.repeats; ++r)
    for (int k = 0; k < kQueues; ++k) trial((r + k) % kQueues, true);  // a rotating order
  for (int r = 0; r < opt.repeats; ++r) {
    s[kOurs].one_way_ns.push_back(one_way_ns<Ours>(opt));
    s[kBoost].one_way_ns.push_back(one_way_ns<Boost>(opt));
    s[kMoodycamel].one_way_ns.push_back(one_way_ns<Moodycamel>(opt));
  }
  const double load_after = load_average();

  Report rep("ring: SPSC queue, uint64_t items, capacity 1024, producer on CPU 0, consumer on CPU 1, " +
             std::to_string(opt.repeats) + " trials of " + std::to_string(opt.items) + " items each, " +
             (opt.pause ? "pause" : "tight") + " spin, " + (opt.fifo ? "SCHED_FIFO" : "normal scheduling") +
             " (medians, [min..max])");
  const char* names[] = {"ours", "boost", "moodycamel", "ours_counted"};
  for (int w = 0; w < kQueues; ++w) {
    const Series& q = s[static_cast<std::size_t>(w)];
    const std::string n = names[w];
    rep.add(n + "_items_per_s", median(q.items_per_s), "items/s");
    rep.add(n + "_items_per_s_min", lowest(q.items_per_s), "items/s");
    rep.add(n + "_items_per_s_max", highest(q.items_per_s), "items/s");
    rep.add(n + "_occupancy", median(q.occupancy), "items");
    rep.add(n + "_switches_per_trial", median(q.switches));
  }
  const auto vs_boost = ratios(s[kOurs].items_per_s, s[kBoost].items_per_s);
  const auto vs_mc = ratios(s[kOurs].items_per_s, s[kMoodycamel].items_per_s);
  const double best_peer = std::max(median(s[kBoost].items_per_s), median(s[kMoodycamel].items_per_s));
  rep.add("ours_vs_best_peer", median(s[kOurs].items_per_s) / best_peer, "x");
  // Ratios within each repeat (the trials next to each other), then their median and range.
  rep.add("ours_vs_boost", median(vs_boost), "x");
  rep.add("ours_vs_boost_min", lowest(vs_boost), "x");
  rep.add("ours_vs_boost_max", highest(vs_boost), "x");
  rep.add("ours_vs_moodycamel", median(vs_mc), "x");
  rep.add("ours_vs_moodycamel_min", lowest(vs_mc), "x");
  rep.add("ours_vs_moodycamel_max", highest(vs_mc), "x");
  const Series& c = s[kOursCounted];
  // Calls that found the ring full (producer) or empty (consumer), per item
  // passed: the waiting side's polls, each one a read of a slot the other
  // side is about to write or has just written.
  rep.add("ours_producer_blocked_per_item", median(c.producer_blocked));
  rep.add("ours_consumer_blocked_per_item", median(c.consumer_blocked));
  rep.add("ours_one_way_ns", median(s[kOurs].one_way_ns), "ns");
  rep.add("boost_one_way_ns", median(s[kBoost].one_way_ns), "ns");
  rep.add("moodycamel_one_way_ns", median(s[kMoodycamel].one_way_ns), "ns");
  rep.add("items", static_cast<double>(opt.items));
  rep.add("repeats", static_cast<double>(opt.repeats));
  rep.add("spin", opt.pause ? "pause" : "tight");
  rep.add_bool("fifo", opt.fifo);
  rep.add("load_1min_before", load_before);
  rep.add("load_1min_after", load_after);
  rep.add("cpus", static_cast<double>(std::thread::hardware_concurrency()));
  rep.note("ours_counted: ours with rt::RingBlockCounter, timed apart; blocked calls per item are its medians");
  rep.print(json);
  return 0;
}

}  // namespace

Runner add_ring(CLI::App& sub) {
  auto opt = std::make_shared<Options>();
  sub.add_option("--items", opt->items, "items per trial (default 200000)")->check(tools::whole_in(1, 100000000000));
  sub.add_option("--repeats", opt->repeats, "trials per queue; the median is reported (default 21)")
      ->check(tools::whole_in(1, 1000));
  sub.add_option("--trips", opt->trips, "round trips per latency measurement (default 5000)")
      ->check(tools::whole_in(1, 100000000));
  sub.add_flag("--pause", opt->pause, "spin with the pause instruction while a queue is full or empty (all queues)");
  sub.add_flag("--fifo", opt->fifo,
               "run both threads SCHED_FIFO (needs CAP_SYS_NICE): the builds of others do not preempt them");
  return [opt](bool json) { return run(*opt, json); };
}

}  // namespace navbench
