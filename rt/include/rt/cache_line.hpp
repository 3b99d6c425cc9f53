// The padding unit that keeps data written by different threads apart.
#pragma once

#include <cstddef>

namespace rt {

// 128, not 64: x86 prefetches cache lines in adjacent pairs, so two indices
// 64 bytes apart can still share traffic (crossbeam and folly pad to 128).
inline constexpr std::size_t kCacheLine = 128;

}  // namespace rt
