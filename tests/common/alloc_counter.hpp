// Counts heap allocations made while a scope is open, by any thread or only
// by the threads of given names, so a test can prove that a camera source's
// grabs, or navd's real-time threads, do not allocate once warm.
// Works by replacing malloc and its family in the test binary (glibc's own
// allocator underneath); sanitizer builds keep their allocator and cannot
// count.
#pragma once

#include <cstdint>
#include <initializer_list>

namespace testutil {

bool alloc_counting_available();

class CountAllocations {
 public:
  // No names: every thread counts. Otherwise only threads whose name (as set
  // with pthread_setname_np, at most 15 characters) is one of these; at most
  // four names, one counting scope with names at a time.
  CountAllocations(std::initializer_list<const char*> thread_names = {});
  ~CountAllocations();
  CountAllocations(const CountAllocations&) = delete;
  CountAllocations& operator=(const CountAllocations&) = delete;
  uint64_t count() const;  // allocations since construction

 private:
  uint64_t start_ = 0;
  bool named_ = false;
};

}  // namespace testutil
