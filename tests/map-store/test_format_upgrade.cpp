// Map format 4 beside the older versions: a version-3, -2 or -1 file reads
// with its meaning unchanged and is left as it is by readers, and by a
// writer that never appends (a session that only repeats); nothing is
// appended to it before MapFile::upgrade (navd: MapJournal::prepare at teach
// start) rewrites it as a version-4 snapshot and keeps the old file beside
// it (MAP.v2: a hard link, or a copy where link() is refused), so no file
// mixes versions, a rollback has its file, and a crash at any step of that
// loses nothing; a failed upgrade leaves the file byte for byte and is not
// retried behind the caller's back; a version newer than this build reads is
// refused by file and byte.
#include <doctest/doctest.h>

#include <sys/stat.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <optional>
#include <thread>

#include "map_fixtures.hpp"
#include "map_store/crc32c.hpp"
#include "map_store/map_file.hpp"
#include "pipeline/map_journal.hpp"

namespace {

using fixtures::TempDir;
using mapstore::Map;
using mapstore::MapFile;
using mapstore::ReadReport;
using mapstore::RecordType;

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

void set_version(std::vector<uint8_t>& file, uint32_t version) {
  std::memcpy(file.data() + 8, &version, 4);
  const uint32_t crc = mapstore::mask_crc(mapstore::crc32c(std::span<const uint8_t>(file.data(), 60)));
  std::memcpy(file.data() + 60, &crc, 4);
}

// Key scenes that use what format 2 gained after it was first written: a
// point marker's box corners (0x04), a rectangle on colour edges (0x02),
// and a descriptor shared with the key scene before (0x01).
mapstore::KeyScene flagged_key_scene(uint32_t id) {
  auto k = fixtures::sample_key_scene(id, 1);
  k.markers = {k.markers[0], k.markers[8], k.markers[10]};
  k.markers[0].id = 1;  // the same SSD patch tracked through every key scene
  k.markers[0].corners = {{{10.0f + id, 20.0f}, {31.0f + id, 20.0f}, {31.0f + id, 41.0f}, {10.0f + id, 41.0f}}};
  k.markers[0].shared_descriptor = id > 1;
  if (id > 1) k.markers[0].patch = {};
  k.markers[2].rectangle.colour_edges = true;
  k.thumbnail = {8, 6, std::vector<uint8_t>(48, static_cast<uint8_t>(id)), {}};
  return k;
}

// A map file as an older navd wrote it: these records under a header of
// `version`. Format 2's and 3's records are format 4's (these use neither
// of format 4's codings: raw templates, and a thumbnail either raw or coded
// by codec 1); format 1's key scenes are RecordType::KeySceneV1. `expected`
// is the map it describes.
std::vector<uint8_t> old_file(const std::string& path, uint32_t version, Map& expected) {
  {
    MapFile f;
    REQUIRE(MapFile::create(path, f).ok());
    for (uint32_t id = 1; id <= 3; ++id) {
      auto k = flagged_key_scene(id);
      if (version == 1) k = fixtures::sample_key_scene(id, 1);
      const auto trail = id == 1 ? mapstore::Trail{} : fixtures::sample_trail(id, 3);
      const auto payload = mapstore::encoded([&](std::span<uint8_t> o) {
        return version == 1 ? mapstore::encode_key_scene_v1(o, k, true, trail)
                            : mapstore::encode_key_scene_v3(o, k, true, trail);
      });
      const auto type = version == 1 ? RecordType::KeySceneV1 : RecordType::KeyScene;
      REQUIRE(f.append(type, payload).ok());
      REQUIRE(mapstore::apply_record(expected, type, payload).empty());
    }
    const auto place = mapstore::encoded([](std::span<uint8_t> o) { return mapstore::encode_place(o, {"lab", 2}); });
    REQUIRE(f.append(RecordType::Place, place).ok());
    REQUIRE(mapstore::apply_record(expected, RecordType::Place, place).empty());
    REQUIRE(f.seal().ok());
  }
  auto bytes = fixtures::read_bytes(path);
  set_version(bytes, version);
  fixtures::write_bytes(path, bytes);
  return bytes;
}

std::vector<uint8_t> key_scene_4() {
  auto k4 = flagged_key_scene(1);  // its descriptors in full: a format-1 map has no marker 1 to share with
  k4.id = 4;
  return mapstore::encoded([&](std::span<uint8_t> o) { return mapstore::encode_key_scene(o, k4, true, {}); });
}

// Opens for appending, upgrades (teach start), appends key scene 4, syncs,
// closes; the upgrade's note, if any.
std::string append_one(const std::string& path, Map& map, ReadReport& r) {
  MapFile f;
  const auto s = MapFile::open(path, map, r, f);
  REQUIRE_MESSAGE(s.ok(), s.message);
  const auto upgraded = f.upgrade();
  REQUIRE_MESSAGE(upgraded.ok(), upgraded.message);
  const auto payload = key_scene_4();
  REQUIRE(f.append(RecordType::KeyScene, payload).ok());
  const auto synced = f.sync();
  REQUIRE_MESSAGE(synced.ok(), synced.message);
  CHECK(f.version() == mapstore::kFormatVersion);
  REQUIRE(mapstore::apply_record(map, RecordType::KeyScene, payload).empty());
  return f.take_note();
}

// The key scenes of `m` without the last one appended by append_one.
Map without_key_scene_4(Map m) {
  m.key_scenes.pop_back();
  m.sequences[0].key_scenes.pop_back();
  m.sequences[0].trails.pop_back();
  return m;
}

}  // namespace

TEST_CASE("map format 4: a version-2 file reads with its meaning unchanged, and readers leave it version 2") {
  TempDir dir;
  const std::string path = dir.file("v2.navmap");
  Map expected;
  const auto bytes = old_file(path, 2, expected);
  Map m;
  ReadReport r;
  REQUIRE(mapstore::read_map(path, m, r).ok());
  CHECK(r.header.version == 2);
  CHECK(m == expected);
  // The flags' meaning: box corners, colour edges, a shared descriptor copied in.
  const auto& k2 = m.key_scene(2)->markers;
  CHECK(k2[0].corners[2].x == 33.0f);
  CHECK(k2[0].patch == m.key_scene(1)->markers[0].patch);
  CHECK(k2[2].rectangle.colour_edges);
  CHECK(mapstore::check_map(path).status.ok());
  CHECK(fixtures::read_bytes(path) == bytes);
}

TEST_CASE("map format 4: a session that only opens a version-3, -2 or -1 map (repeats) leaves the file byte for byte") {
  for (const uint32_t version : {3u, 2u, 1u}) {
    CAPTURE(version);
    TempDir dir;
    const std::string path = dir.file("old.navmap");
    Map expected;
    auto bytes = old_file(path, version, expected);
    // Unsealed, and a torn tail after it: neither the seal nor the cut is
    // written to an old file that nothing is appended to.
    bytes.resize(bytes.size() - mapstore::kRecordHeaderBytes);  // the seal's Commit record
    bytes.insert(bytes.end(), {1, 2, 3, 4, 5, 6, 7});
    fixtures::write_bytes(path, bytes);
    Map m;
    ReadReport r;
    {
      MapFile f;
      REQUIRE(MapFile::open(path, m, r, f).ok());
      CHECK(f.version() == version);
      CHECK(m == expected);
      CHECK(contains(r.note, "torn tail"));
      CHECK(contains(r.note, "left in this version-" + std::to_string(version) + " file until teaching upgrades it"));
      REQUIRE(f.sync().ok());
      REQUIRE(f.seal().ok());
    }
    // As navd opens it (the teach journal, opened at start and closed at
    // stop, its seal included).
    std::string note;
    auto j = pipeline::MapJournal::open(path, m, note);
    REQUIRE(j);
    CHECK(m == expected);
    REQUIRE((*j)->close().ok());
    j->reset();
    CHECK(fixtures::read_bytes(path) == bytes);
    CHECK_FALSE(std::filesystem::exists(path + ".v" + std::to_string(version)));
    CHECK_FALSE(std::filesystem::exists(mapstore::snapshot_temp_path(path)));
  }
}

TEST_CASE("map format 4: upgrade() of a version-3, -2 or -1 map makes it version 4 and keeps the old file as MAP.v3") {
  for (const uint32_t version : {3u, 2u, 1u}) {
    CAPTURE(version);
    TempDir dir;
    const std::string path = dir.file("old.navmap");
    const std::string kept = path + ".v" + std::to_string(version);
    Map expected;
    const auto bytes = old_file(path, version, expected);
    REQUIRE(::chmod(path.c_str(), 0600) == 0);
    Map live;
    ReadReport r;
    const std::string note = append_one(path, live, r);
    CHECK(note == path + ": upgraded from map format version " + std::to_string(version) +
                      " to 4 before teaching (5 records, written as a snapshot); the version-" +
                      std::to_string(version) + " file is kept as " + kept + " for an older navd");
    CHECK(r.header.version == version);  // the report describes the file as it was opened
    CHECK_FALSE(std::filesystem::exists(mapstore::snapshot_temp_path(path)));
    struct stat st {};
    REQUIRE(::stat(path.c_str(), &st) == 0);
    CHECK((st.st_mode & 0777) == 0600);
    // The kept file is the old one, byte for byte, and reads as it did.
    CHECK(fixtures::read_bytes(kept) == bytes);
    Map old;
    REQUIRE(mapstore::read_map(kept, old, r).ok());
    CHECK(r.header.version == version);
    CHECK(old == expected);

    Map m;
    REQUIRE(mapstore::read_map(path, m, r).ok());
    CHECK(r.header.version == 4);
    CHECK(r.records == 6);  // the snapshot (3 key scenes, their sequence, the place) and key scene 4
    CHECK(m == live);
    CHECK(without_key_scene_4(m) == expected);
    CHECK(mapstore::check_map(path).status.ok());
    // A version-4 file is not upgraded again, and the kept file stays.
    MapFile f;
    REQUIRE(MapFile::open(path, m, r, f).ok());
    REQUIRE(f.upgrade().ok());
    CHECK(f.take_note().empty());
    REQUIRE(f.append(RecordType::Place, mapstore::encoded([](std::span<uint8_t> o) {
                       return mapstore::encode_place(o, {"door", 4});
                     })).ok());
    REQUIRE(f.sync().ok());
    CHECK(f.take_note().empty());
    CHECK(fixtures::read_bytes(kept) == bytes);
  }
}

TEST_CASE("map format 4: MAP.v2 taken by another file: the old map is kept as MAP.v2.1") {
  TempDir dir;
  const std::string path = dir.file("v2.navmap");
  Map expected;
  const auto bytes = old_file(path, 2, expected);
  fixtures::write_bytes(path + ".v2", {'o', 't', 'h', 'e', 'r'});
  Map live;
  ReadReport r;
  CHECK(contains(append_one(path, live, r), "kept as " + path + ".v2.1 for"));
  CHECK(fixtures::read_bytes(path + ".v2.1") == bytes);
  CHECK(fixtures::read_bytes(path + ".v2") == std::vector<uint8_t>{'o', 't', 'h', 'e', 'r'});
}

TEST_CASE("map format 4: nothing is appended to an old map before its upgrade; a failed upgrade leaves it byte for byte") {
  TempDir dir;
  const std::string path = dir.file("v2.navmap");
  Map expected;
  const auto bytes = old_file(path, 2, expected);
  Map m;
  ReadReport r;
  MapFile f;
  REQUIRE(MapFile::open(path, m, r, f).ok());
  const auto refused = f.append(RecordType::KeyScene, key_scene_4());
  CHECK(refused.message == path + ": a version-2 map is not appended to until it is upgraded (MapFile::upgrade; navd "
                                  "does it at teach start)");
  REQUIRE(f.sync().ok());  // nothing was queued
  // The temp file's name taken by a directory: its exclusive create fails,
  // as it would on a full disk or a read-only directory (which root, who
  // runs CI, may write anyway).
  const std::string tmp = mapstore::snapshot_temp_path(path);
  REQUIRE(std::filesystem::create_directory(tmp));
  const auto s = f.upgrade();
  CHECK(contains(s.message, path + ": cannot upgrade from map format version 2 (the file is left as it was): cannot "
                                   "create " + tmp));
  CHECK(s.code == EEXIST);
  CHECK(f.version() == 2);
  CHECK(f.take_note().empty());
  CHECK_FALSE(f.append(RecordType::KeyScene, key_scene_4()).ok());
  CHECK(fixtures::read_bytes(path) == bytes);
  CHECK_FALSE(std::filesystem::exists(path + ".v2"));
  // Room again: the next upgrade (the next teach start) succeeds, and records follow it.
  std::filesystem::remove(tmp);
  REQUIRE(f.upgrade().ok());
  CHECK(f.version() == mapstore::kFormatVersion);
  REQUIRE(f.append(RecordType::KeyScene, key_scene_4()).ok());
  REQUIRE(f.sync().ok());
  CHECK(fixtures::read_bytes(path + ".v2") == bytes);
  Map back;
  REQUIRE(mapstore::read_map(path, back, r).ok());
  CHECK(without_key_scene_4(back) == expected);
}

TEST_CASE("map format 4: navd's journal upgrades at prepare() (teach start), not at a record; a failed prepare is tried once") {
  TempDir dir;
  const std::string path = dir.file("v3.navmap");
  Map expected;
  const auto bytes = old_file(path, 3, expected);
  std::vector<std::string> logged;
  pipeline::MapJournalConfig config;
  config.log = [&](const std::string& line) { logged.push_back(line); };
  auto k4 = flagged_key_scene(1);
  k4.id = 4;
  const std::string tmp = mapstore::snapshot_temp_path(path);
  {
    Map m;
    std::string note;
    auto j = pipeline::MapJournal::open(path, m, note, config);
    REQUIRE(j);
    auto& journal = **j;
    REQUIRE(std::filesystem::create_directory(tmp));  // the upgrade's temp cannot be made
    const auto failed = journal.prepare();
    REQUIRE_FALSE(failed.ok());
    CHECK(contains(failed.error().message, "cannot upgrade from map format version 3 (the file is left as it was)"));
    REQUIRE(logged.size() == 1);
    CHECK(logged[0] == failed.error().message);
    CHECK_FALSE(journal.failed());  // nothing was queued, nothing lost
    CHECK(journal.version() == 3);
    // A record pushed regardless (no teach start would be taken) is refused
    // by the file, once, without an upgrade behind the caller's back: the
    // temp is not tried again, no copy of the record is kept.
    REQUIRE(journal.key_scene(k4, true, {}) == 1);
    for (int i = 0; i < 2000 && !journal.failed(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(5));
    REQUIRE(journal.failed());
    CHECK(contains(journal.error(), "a version-3 map is not appended to until it is upgraded"));
    CHECK(journal.durable() == 0);
    CHECK_FALSE(journal.close().ok());
    CHECK(logged.size() == 1);
    CHECK(fixtures::read_bytes(path) == bytes);
    CHECK_FALSE(std::filesystem::exists(path + ".v3"));
  }
  std::filesystem::remove(tmp);
  logged.clear();
  Map m;
  std::string note;
  auto j = pipeline::MapJournal::open(path, m, note, config);
  REQUIRE(j);
  auto& journal = **j;
  REQUIRE(journal.prepare().ok());
  CHECK(journal.version() == mapstore::kFormatVersion);
  REQUIRE(logged.size() == 1);
  CHECK(contains(logged[0], "kept as " + path + ".v3 for an older navd"));
  CHECK(fixtures::read_bytes(path + ".v3") == bytes);
  REQUIRE(journal.prepare().ok());  // once is enough: nothing more is written or logged
  CHECK(logged.size() == 1);
  REQUIRE(journal.key_scene(k4, true, {}) == 1);
  REQUIRE(journal.place({"door", 4}) == 2);
  REQUIRE(journal.close().ok());
  CHECK(journal.stats().durable == 2);
  Map back;
  ReadReport r;
  REQUIRE(mapstore::read_map(path, back, r).ok());
  CHECK(r.header.version == mapstore::kFormatVersion);
  CHECK(back.key_scenes.size() == 4);
  REQUIRE(back.places.size() == 2);
  CHECK(back.places[1].key_scene == 4);
}

namespace {

int refuse_link_as_vfat(const char*, const char*) {
  errno = EPERM;
  return -1;
}

// The upgrade's link(2) refused, as on a filesystem without hard links, for
// one scope.
struct NoHardLinks {
  NoHardLinks() { mapstore::upgrade_link = refuse_link_as_vfat; }
  ~NoHardLinks() { mapstore::upgrade_link = ::link; }
};

// The copy's rename without replacing refused as by a filesystem that has
// no rename flags (EINVAL), for one scope.
struct NoRenameFlags {
  int (*const saved)(const char*, const char*) = mapstore::upgrade_rename_noreplace;
  NoRenameFlags() {
    mapstore::upgrade_rename_noreplace = [](const char*, const char*) {
      errno = EINVAL;
      return -1;
    };
  }
  ~NoRenameFlags() { mapstore::upgrade_rename_noreplace = saved; }
};

}  // namespace

TEST_CASE("map format 4: where link() is refused (vfat), the upgrade keeps the old file as a copy, also where rename has no flags; a crash's copy is reused") {
  TempDir dir;
  const std::string path = dir.file("v2.navmap");
  const std::string kept = path + ".v2";
  Map expected;
  const auto bytes = old_file(path, 2, expected);
  const NoHardLinks no_links;
  Map live;
  ReadReport r;
  const std::string note = append_one(path, live, r);
  CHECK(contains(note, "the version-2 file is kept as " + kept + " (a copy: no hard links here) for an older navd"));
  CHECK(fixtures::read_bytes(kept) == bytes);
  struct stat map_st {}, kept_st {};
  REQUIRE(::stat(path.c_str(), &map_st) == 0);
  REQUIRE(::stat(kept.c_str(), &kept_st) == 0);
  CHECK(map_st.st_nlink == 1);
  CHECK(kept_st.st_nlink == 1);
  CHECK(kept_st.st_mode == map_st.st_mode);
  CHECK_FALSE(std::filesystem::exists(kept + ".tmp"));
  Map back;
  REQUIRE(mapstore::read_map(path, back, r).ok());
  CHECK(r.header.version == mapstore::kFormatVersion);
  CHECK(without_key_scene_4(back) == expected);
  // A crash after the copy's rename, before the map's: the map is the
  // version-2 file again, MAP.v2 a copy of it; the next upgrade reuses it.
  fixtures::write_bytes(path, bytes);
  CHECK(contains(append_one(path, live, r), "kept as " + kept + " (a copy"));
  CHECK_FALSE(std::filesystem::exists(kept + ".1"));
  // A filesystem that also refuses rename's no-replace flag (EINVAL, some
  // FUSE and network ones): the copy still takes its name, and a name taken
  // by another file is still passed over for MAP.v2.1.
  fixtures::write_bytes(path, bytes);
  std::filesystem::remove(kept);
  std::optional<NoRenameFlags> no_flags(std::in_place);
  CHECK(contains(append_one(path, live, r), "kept as " + kept + " (a copy"));
  CHECK(fixtures::read_bytes(kept) == bytes);
  CHECK_FALSE(std::filesystem::exists(kept + ".tmp"));
  fixtures::write_bytes(path, bytes);
  fixtures::write_bytes(kept, {1, 2, 3});
  CHECK(contains(append_one(path, live, r), "kept as " + kept + ".1 (a copy"));
  CHECK(fixtures::read_bytes(kept + ".1") == bytes);
  CHECK(fixtures::read_bytes(kept) == std::vector<uint8_t>{1, 2, 3});
  no_flags.reset();
  // Any other refusal of link() is an error, not a copy.
  fixtures::write_bytes(path, bytes);
  std::filesystem::remove(kept);
  std::filesystem::remove(kept + ".1");
  mapstore::upgrade_link = [](const char*, const char*) {
    errno = EIO;
    return -1;
  };
  MapFile f;
  Map m;
  REQUIRE(MapFile::open(path, m, r, f).ok());
  const auto s = f.upgrade();
  CHECK(contains(s.message, "cannot keep the old map as " + kept));
  CHECK(fixtures::read_bytes(path) == bytes);
  CHECK_FALSE(std::filesystem::exists(kept));
  CHECK_FALSE(std::filesystem::exists(mapstore::snapshot_temp_path(path)));
}

TEST_CASE("map format 4: an upgrade killed at any step, or a crash after it, loses nothing") {
  TempDir dir;
  const std::string path = dir.file("v2.navmap");
  const std::string kept = path + ".v2", tmp = mapstore::snapshot_temp_path(path);
  Map expected;
  const auto v2 = old_file(path, 2, expected);
  // What the upgrade writes, from a run that completed: the snapshot alone,
  // the appended record cut off.
  std::vector<uint8_t> v3;
  {
    Map m;
    ReadReport r;
    append_one(path, m, r);
    v3 = fixtures::read_bytes(path);
    v3.resize(v3.size() - mapstore::kRecordHeaderBytes - key_scene_4().size());
    REQUIRE(fixtures::read_bytes(kept) == v2);
  }
  std::filesystem::remove(kept);
  // Opens (nothing written), upgrades (if old) and appends key scene 4, and
  // checks that the map is whole, the kept file the version-2 one, and the
  // temp file gone.
  auto reopen_and_append = [&](const std::string& removed_note) {
    Map m;
    ReadReport r;
    const std::string note = append_one(path, m, r);
    CHECK(contains(r.note, removed_note));
    CHECK(without_key_scene_4(m) == expected);
    Map back;
    REQUIRE(mapstore::read_map(path, back, r).ok());
    CHECK(r.header.version == 4);
    CHECK(back == m);
    CHECK(fixtures::read_bytes(kept) == v2);
    CHECK_FALSE(std::filesystem::exists(tmp));
    return note;
  };

  // Killed while writing the temp file (before the link and the rename):
  // the version-2 file is whole and not yet kept; the partial temp goes at
  // the next open, and the next upgrade runs again (tried at every 8th
  // cut: each costs four fsyncs).
  int tried = 0;
  for (std::size_t cut = 0; cut <= v3.size(); cut += cut < 80 ? 1 : 37, ++tried) {
    CAPTURE(cut);
    fixtures::write_bytes(path, v2);
    std::filesystem::remove(kept);
    fixtures::write_bytes(tmp, std::vector<uint8_t>(v3.begin(), v3.begin() + static_cast<std::ptrdiff_t>(cut)));
    Map m;
    ReadReport r;
    {
      MapFile f;
      REQUIRE(MapFile::open(path, m, r, f).ok());  // a repeat-only session: the temp goes, the map stays
    }
    CHECK(m == expected);
    CHECK(fixtures::read_bytes(path) == v2);
    CHECK_FALSE(std::filesystem::exists(tmp));
    if (tried % 8 != 0 && cut != v3.size()) continue;
    fixtures::write_bytes(tmp, std::vector<uint8_t>(v3.begin(), v3.begin() + static_cast<std::ptrdiff_t>(cut)));
    CHECK(contains(reopen_and_append("removed " + tmp), "upgraded from map format version 2"));
  }
  // Killed after the old file was linked as MAP.v2, before the rename: the
  // map is still the version-2 file; the next upgrade finds MAP.v2 is that
  // very file and keeps it (no MAP.v2.1).
  fixtures::write_bytes(path, v2);
  std::filesystem::remove(kept);
  REQUIRE(::link(path.c_str(), kept.c_str()) == 0);
  fixtures::write_bytes(tmp, v3);
  CHECK(contains(reopen_and_append("removed " + tmp), "kept as " + kept + " for"));
  CHECK_FALSE(std::filesystem::exists(kept + ".1"));
  // Killed after the rename (before the first record was written): the new
  // file is the map, not upgraded again, and MAP.v2 is the old one.
  fixtures::write_bytes(path, v3);
  fixtures::write_bytes(kept, v2);
  CHECK(reopen_and_append("").empty());
  // Killed while appending to the upgraded file: a torn tail of the version-3
  // journal, cut off; the upgrade's snapshot stays whole.
  const auto appended = fixtures::read_bytes(path);
  for (std::size_t cut = v3.size(); cut < appended.size(); cut += 11) {
    CAPTURE(cut);
    fixtures::write_bytes(path, std::vector<uint8_t>(appended.begin(), appended.begin() + static_cast<std::ptrdiff_t>(cut)));
    Map m;
    ReadReport r;
    MapFile f;
    REQUIRE(MapFile::open(path, m, r, f).ok());
    CHECK(m == expected);
    CHECK((cut == v3.size() || contains(r.note, "torn tail")));
  }
}

TEST_CASE("map format 4: a version this build does not read is refused naming the file, and the file is left alone") {
  TempDir dir;
  const std::string path = dir.file("v5.navmap");
  Map expected;
  auto bytes = old_file(path, 2, expected);
  for (const uint32_t version : {5u, 0u}) {
    CAPTURE(version);
    set_version(bytes, version);
    fixtures::write_bytes(path, bytes);
    Map m;
    ReadReport r;
    const auto s = mapstore::read_map(path, m, r);
    CHECK(contains(s.message, path + ": byte 8: map format version " + std::to_string(version) +
                                  "; this build of navd reads versions 1 to 4"));
    CHECK(contains(s.message, "newer navd") == (version == 5));
    MapFile f;
    const auto o = MapFile::open(path, m, r, f);
    CHECK(o.message == s.message);
    CHECK_FALSE(f.is_open());
    CHECK(fixtures::read_bytes(path) == bytes);
    CHECK_FALSE(std::filesystem::exists(mapstore::snapshot_temp_path(path)));
  }
}

// A crash while the upgrade copied the old file (no hard links) leaves its
// temp: the next open of the map removes it, and says so in its note; other
// files beside the map are left alone.
TEST_CASE("map format 4: a copy's temp left by a crash during the upgrade's copy is removed at the next open, with one line") {
  TempDir dir;
  const std::string path = dir.file("v3.navmap");
  Map expected;
  const auto bytes = old_file(path, 3, expected);
  const std::vector<uint8_t> part(bytes.begin(), bytes.begin() + static_cast<std::ptrdiff_t>(bytes.size() / 2));
  fixtures::write_bytes(path + ".v3.tmp", part);
  fixtures::write_bytes(path + ".v3.1.tmp", part);
  const std::vector<std::string> others = {path + ".v3", path + ".v3x.tmp", path + ".vv3.tmp", path + ".v3.tmp.1",
                                           dir.file("other.navmap.v3.tmp")};
  for (const auto& o : others) fixtures::write_bytes(o, {7});
  {
    MapFile f;
    Map m;
    ReadReport r;
    REQUIRE(MapFile::open(path, m, r, f).ok());
    CHECK(m == expected);
    CHECK(contains(r.note, "removed " + path + ".v3.tmp, left by an upgrade interrupted while it copied the old map"));
    CHECK(contains(r.note, "removed " + path + ".v3.1.tmp, left by an upgrade"));
  }
  CHECK_FALSE(std::filesystem::exists(path + ".v3.tmp"));
  CHECK_FALSE(std::filesystem::exists(path + ".v3.1.tmp"));
  for (const auto& o : others) CHECK(fixtures::read_bytes(o) == std::vector<uint8_t>{7});
  CHECK(fixtures::read_bytes(path) == bytes);  // opening an old map still writes nothing to it
  // Nothing left: nothing said.
  MapFile f;
  Map m;
  ReadReport r;
  REQUIRE(MapFile::open(path, m, r, f).ok());
  CHECK_FALSE(contains(r.note, "removed"));
  // The upgrade then keeps the old file as a copy, as ever.
  const NoHardLinks no_links;
  REQUIRE(f.upgrade().ok());
  CHECK(fixtures::read_bytes(path + ".v3.1") == bytes);  // MAP.v3 is another file here
}
