// How a real-time thread asks for its name, CPU and SCHED_FIFO priority, and
// how the process locks its memory. Where the system does not permit it
// (no CAP_SYS_NICE, RLIMIT_RTPRIO 0, a container), the thread runs with
// normal scheduling and the process logs one clear warning, not one per thread.
#pragma once

#include <string>

namespace rt {

struct ThreadPolicy {
  std::string name;       // at most 15 characters are kept (kernel limit)
  int cpu = -1;           // -1: any CPU
  int fifo_priority = 0;  // 0: normal scheduling; 1..99: SCHED_FIFO
};

struct PolicyOutcome {
  bool named = false;
  bool pinned = false;
  bool fifo = false;
  std::string warning;  // empty when everything asked for was granted
};

// Applies the policy to the calling thread.
PolicyOutcome apply_thread_policy(const ThreadPolicy& policy);

// mlockall(MCL_CURRENT | MCL_FUTURE); empty string on success.
std::string lock_memory();

// True the first time it is called in the process: lets callers print the
// "no real-time scheduling" warning once.
bool first_rt_warning();

}  // namespace rt
