// navbench ring: throughput and one-way latency of rt::SpscRing beside
// boost::lockfree::spsc_queue and moodycamel::ReaderWriterQueue, with the same
// item type and capacity, producer and consumer pinned to two cores, in one run.
#include <boost/lockfree/spsc_queue.hpp>
#include <readerwriterqueue.h>

#include <algorithm>
#include <atomic>
#include <thread>
#include <vector>

#include "benches.hpp"
#include "rt/clock.hpp"
#include "rt/spsc_ring.hpp"
#include "rt/thread_policy.hpp"

namespace navbench {
namespace {

using Item = uint64_t;
constexpr std::size_t kCapacity = 1024;

// Adapters give the three queues one push/pop vocabulary.
struct Ours {
  rt::SpscRing<Item> q{kCapacity};
  bool push(Item v) { return q.try_push(v); }
  bool pop(Item& v) { return q.try_pop(v); }
};
struct Boost {
  boost::lockfree::spsc_queue<Item> q{kCapacity};
  bool push(Item v) { return q.push(v); }
  bool pop(Item& v) { return q.pop(v); }
};
struct Moodycamel {
  moodycamel::ReaderWriterQueue<Item> q{kCapacity};
  bool push(Item v) { return q.try_enqueue(v); }
  bool pop(Item& v) { return q.try_dequeue(v); }
};

void pin(int cpu) { rt::apply_thread_policy({"", cpu % static_cast<int>(std::thread::hardware_concurrency()), 0}); }

template <typename Q>
double throughput(uint64_t items) {
  auto q = std::make_unique<Q>();
  std::atomic<bool> go{false};
  std::thread consumer([&] {
    pin(1);
    Item v = 0;
    uint64_t expect = 0;
    go = true;
    while (expect < items) {
      if (q->pop(v)) {
        if (v != expect) std::abort();
        ++expect;
      }
    }
  });
  pin(0);
  while (!go) {
  }
  const int64_t t0 = rt::now_ns();
  for (uint64_t i = 0; i < items; ++i)
    while (!q->push(i)) {
    }
  consumer.join();
  const int64_t t1 = rt::now_ns();
  return static_cast<double>(items) / (static_cast<double>(t1 - t0) / rt::kNsPerSec);
}

// Round trip through two queues, halved: one-way latency without clock skew.
template <typename Q>
double one_way_ns(uint64_t trips) {
  auto there = std::make_unique<Q>();
  auto back = std::make_unique<Q>();
  std::thread echo([&] {
    pin(1);
    Item v = 0;
    for (uint64_t i = 0; i < trips; ++i) {
      while (!there->pop(v)) {
      }
      while (!back->push(v)) {
      }
    }
  });
  pin(0);
  const int64_t t0 = rt::now_ns();
  Item v = 0;
  for (uint64_t i = 0; i < trips; ++i) {
    while (!there->push(i)) {
    }
    while (!back->pop(v)) {
    }
  }
  const int64_t t1 = rt::now_ns();
  echo.join();
  return static_cast<double>(t1 - t0) / static_cast<double>(trips) / 2.0;
}

template <typename Q>
std::pair<double, double> measure(uint64_t items, uint64_t trips, int repeats) {
  std::vector<double> tp, lat;
  for (int r = 0; r < repeats; ++r) {
    tp.push_back(throughput<Q>(items));
    lat.push_back(one_way_ns<Q>(trips));
  }
  std::sort(tp.begin(), tp.end());
  std::sort(lat.begin(), lat.end());
  return {tp[tp.size() / 2], lat[lat.size() / 2]};
}

struct Options {
  uint64_t items = 20000000;
  int repeats = 5;
};

int run(const Options& opt, bool json) {
  const auto& [items, repeats] = opt;
  const uint64_t trips = 200000;
  // Interleave the peers within each repeat so drifts in machine load hit all alike.
  std::vector<double> o_tp, b_tp, m_tp, o_l, b_l, m_l;
  for (int r = 0; r < repeats; ++r) {
    auto o = measure<Ours>(items, trips, 1);
    auto b = measure<Boost>(items, trips, 1);
    auto m = measure<Moodycamel>(items, trips, 1);
    o_tp.push_back(o.first), o_l.push_back(o.second);
    b_tp.push_back(b.first), b_l.push_back(b.second);
    m_tp.push_back(m.first), m_l.push_back(m.second);
  }
  auto median = [](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v[v.size() / 2];
  };
  Report rep("ring: SPSC queue, uint64_t items, capacity 1024, producer on CPU 0, consumer on CPU 1 (median of " +
             std::to_string(repeats) + ")");
  const double ours = median(o_tp), boost_tp = median(b_tp), mc = median(m_tp);
  rep.add("ours_items_per_s", ours, "items/s");
  rep.add("boost_items_per_s", boost_tp, "items/s");
  rep.add("moodycamel_items_per_s", mc, "items/s");
  rep.add("ours_vs_best_peer", ours / std::max(boost_tp, mc), "x");
  rep.add("ours_one_way_ns", median(o_l), "ns");
  rep.add("boost_one_way_ns", median(b_l), "ns");
  rep.add("moodycamel_one_way_ns", median(m_l), "ns");
  rep.add("items", static_cast<double>(items));
  rep.add("cpus", static_cast<double>(std::thread::hardware_concurrency()));
  rep.print(json);
  return 0;
}

}  // namespace

Runner add_ring(CLI::App& sub) {
  auto opt = std::make_shared<Options>();
  sub.add_option("--items", opt->items, "items per measurement (default 20000000)")->check(tools::whole_in(1, 100000000000));
  sub.add_option("--repeats", opt->repeats, "measurements; the median is reported (default 5)")->check(tools::whole_in(1, 1000));
  return [opt](bool json) { return run(*opt, json); };
}

}  // namespace navbench
