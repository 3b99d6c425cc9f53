// The map file's guarantees, in the manner of LevelDB's log_test: a torn
// tail at any byte is cut off with a message and everything before it kept;
// damage to anything that was durable is refused by file and byte offset;
// foreign, future and stale files are told apart from good ones.
#include <doctest/doctest.h>

#include <chrono>
#include <cstring>

#include "map_fixtures.hpp"
#include "map_store/crc32c.hpp"
#include "map_store/map_file.hpp"

namespace {

using fixtures::TempDir;
using mapstore::Map;
using mapstore::MapFile;
using mapstore::ReadReport;
using mapstore::RecordType;

// Small key scenes (one marker of each kind, a tiny thumbnail) keep the
// every-byte loops quick.
mapstore::KeyScene small_key_scene(uint32_t id, uint32_t sequence) {
  auto k = fixtures::sample_key_scene(id, sequence);
  k.markers = {k.markers[0], k.markers[8], k.markers[10]};
  k.thumbnail = {8, 6, std::vector<uint8_t>(48, static_cast<uint8_t>(id)), {}};
  return k;
}

// A journal written record by record, each fdatasync'ed on its own as the
// writer thread does under light load; offsets[i] is where record i + 1
// starts, prefix[n] the map after n records.
struct Journal {
  std::string path;
  std::vector<uint64_t> offsets;
  std::vector<Map> prefix;
  std::vector<uint8_t> bytes;
};

Journal write_journal(const TempDir& dir, const std::string& name = "map.navmap") {
  Journal j;
  j.path = dir.file(name);
  MapFile f;
  REQUIRE(MapFile::create(j.path, f).ok());
  Map m;
  j.prefix.push_back(m);
  auto add = [&](RecordType type, const std::vector<uint8_t>& payload) {
    j.offsets.push_back(f.size());
    REQUIRE(f.append(type, payload).ok());
    REQUIRE(f.sync().ok());
    REQUIRE(mapstore::apply_record(m, type, payload).empty());
    j.prefix.push_back(m);
  };
  for (uint32_t id = 1; id <= 3; ++id) {
    const auto k = small_key_scene(id, 1);
    const auto trail = id == 1 ? mapstore::Trail{} : fixtures::sample_trail(id, 3);
    add(RecordType::KeyScene,
        mapstore::encoded([&](std::span<uint8_t> o) { return mapstore::encode_key_scene(o, k, true, trail); }));
  }
  add(RecordType::Place, mapstore::encoded([](std::span<uint8_t> o) { return mapstore::encode_place(o, {"lab", 2}); }));
  add(RecordType::Location, mapstore::encoded([](std::span<uint8_t> o) {
        return mapstore::encode_location(o, {1, mapstore::LocationKind::Convergence, {1, 3}});
      }));
  j.bytes = fixtures::read_bytes(j.path);
  REQUIRE(j.bytes.size() == f.size());
  return j;
}

// Header with fields changed and its CRC recomputed, as a newer navd would write it.
void rewrite_header(std::vector<uint8_t>& file, uint32_t version, uint32_t compat, uint32_t incompat) {
  std::memcpy(file.data() + 8, &version, 4);
  std::memcpy(file.data() + 12, &compat, 4);
  std::memcpy(file.data() + 16, &incompat, 4);
  const uint32_t crc = mapstore::mask_crc(mapstore::crc32c(std::span<const uint8_t>(file.data(), 60)));
  std::memcpy(file.data() + 60, &crc, 4);
}

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

// Writes a (damaged) copy and reads it back as a map.
mapstore::Status read_copy(const std::string& copy, const std::vector<uint8_t>& bytes, Map& m, ReadReport& r) {
  fixtures::write_bytes(copy, bytes);
  return mapstore::read_map(copy, m, r);
}

}  // namespace

TEST_CASE("map file: a journal replays to the map it recorded, and reopening appends after it") {
  TempDir dir;
  const Journal j = write_journal(dir);
  Map m;
  ReadReport r;
  REQUIRE(mapstore::read_map(j.path, m, r).ok());
  CHECK(m == j.prefix.back());
  CHECK(r.records == 5);
  CHECK_FALSE(r.torn_tail);
  CHECK(r.note.empty());
  CHECK(r.header.version == mapstore::kFormatVersion);
  CHECK(r.header.epoch != 0);

  MapFile f;
  Map reopened;
  REQUIRE(MapFile::open(j.path, reopened, r, f).ok());
  CHECK(reopened == m);
  const auto k4 = small_key_scene(4, 1);
  REQUIRE(f.append(RecordType::KeyScene, mapstore::encoded([&](std::span<uint8_t> o) {
                     return mapstore::encode_key_scene(o, k4, true, {});
                   })).ok());
  REQUIRE(f.sync().ok());
  CHECK(f.last_seq() == 6);
  f = MapFile{};
  REQUIRE(mapstore::read_map(j.path, m, r).ok());
  CHECK(r.records == 6);
  CHECK(m.sequence(1)->key_scenes == std::vector<uint32_t>{1, 2, 3, 4});
  CHECK(mapstore::check_map(j.path).status.ok());
}

TEST_CASE("map file: create refuses an existing file; a second writer and a snapshot under a writer are refused") {
  TempDir dir;
  const Journal j = write_journal(dir);
  MapFile f;
  const auto s = MapFile::create(j.path, f);
  CHECK_FALSE(s.ok());
  CHECK(contains(s.message, j.path));
  CHECK(fixtures::read_bytes(j.path) == j.bytes);

  MapFile first, second;
  Map m;
  ReadReport r;
  REQUIRE(MapFile::open(j.path, m, r, first).ok());
  const auto busy = MapFile::open(j.path, m, r, second);
  CHECK_FALSE(busy.ok());
  CHECK(contains(busy.message, "already open for writing"));
  // Nor may a snapshot replace the file under the writer's appends.
  const auto snap = mapstore::write_snapshot(j.path, m);
  CHECK(contains(snap.message, "cannot snapshot a map open for writing: " + j.path));
  first = MapFile{};
  CHECK(mapstore::write_snapshot(j.path, m).ok());
}

TEST_CASE("map file: a torn last record, cut at every byte, is truncated with a message and all before it kept") {
  TempDir dir;
  const Journal j = write_journal(dir);
  const uint64_t last = j.offsets.back();
  const std::string copy = dir.file("torn.navmap");
  for (uint64_t cut = last + 1; cut < j.bytes.size(); ++cut) {
    CAPTURE(cut);
    fixtures::write_bytes(copy, {j.bytes.begin(), j.bytes.begin() + static_cast<std::ptrdiff_t>(cut)});
    const auto c = mapstore::check_map(copy);
    CHECK_FALSE(c.status.ok());
    CHECK(c.bad_offset == last);

    Map m;
    ReadReport r;
    MapFile f;
    REQUIRE(MapFile::open(copy, m, r, f).ok());
    CHECK(r.torn_tail);
    CHECK(contains(r.note, copy + ": torn tail at byte " + std::to_string(last)));
    CHECK(contains(r.note, "dropping " + std::to_string(cut - last) + " bytes; 4 records survive"));
    CHECK(m == j.prefix[4]);
    CHECK(fixtures::file_size(copy) == last);
    f = MapFile{};
    CHECK(mapstore::check_map(copy).status.ok());
  }
}

TEST_CASE("map file: a cut at any byte of the journal recovers a prefix or is refused by name") {
  TempDir dir;
  const Journal j = write_journal(dir);
  const std::string copy = dir.file("cut.navmap");
  for (uint64_t cut = 0; cut <= j.bytes.size(); ++cut) {
    CAPTURE(cut);
    fixtures::write_bytes(copy, {j.bytes.begin(), j.bytes.begin() + static_cast<std::ptrdiff_t>(cut)});
    Map m;
    ReadReport r;
    const auto s = mapstore::read_map(copy, m, r);
    if (cut < mapstore::kFileHeaderBytes) {
      CHECK_FALSE(s.ok());
      CHECK(contains(s.message, copy + ": byte 0: "));
      continue;
    }
    REQUIRE(s.ok());
    // Records that end at or before the cut survive, nothing else.
    std::size_t whole = 0;
    while (whole < j.offsets.size() && (whole + 1 < j.offsets.size() ? j.offsets[whole + 1] : j.bytes.size()) <= cut)
      ++whole;
    CHECK(r.records == whole);
    CHECK(m == j.prefix[whole]);
  }
}

TEST_CASE("map file: a flipped bit in any record is found at that record's offset") {
  TempDir dir;
  const Journal j = write_journal(dir);
  const std::string copy = dir.file("flipped.navmap");
  for (std::size_t at = mapstore::kFileHeaderBytes; at < j.bytes.size(); ++at) {
    CAPTURE(at);
    auto damaged = j.bytes;
    damaged[at] ^= static_cast<uint8_t>(1u << (at % 8));
    fixtures::write_bytes(copy, damaged);
    std::size_t rec = 0;
    while (rec + 1 < j.offsets.size() && j.offsets[rec + 1] <= at) ++rec;
    const uint64_t start = j.offsets[rec];

    const auto c = mapstore::check_map(copy);
    CHECK_FALSE(c.status.ok());
    CHECK(c.bad_offset == start);
    CHECK(contains(c.status.message, copy + ": byte " + std::to_string(start) + ": record " + std::to_string(rec + 1)));

    Map m;
    ReadReport r;
    const auto s = mapstore::read_map(copy, m, r);
    if (rec + 1 < j.offsets.size()) {
      // A later record says this one was durable: damage, refused.
      CHECK_FALSE(s.ok());
      CHECK(contains(s.message, "byte " + std::to_string(start)));
      CHECK(contains(s.message, "it was durable"));
    } else {
      // Nothing vouches for the last record: it is a torn tail.
      REQUIRE(s.ok());
      CHECK(r.torn_tail);
      CHECK(contains(r.note, "torn tail at byte " + std::to_string(start)));
      CHECK(m == j.prefix[rec]);
    }
  }
}

TEST_CASE("map file: a flipped bit in the header is refused at byte 0 to 63") {
  TempDir dir;
  const Journal j = write_journal(dir);
  const std::string copy = dir.file("header.navmap");
  for (std::size_t at = 0; at < mapstore::kFileHeaderBytes; ++at) {
    CAPTURE(at);
    auto damaged = j.bytes;
    damaged[at] ^= 0x10;
    Map m;
    ReadReport r;
    const auto s = read_copy(copy, damaged, m, r);
    CHECK_FALSE(s.ok());
    CHECK(contains(s.message, copy + ": byte "));
  }
}

TEST_CASE("map file: a zero-filled tail (size extended before the data landed) is a torn tail") {
  TempDir dir;
  const Journal j = write_journal(dir);
  auto padded = j.bytes;
  padded.resize(padded.size() + 4096, 0);
  const std::string copy = dir.file("zeros.navmap");
  fixtures::write_bytes(copy, padded);
  Map m;
  ReadReport r;
  MapFile f;
  REQUIRE(MapFile::open(copy, m, r, f).ok());
  CHECK(r.torn_tail);
  CHECK(contains(r.note, "torn tail at byte " + std::to_string(j.bytes.size())));
  CHECK(m == j.prefix.back());
  CHECK(fixtures::file_size(copy) == j.bytes.size());
}

TEST_CASE("map file: a record from another epoch is not replayed") {
  TempDir dir;
  const Journal a = write_journal(dir, "a.navmap");
  const Journal b = write_journal(dir, "b.navmap");
  const auto b_record = [&](std::size_t i) {
    const auto end = i + 1 < b.offsets.size() ? b.offsets[i + 1] : b.bytes.size();
    return std::vector<uint8_t>(b.bytes.begin() + static_cast<std::ptrdiff_t>(b.offsets[i]),
                                b.bytes.begin() + static_cast<std::ptrdiff_t>(end));
  };
  SUBCASE("at the tail: dropped as never durable") {
    auto file = a.bytes;
    const auto rec = b_record(4);
    file.insert(file.end(), rec.begin(), rec.end());
    const std::string copy = dir.file("tail.navmap");
    fixtures::write_bytes(copy, file);
    Map m;
    ReadReport r;
    REQUIRE(mapstore::read_map(copy, m, r).ok());
    CHECK(contains(r.note, "another epoch"));
    CHECK(m == a.prefix.back());
  }
  SUBCASE("before records that vouch for it: refused") {
    // a's record 1, then b's record 2 where a's record 2 belongs, then a's 2 and 3.
    std::vector<uint8_t> file(a.bytes.begin(), a.bytes.begin() + static_cast<std::ptrdiff_t>(a.offsets[1]));
    const auto rec = b_record(1);
    file.insert(file.end(), rec.begin(), rec.end());
    file.insert(file.end(), a.bytes.begin() + static_cast<std::ptrdiff_t>(a.offsets[1]),
                a.bytes.begin() + static_cast<std::ptrdiff_t>(a.offsets[3]));
    const std::string copy = dir.file("middle.navmap");
    Map m;
    ReadReport r;
    const auto s = read_copy(copy, file, m, r);
    CHECK_FALSE(s.ok());
    CHECK(contains(s.message, copy + ": byte " + std::to_string(a.offsets[1]) + ": record 2: record from another epoch"));
  }
}

TEST_CASE("map file: wrong magic, a newer version and unknown incompat flags are refused; unknown compat flags are not") {
  TempDir dir;
  const Journal j = write_journal(dir);
  const std::string copy = dir.file("future.navmap");
  Map m;
  ReadReport r;

  auto file = j.bytes;
  file[0] = 'X';
  fixtures::write_bytes(copy, file);
  auto s = mapstore::read_map(copy, m, r);
  CHECK(s.message == copy + ": byte 0: not a navd map (wrong magic)");

  file = j.bytes;
  rewrite_header(file, mapstore::kFormatVersion + 1, 0, 0);
  fixtures::write_bytes(copy, file);
  s = mapstore::read_map(copy, m, r);
  CHECK(contains(s.message, copy + ": byte 8: map format version 5; this build of navd reads versions 1 to 4"));

  file = j.bytes;
  rewrite_header(file, mapstore::kFormatVersion, 0, 0x4);
  fixtures::write_bytes(copy, file);
  s = mapstore::read_map(copy, m, r);
  CHECK(contains(s.message, copy + ": byte 16: map needs features this build of navd lacks (incompat flags 0x4)"));

  file = j.bytes;
  rewrite_header(file, mapstore::kFormatVersion, 0x8, 0);
  fixtures::write_bytes(copy, file);
  REQUIRE(mapstore::read_map(copy, m, r).ok());
  CHECK(m == j.prefix.back());
}

TEST_CASE("map file: a record type from a newer navd is skipped when marked skippable, else refused") {
  TempDir dir;
  for (const uint8_t flags : {mapstore::kRecordSkippable, uint8_t{0}}) {
    CAPTURE(int{flags});
    const std::string path = dir.file("typed" + std::to_string(flags) + ".navmap");
    MapFile f;
    REQUIRE(MapFile::create(path, f).ok());
    const uint64_t at = f.size();
    const std::vector<uint8_t> payload{1, 2, 3};
    REQUIRE(f.append(static_cast<RecordType>(99), payload, flags).ok());
    REQUIRE(f.append(RecordType::KeyScene, mapstore::encoded([](std::span<uint8_t> o) {
                       return mapstore::encode_key_scene(o, small_key_scene(1, 1), true, {});
                     })).ok());
    REQUIRE(f.sync().ok());
    Map m;
    ReadReport r;
    const auto s = mapstore::read_map(path, m, r);
    if (flags != 0) {
      REQUIRE(s.ok());
      CHECK(m.key_scenes.size() == 1);
    } else {
      CHECK(contains(s.message, path + ": byte " + std::to_string(at) + ": record 1 has type 99"));
    }
  }
}

TEST_CASE("map file: a verified record that makes an impossible edit is refused with its offset") {
  TempDir dir;
  const std::string path = dir.file("bad-edit.navmap");
  MapFile f;
  REQUIRE(MapFile::create(path, f).ok());
  const uint64_t at = f.size();
  REQUIRE(f.append(RecordType::Append, mapstore::encoded([](std::span<uint8_t> o) {
                     return mapstore::encode_append(o, 1, 42, {});
                   })).ok());
  REQUIRE(f.sync().ok());
  Map m;
  ReadReport r;
  const auto s = mapstore::read_map(path, m, r);
  CHECK(s.message == path + ": byte " + std::to_string(at) + ": record 1 (append): append of unknown key scene 42");
}

TEST_CASE("map file: a snapshot replaces the map whole; a stale temp file is ignored, then removed") {
  TempDir dir;
  const Journal j = write_journal(dir);
  const Map& map = j.prefix.back();
  Map m;
  ReadReport r;
  REQUIRE(mapstore::read_map(j.path, m, r).ok());
  const uint64_t journal_epoch = r.header.epoch;
  REQUIRE(mapstore::write_snapshot(j.path, map).ok());
  REQUIRE(mapstore::read_map(j.path, m, r).ok());
  CHECK(m == map);
  CHECK(r.header.snapshot_records == r.records);
  CHECK(r.header.epoch != journal_epoch);

  // A snapshot that crashed before its rename left a half-written temp file:
  // readers never look at it, and opening for teaching removes it.
  const std::string tmp = mapstore::snapshot_temp_path(j.path);
  fixtures::write_bytes(tmp, {'N', 'A', 'V', 'D', 0, 0, 0});
  REQUIRE(mapstore::read_map(j.path, m, r).ok());
  CHECK(m == map);
  MapFile f;
  REQUIRE(MapFile::open(j.path, m, r, f).ok());
  CHECK(m == map);
  CHECK(contains(r.note, "removed " + tmp));
  CHECK_FALSE(std::filesystem::exists(tmp));

  // Recovery is snapshot + journal: teaching continues after the snapshot.
  const auto k9 = small_key_scene(9, 1);
  REQUIRE(f.append(RecordType::KeyScene, mapstore::encoded([&](std::span<uint8_t> o) {
                     return mapstore::encode_key_scene(o, k9, true, fixtures::sample_trail(9, 2));
                   })).ok());
  REQUIRE(f.sync().ok());
  f = MapFile{};
  Map expected = map;
  REQUIRE(expected.add_key_scene(k9, true, fixtures::sample_trail(9, 2)).empty());
  REQUIRE(mapstore::read_map(j.path, m, r).ok());
  CHECK(m == expected);
  CHECK(r.records == r.header.snapshot_records + 1);
}

TEST_CASE("map file: damage anywhere in a snapshot is refused, even in its last record") {
  TempDir dir;
  const Journal j = write_journal(dir);
  REQUIRE(mapstore::write_snapshot(j.path, j.prefix.back()).ok());
  auto file = fixtures::read_bytes(j.path);
  file[file.size() - 1] ^= 0x01;
  const std::string copy = dir.file("snap.navmap");
  Map m;
  ReadReport r;
  const auto s = read_copy(copy, file, m, r);
  CHECK_FALSE(s.ok());
  CHECK(contains(s.message, "payload checksum mismatch (it was durable"));
}

TEST_CASE("map file: once sealed, damage even in the last batch is refused, not cut off") {
  TempDir dir;
  const std::string path = dir.file("sealed.navmap");
  MapFile f;
  REQUIRE(MapFile::create(path, f).ok());
  const uint64_t first = f.size();
  for (uint32_t id = 1; id <= 3; ++id)
    REQUIRE(f.append(RecordType::KeyScene, mapstore::encoded([&](std::span<uint8_t> o) {
                       return mapstore::encode_key_scene(o, small_key_scene(id, 1), true, {});
                     })).ok());
  REQUIRE(f.sync().ok());
  const auto unsealed = fixtures::read_bytes(path);
  REQUIRE(f.seal().ok());
  const uint64_t sealed_size = f.size();
  REQUIRE(f.seal().ok());  // nothing new to vouch for: no second Commit
  CHECK(f.size() == sealed_size);
  f = MapFile{};
  const auto sealed = fixtures::read_bytes(path);
  REQUIRE(sealed.size() > unsealed.size());

  for (const auto* bytes : {&unsealed, &sealed}) {
    auto damaged = *bytes;
    damaged[first + 50] ^= 0x04;  // inside record 1, written in the same batch as 2 and 3
    const std::string copy = dir.file("copy.navmap");
    Map m;
    ReadReport r;
    const auto s = read_copy(copy, damaged, m, r);
    if (bytes == &unsealed) {
      // Nothing yet says the batch was durable: as after a crash mid-write.
      REQUIRE(s.ok());
      CHECK(r.torn_tail);
      CHECK(r.records == 0);
    } else {
      CHECK(contains(s.message, copy + ": byte " + std::to_string(first) + ": record 1: "));
      CHECK(contains(s.message, "it was durable"));
    }
  }
  Map m;
  ReadReport r;
  REQUIRE(mapstore::read_map(path, m, r).ok());
  CHECK(r.records == 4);
  CHECK(r.vouched_seq == 4);
  CHECK(m.key_scenes.size() == 3);
}

TEST_CASE("map file: opening a 1 km map (measured, not asserted)") {
  // One key scene a metre, the tests' key scene with ten odometry samples
  // between neighbours: about what a corridor route costs.
  TempDir dir;
  const std::string path = dir.file("1km.navmap");
  Map map;
  for (uint32_t id = 1; id <= 1000; ++id)
    REQUIRE(map.add_key_scene(fixtures::sample_key_scene(id, 1), true,
                              id == 1 ? mapstore::Trail{} : fixtures::sample_trail(id, 10))
                .empty());
  REQUIRE(mapstore::write_snapshot(path, map).ok());
  Map opened;
  mapstore::ReadReport r;
  const auto t0 = std::chrono::steady_clock::now();
  REQUIRE(mapstore::read_map(path, opened, r).ok());
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  CHECK(opened == map);
  MESSAGE("1 km map (1000 key scenes, ", fixtures::file_size(path), " bytes): opened in ", ms, " ms");
}
