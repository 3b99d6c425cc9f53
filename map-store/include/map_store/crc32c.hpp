// CRC32C (Castagnoli, as iSCSI, ext4 and LevelDB use it) over the map file's
// headers and records, and LevelDB's masking of a stored CRC: a CRC computed
// over bytes that themselves contain CRCs is otherwise prone to collide.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>

namespace mapstore {

// Continues `crc` (the CRC of everything before `data`; 0 to start).
uint32_t crc32c_extend(uint32_t crc, std::span<const uint8_t> data);
inline uint32_t crc32c(std::span<const uint8_t> data) { return crc32c_extend(0, data); }

inline constexpr uint32_t kCrcMaskDelta = 0xa282ead8u;
inline uint32_t mask_crc(uint32_t crc) { return ((crc >> 15) | (crc << 17)) + kCrcMaskDelta; }
inline uint32_t unmask_crc(uint32_t masked) {
  const uint32_t rot = masked - kCrcMaskDelta;
  return (rot >> 17) | (rot << 15);
}

}  // namespace mapstore
