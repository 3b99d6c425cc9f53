// libFuzzer target: the map file reader (header, record framing, the torn
// tail / corruption rule, every payload decoder and the map's editing rules)
// on arbitrary bytes. An input without the magic gets a valid header put in
// front, so the fuzzer reaches the records instead of stopping there; the
// seeds (map_seeds/) are whole map files: format 1, formats 2 and 3 with
// every marker flag (shared, box, colour edges), and format 4 with its
// range-coded thumbnail and SSD template (v4_coded). Under
// ASan/UBSan any read outside a record or payload aborts; what a successful
// read reports must be consistent with the input, and a read with its
// decoding deferred (then decode_deferred) must agree with the eager one.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <vector>

#include "map_store/crc32c.hpp"
#include "map_store/map_file.hpp"

namespace {

constexpr uint8_t kMagic[8] = {'N', 'A', 'V', 'D', 'M', 'A', 'P', 0x1a};

// A header of the current format version with epoch 1 and no snapshot:
// what MapFile::create writes.
std::vector<uint8_t> valid_header() {
  std::vector<uint8_t> h(mapstore::kFileHeaderBytes, 0);
  std::memcpy(h.data(), kMagic, 8);
  const uint32_t version = mapstore::kFormatVersion, size = mapstore::kFileHeaderBytes;
  const uint64_t epoch = 1;
  std::memcpy(h.data() + 8, &version, 4);
  std::memcpy(h.data() + 20, &size, 4);
  std::memcpy(h.data() + 24, &epoch, 8);
  const uint32_t crc = mapstore::mask_crc(mapstore::crc32c(std::span<const uint8_t>(h.data(), 60)));
  std::memcpy(h.data() + 60, &crc, 4);
  return h;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, std::size_t size) {
  if (size < 1) return 0;
  std::vector<uint8_t> file;
  if (size < sizeof kMagic || std::memcmp(data, kMagic, sizeof kMagic) != 0) file = valid_header();
  file.insert(file.end(), data, data + size);

  mapstore::Map map;
  mapstore::ReadReport report;
  const mapstore::Status s = mapstore::parse_map("fuzz", file, map, report);
  if (s.ok() && (report.valid_bytes > file.size() || report.vouched_seq > report.records ||
                 map.key_scenes.size() > report.records))
    std::abort();

  // The same bytes with the decoding deferred (navd's open): it reads, and
  // decode_deferred then succeeds, exactly when the eager read does, and
  // gives the same map.
  mapstore::Map later;
  mapstore::ReadReport later_report;
  const bool deferred = mapstore::parse_map("fuzz", file, later, later_report, mapstore::Decode::Deferred).ok() &&
                        mapstore::decode_deferred(later).empty();
  if (deferred != s.ok() || (deferred && !(later == map))) std::abort();

  // A payload decoder directly (the first byte picks which), past the CRCs
  // that keep mutated files from reaching them.
  mapstore::Map m;
  (void)mapstore::apply_record(m, static_cast<mapstore::RecordType>(1 + data[0] % 8),
                               std::span<const uint8_t>(data + 1, size - 1));
  return 0;
}
