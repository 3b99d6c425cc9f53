// Must NOT compile: an SpscRing of a type whose destructor may throw. ctest
// compiles this file and passes only when the ring's static_assert names
// the reason (see tests/rt/CMakeLists.txt).
#include "rt/spsc_ring.hpp"

struct MayThrow {
  ~MayThrow() noexcept(false) {}
};

int main() {
  rt::SpscRing<MayThrow> ring(4);
  return ring.empty() ? 0 : 1;
}
