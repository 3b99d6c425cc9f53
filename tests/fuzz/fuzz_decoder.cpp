// libFuzzer target: the Nomad 200 streaming decoder and state decoder on
// arbitrary bytes in arbitrary chunks. Run under ASan/UBSan (built to abort
// on undefined behaviour), any read outside the decoder's buffer or the
// payload aborts; a broken invariant traps. libFuzzer reserves non-zero
// return values, so every input returns 0.
#include <cstddef>
#include <cstdint>

#include "fio/nomad_protocol.hpp"

namespace nomad = fio::nomad;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, std::size_t size) {
  if (size < 8) return 0;
  // The first 7 bytes choose the sensor mask the replies are decoded with.
  const nomad::SensorMask mask = nomad::SensorMask::from_bytes(data);
  data += 7;
  size -= 7;
  nomad::Decoder decoder;
  std::size_t pos = 0;
  std::size_t frames = 0;
  while (pos < size) {
    const std::size_t chunk = 1 + data[pos] % 64;
    const std::size_t n = chunk < size - pos ? chunk : size - pos;
    decoder.feed(
        data + pos, n,
        [&](const nomad::Packet& p) {
          ++frames;
          nomad::State s;
          (void)nomad::decode_state(p.payload.data(), p.size, mask, s);
          uint8_t out[nomad::kMaxFrame];
          if (nomad::encode(p, out) != p.size + nomad::kOverhead) __builtin_trap();
        },
        [](nomad::Reject, std::size_t) {});
    if (decoder.buffered() >= nomad::kMaxFrame) __builtin_trap();  // never more than one partial frame held
    pos += n;
  }
  if (frames > size) __builtin_trap();  // every frame consumed at least one input byte
  return 0;
}
