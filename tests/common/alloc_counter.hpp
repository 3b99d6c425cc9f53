// Counts heap allocations made while a scope is open, by any thread or only
// by the threads of given names, so a test can prove that a camera source's
// grabs, or navd's real-time threads, do not allocate once warm; and, when
// asked, records where each counted allocation came from (its call stack),
// so a failing count names the code that allocated.
// Works by replacing malloc and its family in the test binary (glibc's own
// allocator underneath); sanitizer builds keep their allocator and cannot
// count.
#pragma once

#include <cstdint>
#include <initializer_list>
#include <string>
#include <vector>

namespace testutil {

bool alloc_counting_available();

// One distinct call stack that allocated while counted, innermost first.
struct AllocationSite {
  static constexpr int kFrames = 40;
  uint64_t count = 0;
  int thread = -1;  // index of its thread's name in the scope's names, -1 without names
  int depth = 0;
  void* frames[kFrames] = {};
  // Per frame, innermost first: the function (demangled, from the object's
  // symbol table by addr2line when it is installed), else the object and
  // offset. These allocate: call them after the counting scope has closed.
  std::vector<std::string> functions() const;
  std::string describe() const;  // functions(), one line each
};

class CountAllocations {
 public:
  // No names: every thread counts. Otherwise only threads whose name (as set
  // with pthread_setname_np, at most 15 characters) is one of these; at most
  // four names, one counting scope with names at a time. With record_sites,
  // every counted allocation's call stack is kept (distinct stacks up to a
  // fixed number; see sites()).
  CountAllocations(std::initializer_list<const char*> thread_names = {}, bool record_sites = false);
  ~CountAllocations();
  CountAllocations(const CountAllocations&) = delete;
  CountAllocations& operator=(const CountAllocations&) = delete;
  uint64_t count() const;  // allocations since construction
  // Allocations since construction by the threads of names[i].
  uint64_t count(int i) const;
  // The distinct call stacks recorded so far, most allocations first, and
  // how many allocations came from stacks beyond the table's room.
  std::vector<AllocationSite> sites() const;
  uint64_t unrecorded() const;

 private:
  uint64_t start_ = 0;
  uint64_t start_per_name_[4] = {};
  bool named_ = false;
  bool record_ = false;
};

}  // namespace testutil
