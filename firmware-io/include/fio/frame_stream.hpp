// nomad-sim's camera stream: frames over a Unix stream socket, each a fixed
// 32-byte little-endian header followed by the pixels. Shared by the
// simulator (server) and navd's stream camera source (client).
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstring>

namespace fio::stream {

inline constexpr uint32_t kMagic = 0x3146534e;  // "NSF1"
inline constexpr std::size_t kHeaderBytes = 32;

struct FrameHeader {
  uint32_t magic = kMagic;
  uint16_t header_bytes = kHeaderBytes;
  uint8_t format = 0;  // 0 grey 8-bit, 1 BGR 8-bit
  uint8_t reserved = 0;
  uint16_t width = 0;
  uint16_t height = 0;
  uint32_t payload_bytes = 0;
  uint64_t seq = 0;
  int64_t stamp_ns = 0;  // CLOCK_MONOTONIC at render time
};

inline void encode(const FrameHeader& h, uint8_t* out) {
  auto put = [&out](const void* v, std::size_t n) {
    std::memcpy(out, v, n);  // the project only targets little-endian hosts
    out += n;
  };
  put(&h.magic, 4);
  put(&h.header_bytes, 2);
  put(&h.format, 1);
  put(&h.reserved, 1);
  put(&h.width, 2);
  put(&h.height, 2);
  put(&h.payload_bytes, 4);
  put(&h.seq, 8);
  put(&h.stamp_ns, 8);
}

// False when the bytes are not a frame header this version understands.
inline bool decode(const uint8_t* in, FrameHeader& h) {
  auto get = [&in](void* v, std::size_t n) {
    std::memcpy(v, in, n);
    in += n;
  };
  get(&h.magic, 4);
  get(&h.header_bytes, 2);
  get(&h.format, 1);
  get(&h.reserved, 1);
  get(&h.width, 2);
  get(&h.height, 2);
  get(&h.payload_bytes, 4);
  get(&h.seq, 8);
  get(&h.stamp_ns, 8);
  const std::size_t bpp = h.format == 1 ? 3 : 1;
  return h.magic == kMagic && h.header_bytes == kHeaderBytes && h.format <= 1 &&
         h.payload_bytes == static_cast<std::size_t>(h.width) * h.height * bpp;
}

}  // namespace fio::stream
