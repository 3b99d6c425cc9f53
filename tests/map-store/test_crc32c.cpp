// CRC32C against the standard check value and RFC 3720's test vectors, and
// the LevelDB mask.
#include <doctest/doctest.h>

#include <array>
#include <cstring>
#include <numeric>

#include "map_store/crc32c.hpp"

namespace {

std::span<const uint8_t> bytes_of(const char* s) { return {reinterpret_cast<const uint8_t*>(s), std::strlen(s)}; }

}  // namespace

TEST_CASE("crc32c: the standard check value and the RFC 3720 B.4 vectors") {
  CHECK(mapstore::crc32c(bytes_of("123456789")) == 0xE3069283u);
  std::array<uint8_t, 32> b{};
  CHECK(mapstore::crc32c(b) == 0x8A9136AAu);
  b.fill(0xff);
  CHECK(mapstore::crc32c(b) == 0x62A8AB43u);
  std::iota(b.begin(), b.end(), uint8_t{0});
  CHECK(mapstore::crc32c(b) == 0x46DD794Eu);
  for (std::size_t i = 0; i < b.size(); ++i) b[i] = static_cast<uint8_t>(31 - i);
  CHECK(mapstore::crc32c(b) == 0x113FDB5Cu);
  CHECK(mapstore::crc32c({}) == 0u);
}

TEST_CASE("crc32c: extending over parts equals the CRC of the whole") {
  const auto whole = bytes_of("hello, teach and repeat");
  for (std::size_t cut = 0; cut <= whole.size(); ++cut)
    CHECK(mapstore::crc32c_extend(mapstore::crc32c(whole.first(cut)), whole.subspan(cut)) == mapstore::crc32c(whole));
}

TEST_CASE("crc32c: the mask changes the value and unmask inverts it") {
  for (uint32_t crc : {0u, 1u, 0xE3069283u, 0xffffffffu, 0x80000000u}) {
    CHECK(mapstore::mask_crc(crc) != crc);
    CHECK(mapstore::unmask_crc(mapstore::mask_crc(crc)) == crc);
  }
  CHECK(mapstore::mask_crc(mapstore::crc32c(bytes_of("foo"))) != mapstore::mask_crc(mapstore::crc32c(bytes_of("bar"))));
}
