// CountAllocations: see alloc_counter.hpp. Every allocation in the process
// (operator new, OpenCV's fastMalloc, C code) ends in one of these functions,
// which the dynamic linker binds to the executable's definitions first.
#include "alloc_counter.hpp"

#include <cxxabi.h>
#include <dlfcn.h>
#include <execinfo.h>
#include <sys/prctl.h>

#include <algorithm>
#include <atomic>
#include <cassert>
#include <cerrno>
#include <cstddef>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>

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
std::atomic<uint64_t> g_per_name[kMaxNames] = {};

// The call stacks of counted allocations, when a scope asks: a fixed table
// (no allocation inside malloc), filled under a spin lock.
constexpr int kMaxSites = 256;
testutil::AllocationSite g_sites[kMaxSites];
int g_site_count = 0;
std::atomic<uint64_t> g_unrecorded{0};
std::atomic<bool> g_record{false};
std::atomic_flag g_sites_lock = ATOMIC_FLAG_INIT;
thread_local bool t_in_hook = false;  // backtrace() itself may allocate

// -1: the thread does not count; else the index of its name (0 without names).
int this_thread_index() {
  const int n = g_name_count.load(std::memory_order_acquire);
  if (n == 0) return 0;
  char name[16] = {};
  prctl(PR_GET_NAME, name);  // a syscall, no allocation: safe inside malloc
  for (int i = 0; i < n; ++i)
    if (std::strncmp(name, g_names[i], sizeof name) == 0) return i;
  return -1;
}

void record_site(int thread) {
  void* frames[testutil::AllocationSite::kFrames];
  const int depth = backtrace(frames, testutil::AllocationSite::kFrames);
  while (g_sites_lock.test_and_set(std::memory_order_acquire)) {
  }
  int i = 0;
  for (; i < g_site_count; ++i)
    if (g_sites[i].thread == thread && g_sites[i].depth == depth &&
        std::equal(frames, frames + depth, g_sites[i].frames))
      break;
  if (i == g_site_count && g_site_count < kMaxSites) {
    g_sites[i] = {};
    g_sites[i].thread = thread;
    g_sites[i].depth = depth;
    std::copy(frames, frames + depth, g_sites[i].frames);
    ++g_site_count;
  }
  if (i < g_site_count) ++g_sites[i].count;
  else g_unrecorded.fetch_add(1, std::memory_order_relaxed);
  g_sites_lock.clear(std::memory_order_release);
}

inline void note() {
  if (g_scopes.load(std::memory_order_relaxed) <= 0 || t_in_hook) return;
  const int i = this_thread_index();
  if (i < 0) return;
  g_count.fetch_add(1, std::memory_order_relaxed);
  g_per_name[i].fetch_add(1, std::memory_order_relaxed);
  if (g_record.load(std::memory_order_relaxed)) {
    t_in_hook = true;
    record_site(g_name_count.load(std::memory_order_relaxed) ? i : -1);
    t_in_hook = false;
  }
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

CountAllocations::CountAllocations(std::initializer_list<const char*> thread_names, bool record_sites) {
  assert(thread_names.size() <= kMaxNames);
  if (record_sites) {
    void* warm[4];
    backtrace(warm, 4);  // loads the unwinder now: its first use allocates
    g_site_count = 0;
    g_unrecorded.store(0);
    g_record.store(true);
    record_ = true;
  }
  assert(thread_names.size() == 0 || g_name_count.load() == 0);
  int n = 0;
  for (const char* name : thread_names) {
    std::strncpy(g_names[n], name, sizeof g_names[n] - 1);
    ++n;
  }
  named_ = n > 0;
  if (named_) g_name_count.store(n, std::memory_order_release);
  for (int i = 0; i < kMaxNames; ++i) start_per_name_[i] = g_per_name[i].load();
  start_ = g_count.load();
  g_scopes.fetch_add(1);
}

CountAllocations::~CountAllocations() {
  g_scopes.fetch_sub(1);
  if (named_) g_name_count.store(0, std::memory_order_release);
  if (record_) g_record.store(false);
}
uint64_t CountAllocations::count() const { return g_count.load() - start_; }
uint64_t CountAllocations::count(int i) const { return g_per_name[i].load() - start_per_name_[i]; }

std::vector<AllocationSite> CountAllocations::sites() const {
  std::vector<AllocationSite> out;
  out.reserve(kMaxSites);  // before the lock: this thread may be one that counts
  while (g_sites_lock.test_and_set(std::memory_order_acquire)) {
  }
  out.assign(g_sites, g_sites + g_site_count);
  g_sites_lock.clear(std::memory_order_release);
  std::sort(out.begin(), out.end(), [](const AllocationSite& a, const AllocationSite& b) { return a.count > b.count; });
  return out;
}
uint64_t CountAllocations::unrecorded() const { return g_unrecorded.load(); }

namespace {

// "binary(mangled+0x1f) [0x...]" with the mangled name demangled.
std::string demangled(const char* line) {
  std::string s(line);
  const auto open = s.find('('), plus = s.find('+', open == std::string::npos ? 0 : open);
  if (open == std::string::npos || plus == std::string::npos || plus == open + 1) return s;
  const std::string mangled = s.substr(open + 1, plus - open - 1);
  int status = 0;
  char* name = abi::__cxa_demangle(mangled.c_str(), nullptr, nullptr, &status);
  if (status != 0 || !name) return s;
  std::string out = s.substr(0, open + 1) + name + s.substr(plus);
  std::free(name);
  return out;
}

// Function names from each object's symbol table (static functions too,
// which the dynamic symbols backtrace_symbols reads lack), by addr2line,
// one run per object and site; remembered by address.
std::map<void*, std::string>& symbol_cache() {
  static std::map<void*, std::string> cache;
  return cache;
}

void look_up_symbols(void* const* frames, int depth) {
  std::map<std::string, std::vector<std::pair<void*, unsigned long>>> by_object;
  for (int i = 0; i < depth; ++i) {
    if (symbol_cache().count(frames[i])) continue;
    Dl_info info{};
    symbol_cache()[frames[i]] = "";
    if (!dladdr(frames[i], &info) || !info.dli_fname || !info.dli_fbase) continue;
    // The return address minus one: the call's own instruction.
    by_object[info.dli_fname].emplace_back(
        frames[i], static_cast<unsigned long>(static_cast<char*>(frames[i]) - static_cast<char*>(info.dli_fbase) - 1));
  }
  for (const auto& [object, addresses] : by_object) {
    std::string cmd = "addr2line -f -C -e '" + object + "'";
    for (const auto& a : addresses) {
      char hex[24];
      std::snprintf(hex, sizeof hex, " %#lx", a.second);
      cmd += hex;
    }
    cmd += " 2>/dev/null";
    FILE* p = popen(cmd.c_str(), "r");
    if (!p) continue;
    char line[2048];
    for (const auto& a : addresses) {
      if (!std::fgets(line, sizeof line, p)) break;
      std::string name(line);
      while (!name.empty() && (name.back() == '\n' || name.back() == '\r')) name.pop_back();
      if (name != "??") symbol_cache()[a.first] = name;
      if (!std::fgets(line, sizeof line, p)) break;  // file:line
    }
    pclose(p);
  }
}

// Per frame: the symbol table's function name, or else backtrace_symbols'
// line (object, exported symbol, offset).
std::vector<std::string> frame_names(void* const* frames, int depth) {
  look_up_symbols(frames, depth);
  std::vector<std::string> out;
  char** lines = backtrace_symbols(frames, depth);
  for (int i = 0; i < depth; ++i) {
    const std::string& name = symbol_cache()[frames[i]];
    out.push_back(!name.empty() ? name : lines ? demangled(lines[i]) : std::string("?"));
  }
  std::free(lines);
  return out;
}

}  // namespace

std::vector<std::string> AllocationSite::functions() const { return frame_names(frames, depth); }

std::string AllocationSite::describe() const {
  std::string out;
  for (const std::string& line : functions()) out += "    " + line + "\n";
  return out;
}

}  // namespace testutil
