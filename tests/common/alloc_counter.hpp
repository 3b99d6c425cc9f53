// Counts heap allocations made by any thread while a scope is open, so a
// test can prove that a camera source's grabs do not allocate once warm.
// Works by replacing malloc and its family in the test binary (glibc's own
// allocator underneath); sanitizer builds keep their allocator and cannot
// count.
#pragma once

#include <cstdint>

namespace testutil {

bool alloc_counting_available();

class CountAllocations {
 public:
  CountAllocations();
  ~CountAllocations();
  CountAllocations(const CountAllocations&) = delete;
  CountAllocations& operator=(const CountAllocations&) = delete;
  uint64_t count() const;  // allocations since construction

 private:
  uint64_t start_;
};

}  // namespace testutil
