// CountAllocations: see alloc_counter.hpp. Every allocation in the process
// (operator new, OpenCV's fastMalloc, C code) ends in one of these functions,
// which the dynamic linker binds to the executable's definitions first.
#include "alloc_counter.hpp"

#include <sys/prctl.h>

#include <atomic>
#include <cassert>
#include <cerrno>
#include <cstddef>
#include <cstring>

#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define NAVD_NO_MALLOC_COUNT 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer) || __has_feature(memory_sanitizer)
#define NAVD_NO_MALLOC_COUNT 1
#endif
#endif

namespace {

std::atomic<int> g_scopes{0};
std::atomic<uint64_t> g_count{0};
// The thread-name filter: written before the scope opens, read after.
constexpr int kMaxNames = 4;
char g_names[kMaxNames][16] = {};
std::atomic<int> g_name_count{0};

bool this_thread_counts() {
  const int n = g_name_count.load(std::memory_order_acquire);
  if (n == 0) return true;
  char name[16] = {};
  prctl(PR_GET_NAME, name);  // a syscall, no allocation: safe inside malloc
  for (int i = 0; i < n; ++i)
    if (std::strncmp(name, g_names[i], sizeof name) == 0) return true;
  return false;
}

inline void note() {
  if (g_scopes.load(std::memory_order_relaxed) > 0 && this_thread_counts())
    g_count.fetch_add(1, std::memory_order_relaxed);
}

}  // namespace

#ifndef NAVD_NO_MALLOC_COUNT
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);
void __libc_free(void*);

void* malloc(std::size_t n) {
  note();
  return __libc_malloc(n);
}
void* calloc(std::size_t k, std::size_t n) {
  note();
  return __libc_calloc(k, n);
}
void* realloc(void* p, std::size_t n) {
  note();
  return __libc_realloc(p, n);
}
void* memalign(std::size_t a, std::size_t n) {
  note();
  return __libc_memalign(a, n);
}
void* aligned_alloc(std::size_t a, std::size_t n) {
  note();
  return __libc_memalign(a, n);
}
int posix_memalign(void** out, std::size_t a, std::size_t n) {
  note();
  if (a < sizeof(void*) || (a & (a - 1)) != 0) return EINVAL;
  void* p = __libc_memalign(a, n);
  if (!p) return ENOMEM;
  *out = p;
  return 0;
}
void free(void* p) { __libc_free(p); }
}
#endif

namespace testutil {

bool alloc_counting_available() {
#ifdef NAVD_NO_MALLOC_COUNT
  return false;
#else
  return true;
#endif
}

CountAllocations::CountAllocations(std::initializer_list<const char*> thread_names) {
  assert(thread_names.size() <= kMaxNames);
  assert(thread_names.size() == 0 || g_name_count.load() == 0);
  int n = 0;
  for (const char* name : thread_names) {
    std::strncpy(g_names[n], name, sizeof g_names[n] - 1);
    ++n;
  }
  named_ = n > 0;
  if (named_) g_name_count.store(n, std::memory_order_release);
  start_ = g_count.load();
  g_scopes.fetch_add(1);
}

CountAllocations::~CountAllocations() {
  g_scopes.fetch_sub(1);
  if (named_) g_name_count.store(0, std::memory_order_release);
}
uint64_t CountAllocations::count() const { return g_count.load() - start_; }

}  // namespace testutil
