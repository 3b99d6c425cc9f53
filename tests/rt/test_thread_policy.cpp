// Thread policy: the name, CPU and SCHED_FIFO a thread asks for, and the
// fallback when the system refuses (the thread keeps running with normal
// scheduling, one warning for the process). Run as root a valid request may
// be granted: those checks accept either outcome but require that what is
// reported matches what the kernel says.
#include <doctest/doctest.h>

#include <pthread.h>
#include <sched.h>

#include <atomic>
#include <cstring>
#include <string>
#include <thread>
#include <vector>

#include "rt/thread_policy.hpp"

namespace {

struct Observed {
  rt::PolicyOutcome outcome;
  std::string name;
  int sched_policy = -1;
  int sched_priority = -1;
  bool affinity_unchanged = false;
  bool ran_after = false;
};

// Applies `policy` on a fresh thread and reports what the kernel then says
// about that thread, and whether it went on running.
Observed apply_on_thread(const rt::ThreadPolicy& policy) {
  Observed o;
  std::thread t([&] {
    const pthread_t self = pthread_self();
    cpu_set_t before;
    CPU_ZERO(&before);
    pthread_getaffinity_np(self, sizeof(before), &before);
    o.outcome = rt::apply_thread_policy(policy);
    char name[16] = {};
    pthread_getname_np(self, name, sizeof(name));
    o.name = name;
    sched_param param{};
    pthread_getschedparam(self, &o.sched_policy, &param);
    o.sched_priority = param.sched_priority;
    cpu_set_t after;
    CPU_ZERO(&after);
    pthread_getaffinity_np(self, sizeof(after), &after);
    o.affinity_unchanged = CPU_EQUAL(&before, &after);
    // Drop back to normal scheduling before doing work, in case FIFO was granted.
    sched_param normal{};
    pthread_setschedparam(self, SCHED_OTHER, &normal);
    volatile int work = 0;
    for (int i = 0; i < 1000; ++i) work = work + i;
    o.ran_after = work == 499500;
  });
  t.join();
  return o;
}

}  // namespace

TEST_CASE("the thread name is applied and cut to the kernel's 15 characters") {
  const Observed o = apply_on_thread({"navd-a-very-long-name", -1, 0});
  CHECK(o.outcome.named);
  CHECK(o.name == "navd-a-very-lon");
  CHECK(o.outcome.warning.empty());
  CHECK_FALSE(o.outcome.pinned);
  CHECK_FALSE(o.outcome.fifo);
}

TEST_CASE("a CPU that does not exist is refused with a warning, and the thread runs on unpinned") {
  for (int cpu : {CPU_SETSIZE - 1, CPU_SETSIZE, CPU_SETSIZE + 5000}) {
    CAPTURE(cpu);
    const Observed o = apply_on_thread({"navd-test", cpu, 0});
    CHECK_FALSE(o.outcome.pinned);
    CHECK(o.outcome.warning.find("cannot pin to CPU " + std::to_string(cpu)) != std::string::npos);
    CHECK(o.affinity_unchanged);
    CHECK(o.ran_after);
  }
}

TEST_CASE("an impossible SCHED_FIFO priority is refused with a warning, and the thread runs on with normal scheduling") {
  const Observed o = apply_on_thread({"navd-test", -1, sched_get_priority_max(SCHED_FIFO) + 1});
  CHECK_FALSE(o.outcome.fifo);
  CHECK(o.outcome.warning.find("SCHED_FIFO priority " + std::to_string(sched_get_priority_max(SCHED_FIFO) + 1) +
                               " refused") != std::string::npos);
  CHECK(o.outcome.warning.find("normal scheduling") != std::string::npos);
  CHECK(o.sched_policy == SCHED_OTHER);
  CHECK(o.ran_after);
}

TEST_CASE("a valid request is either granted or refused, and the outcome says which truthfully") {
  const Observed o = apply_on_thread({"navd-test", 0, 1});
  if (o.outcome.fifo) {
    MESSAGE("SCHED_FIFO granted (privileged)");
    CHECK(o.sched_policy == SCHED_FIFO);
    CHECK(o.sched_priority == 1);
  } else {
    MESSAGE("SCHED_FIFO refused: " << o.outcome.warning);
    CHECK(o.sched_policy == SCHED_OTHER);
    CHECK(o.outcome.warning.find("SCHED_FIFO priority 1 refused") != std::string::npos);
  }
  CHECK(o.outcome.warning.empty() == (o.outcome.fifo && o.outcome.pinned));
  CHECK(o.ran_after);
}

TEST_CASE("many refused threads make one warning for the process") {
  // The only caller of first_rt_warning() in this binary.
  std::atomic<int> warnings{0};
  std::vector<std::thread> threads;
  for (int i = 0; i < 8; ++i) {
    threads.emplace_back([&] {
      const rt::PolicyOutcome out = rt::apply_thread_policy({"navd-test", CPU_SETSIZE, 0});
      if (!out.warning.empty() && rt::first_rt_warning()) ++warnings;
    });
  }
  for (auto& t : threads) t.join();
  CHECK(warnings == 1);
  CHECK_FALSE(rt::first_rt_warning());
}
