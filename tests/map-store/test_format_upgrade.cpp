// Map format 3 beside the older versions: a version-2 (or 1) file reads with
// its meaning unchanged and is left as it is by readers; opening it for
// appending first rewrites it as a version-3 snapshot, so no file mixes
// versions, and a crash at any step of that loses nothing; a version newer
// than this build reads is refused by file and byte.
#include <doctest/doctest.h>

#include <sys/stat.h>

#include <cstring>
#include <filesystem>

#include "map_fixtures.hpp"
#include "map_store/crc32c.hpp"
#include "map_store/map_file.hpp"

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
// `version`. Format 2's records are format 3's; format 1's key scenes are
// RecordType::KeySceneV1. `expected` is the map it describes.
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
                            : mapstore::encode_key_scene(o, k, true, trail);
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

// Opens for appending (which upgrades), appends key scene 4, closes.
void append_one(const std::string& path, Map& map, ReadReport& r) {
  MapFile f;
  const auto s = MapFile::open(path, map, r, f);
  REQUIRE_MESSAGE(s.ok(), s.message);
  auto k4 = flagged_key_scene(1);  // its descriptors in full: a format-1 map has no marker 1 to share with
  k4.id = 4;
  const auto payload =
      mapstore::encoded([&](std::span<uint8_t> o) { return mapstore::encode_key_scene(o, k4, true, {}); });
  REQUIRE(f.append(RecordType::KeyScene, payload).ok());
  REQUIRE(f.sync().ok());
  REQUIRE(mapstore::apply_record(map, RecordType::KeyScene, payload).empty());
}

}  // namespace

TEST_CASE("map format 3: a version-2 file reads with its meaning unchanged, and readers leave it version 2") {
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

TEST_CASE("map format 3: opening a version-2 or version-1 file for appending upgrades it to a version-3 snapshot first") {
  for (const uint32_t version : {2u, 1u}) {
    CAPTURE(version);
    TempDir dir;
    const std::string path = dir.file("old.navmap");
    Map expected;
    old_file(path, version, expected);
    REQUIRE(::chmod(path.c_str(), 0600) == 0);
    Map live;
    ReadReport r;
    append_one(path, live, r);
    CHECK(contains(r.note, path + ": upgraded from map format version " + std::to_string(version) + " to 3 (5 records"));
    CHECK(r.header.version == 3);
    CHECK(r.records == 5);  // as a snapshot: 3 key scenes, their sequence, the place
    CHECK_FALSE(std::filesystem::exists(mapstore::snapshot_temp_path(path)));
    struct stat st {};
    REQUIRE(::stat(path.c_str(), &st) == 0);
    CHECK((st.st_mode & 0777) == 0600);

    Map m;
    REQUIRE(mapstore::read_map(path, m, r).ok());
    CHECK(r.header.version == 3);
    CHECK(m == live);
    Map old_part = m;
    old_part.key_scenes.pop_back();
    old_part.sequences[0].key_scenes.pop_back();
    old_part.sequences[0].trails.pop_back();
    CHECK(old_part == expected);
    CHECK(mapstore::check_map(path).status.ok());
    // A version-3 file is not upgraded again.
    MapFile f;
    REQUIRE(MapFile::open(path, m, r, f).ok());
    CHECK_FALSE(contains(r.note, "upgraded"));
  }
}

TEST_CASE("map format 3: an upgrade cut off at any byte, or a crash after it, loses nothing") {
  TempDir dir;
  const std::string path = dir.file("v2.navmap");
  Map expected;
  const auto v2 = old_file(path, 2, expected);
  // What the upgrade writes, from a run that completed.
  Map upgraded_map;
  ReadReport r;
  {
    MapFile f;
    REQUIRE(MapFile::open(path, upgraded_map, r, f).ok());
  }
  const auto v3 = fixtures::read_bytes(path);
  REQUIRE(upgraded_map == expected);

  // Killed while writing the temp file (before its rename): the version-2
  // file is whole, the partial temp goes, and the upgrade starts over.
  const std::string tmp = mapstore::snapshot_temp_path(path);
  for (std::size_t cut = 0; cut <= v3.size(); cut += cut < 80 ? 1 : 37) {
    CAPTURE(cut);
    fixtures::write_bytes(path, v2);
    fixtures::write_bytes(tmp, std::vector<uint8_t>(v3.begin(), v3.begin() + static_cast<std::ptrdiff_t>(cut)));
    Map m;
    MapFile f;
    const auto s = MapFile::open(path, m, r, f);
    REQUIRE_MESSAGE(s.ok(), s.message);
    CHECK(m == expected);
    CHECK(r.header.version == 3);
    CHECK(contains(r.note, "removed " + tmp));
  }
  // Killed after the rename: the new file is the map, not upgraded again.
  fixtures::write_bytes(path, v3);
  {
    Map m;
    MapFile f;
    REQUIRE(MapFile::open(path, m, r, f).ok());
    CHECK(m == expected);
    CHECK(r.note.empty());
  }
  // Killed while appending to the upgraded file: a torn tail of the version-3
  // journal, cut off; the upgrade's snapshot stays whole.
  Map live;
  append_one(path, live, r);
  const auto appended = fixtures::read_bytes(path);
  for (std::size_t cut = v3.size(); cut < appended.size(); cut += 11) {
    CAPTURE(cut);
    fixtures::write_bytes(path, std::vector<uint8_t>(appended.begin(), appended.begin() + static_cast<std::ptrdiff_t>(cut)));
    Map m;
    MapFile f;
    REQUIRE(MapFile::open(path, m, r, f).ok());
    CHECK(m == expected);
    CHECK((cut == v3.size() || contains(r.note, "torn tail")));
  }
}

TEST_CASE("map format 3: a version this build does not read is refused naming the file, and the file is left alone") {
  TempDir dir;
  const std::string path = dir.file("v4.navmap");
  Map expected;
  auto bytes = old_file(path, 2, expected);
  for (const uint32_t version : {4u, 0u}) {
    CAPTURE(version);
    set_version(bytes, version);
    fixtures::write_bytes(path, bytes);
    Map m;
    ReadReport r;
    const auto s = mapstore::read_map(path, m, r);
    CHECK(contains(s.message, path + ": byte 8: map format version " + std::to_string(version) +
                                  "; this build of navd reads versions 1 to 3"));
    CHECK(contains(s.message, "newer navd") == (version == 4));
    MapFile f;
    const auto o = MapFile::open(path, m, r, f);
    CHECK(o.message == s.message);
    CHECK_FALSE(f.is_open());
    CHECK(fixtures::read_bytes(path) == bytes);
    CHECK_FALSE(std::filesystem::exists(mapstore::snapshot_temp_path(path)));
  }
}
