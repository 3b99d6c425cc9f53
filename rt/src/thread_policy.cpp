// Thread policy: see rt/thread_policy.hpp. pthread_* calls return the error
// number (they do not set errno); mlockall and sched_* set errno.
#include "rt/thread_policy.hpp"

#include <pthread.h>
#include <sched.h>
#include <sys/mman.h>

#include <atomic>
#include <cerrno>
#include <cstring>

namespace rt {

PolicyOutcome apply_thread_policy(const ThreadPolicy& policy) {
  PolicyOutcome out;
  const pthread_t self = pthread_self();
  if (!policy.name.empty()) {
    const std::string name = policy.name.substr(0, 15);
    out.named = pthread_setname_np(self, name.c_str()) == 0;
  }
  if (policy.cpu >= 0) {
    // glibc's CPU_SET ignores a CPU beyond the set; the empty set is then refused.
    cpu_set_t set;
    CPU_ZERO(&set);
    CPU_SET(policy.cpu, &set);
    const int rc = pthread_setaffinity_np(self, sizeof(set), &set);
    out.pinned = rc == 0;
    if (rc != 0) out.warning += "cannot pin to CPU " + std::to_string(policy.cpu) + ": " + std::strerror(rc) + "; ";
  }
  if (policy.fifo_priority > 0) {
    sched_param param{};
    param.sched_priority = policy.fifo_priority;
    const int rc = pthread_setschedparam(self, SCHED_FIFO, &param);
    out.fifo = rc == 0;
    if (rc != 0) {
      out.warning += "SCHED_FIFO priority " + std::to_string(policy.fifo_priority) + " refused (" +
                     std::strerror(rc) + "): normal scheduling; ";
    }
  }
  if (!out.warning.empty()) out.warning.resize(out.warning.size() - 2);
  return out;
}

std::string lock_memory() {
  if (mlockall(MCL_CURRENT | MCL_FUTURE) == 0) return {};
  const int err = errno;  // before building the message, which may allocate
  return std::string("mlockall failed (") + std::strerror(err) + "): pages may be swapped out";
}

bool first_rt_warning() {
  static std::atomic<bool> warned{false};
  return !warned.exchange(true);
}

}  // namespace rt
