// What a test thread does when the other side is not ready (ring empty or
// full, no fresh value): spin a little, then yield for a few microseconds,
// then sleep briefly. A thread that only spins holds its CPU for a whole
// time slice per hand-over when the machine is loaded, and the suite crawls;
// a thread that sleeps is woken ahead of the CPU hogs. The short spin keeps
// the unloaded case fast (a yield is a system call per miss).
#pragma once

#include <chrono>
#include <thread>

namespace testutil {

class Backoff {
 public:
  void pause() {
    if (++misses_ <= kSpins) {
#if defined(__x86_64__) || defined(__i386__)
      __builtin_ia32_pause();
#endif
      return;
    }
    const auto now = std::chrono::steady_clock::now();
    if (misses_ == kSpins + 1) since_ = now;
    if (now - since_ < std::chrono::microseconds(20)) {
      std::this_thread::yield();
    } else {
      std::this_thread::sleep_for(std::chrono::microseconds(50));
    }
  }
  void reset() { misses_ = 0; }

 private:
  static constexpr int kSpins = 64;
  int misses_ = 0;
  std::chrono::steady_clock::time_point since_;
};

}  // namespace testutil
