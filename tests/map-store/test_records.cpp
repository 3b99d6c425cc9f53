// The map's editing rules and its record payloads: every field survives an
// encode and replay, encoders never write past the caller's buffer, and a
// short or inconsistent payload is an error, never a crash or a guess.
#include <doctest/doctest.h>

#include <algorithm>
#include <utility>

#include "map_fixtures.hpp"
#include "map_store/records.hpp"

namespace {

using mapstore::Map;
using mapstore::RecordType;

// Applies an encoded record to `map`, as replay does.
template <typename Encode>
std::string replay(Map& map, RecordType type, Encode&& encode) {
  const auto payload = mapstore::encoded(encode);
  return mapstore::apply_record(map, type, payload);
}

}  // namespace

TEST_CASE("records: every field of a key scene, sequence, location and place survives encode and replay") {
  Map live, replayed;
  const auto t2 = fixtures::sample_trail(2), t3 = fixtures::sample_trail(3, 9);
  for (uint32_t id = 1; id <= 3; ++id) {
    const auto k = fixtures::sample_key_scene(id, 1);
    const mapstore::Trail trail = id == 1 ? mapstore::Trail{} : (id == 2 ? t2 : t3);
    REQUIRE(live.add_key_scene(k, true, trail).empty());
    REQUIRE(replay(replayed, RecordType::KeyScene,
                   [&](std::span<uint8_t> o) { return mapstore::encode_key_scene(o, k, true, trail); })
                .empty());
  }
  // A key scene recorded alone, then appended to a second sequence.
  const auto k4 = fixtures::sample_key_scene(4, 2);
  REQUIRE(live.add_key_scene(k4, false, {}).empty());
  REQUIRE(live.append(2, 3, {}).empty());
  REQUIRE(live.append(2, 4, t2).empty());
  REQUIRE(replay(replayed, RecordType::KeyScene,
                 [&](std::span<uint8_t> o) { return mapstore::encode_key_scene(o, k4, false, {}); })
              .empty());
  REQUIRE(replay(replayed, RecordType::Append, [&](std::span<uint8_t> o) { return mapstore::encode_append(o, 2, 3, {}); })
              .empty());
  REQUIRE(replay(replayed, RecordType::Append, [&](std::span<uint8_t> o) { return mapstore::encode_append(o, 2, 4, t2); })
              .empty());
  const mapstore::Location loc{7, mapstore::LocationKind::Both, {2, 4}};
  const mapstore::Place place{"kitchen door", 3};
  REQUIRE(live.put_location(loc).empty());
  REQUIRE(live.put_place(place).empty());
  REQUIRE(live.split(1, 1, 3).empty());
  REQUIRE(replay(replayed, RecordType::Location, [&](std::span<uint8_t> o) { return mapstore::encode_location(o, loc); })
              .empty());
  REQUIRE(replay(replayed, RecordType::Place, [&](std::span<uint8_t> o) { return mapstore::encode_place(o, place); })
              .empty());
  REQUIRE(replay(replayed, RecordType::Split, [&](std::span<uint8_t> o) { return mapstore::encode_split(o, 1, 1, 3); })
              .empty());
  CHECK(replayed == live);

  // Spot checks that the comparison above covers real content.
  const auto* k2 = replayed.key_scene(2);
  REQUIRE(k2 != nullptr);
  CHECK(k2->frame.file == "frame_2.png");
  CHECK(k2->markers.size() == 11);
  CHECK(k2->markers[0].depth.known);
  CHECK(k2->markers[8].colour.histogram.size() == 960);
  CHECK(k2->thumbnail.pixels.size() == 64 * 48);
  REQUIRE(replayed.sequence(1) != nullptr);
  CHECK(replayed.sequence(1)->key_scenes == std::vector<uint32_t>{1, 2});
  CHECK(replayed.sequence(3)->key_scenes == std::vector<uint32_t>{2, 3});
  CHECK(replayed.sequence(3)->trails == std::vector<mapstore::Trail>{t3});

  // And the snapshot form of a sequence.
  Map snap;
  for (const auto& k : live.key_scenes) REQUIRE(snap.add_key_scene(k, false, {}).empty());
  for (const auto& s : live.sequences)
    REQUIRE(replay(snap, RecordType::Sequence, [&](std::span<uint8_t> o) { return mapstore::encode_sequence(o, s); })
                .empty());
  CHECK(snap.sequences == live.sequences);
}

TEST_CASE("records: an encoder reports the size it needs and never writes past a short buffer") {
  const auto k = fixtures::sample_key_scene(5, 1);
  const auto trail = fixtures::sample_trail(5);
  const std::size_t need = mapstore::encode_key_scene({}, k, true, trail);
  REQUIRE(need > 1000);
  std::vector<uint8_t> buf(need + 64, 0xAB);
  for (std::size_t cap : {std::size_t{0}, std::size_t{1}, need / 2, need - 1}) {
    std::fill(buf.begin(), buf.end(), 0xAB);
    CHECK(mapstore::encode_key_scene(std::span<uint8_t>(buf.data(), cap), k, true, trail) == need);
    CHECK(std::all_of(buf.begin() + static_cast<std::ptrdiff_t>(cap), buf.end(), [](uint8_t b) { return b == 0xAB; }));
  }
  CHECK(mapstore::encode_key_scene(std::span<uint8_t>(buf.data(), need), k, true, trail) == need);
}

TEST_CASE("records: every truncation of a payload is reported as malformed") {
  const auto k = fixtures::sample_key_scene(6, 1);
  const auto payload = mapstore::encoded([&](std::span<uint8_t> o) { return mapstore::encode_key_scene(o, k, true, {}); });
  for (std::size_t n = 0; n < payload.size(); ++n) {
    Map m;
    const std::string err = mapstore::apply_record(m, RecordType::KeyScene, std::span<const uint8_t>(payload).first(n));
    REQUIRE_MESSAGE(err.find("malformed key_scene payload") != std::string::npos, "length ", n, ": ", err);
    CHECK(m.key_scenes.empty());
  }
  Map extra;
  auto longer = payload;
  longer.push_back(0);
  CHECK(mapstore::apply_record(extra, RecordType::KeyScene, longer).find("malformed") != std::string::npos);
}

TEST_CASE("records: edits that teaching could never make are refused with what was wrong") {
  Map m;
  REQUIRE(m.add_key_scene(fixtures::sample_key_scene(1, 1), true, {}).empty());
  CHECK(m.add_key_scene(fixtures::sample_key_scene(1, 1), true, {}) == "duplicate key scene 1");
  CHECK(m.append(1, 9, {}) == "append of unknown key scene 9");
  CHECK(m.append(1, 1, {}).find("appended twice in a row") != std::string::npos);
  CHECK(m.add_key_scene(fixtures::sample_key_scene(2, 5), true, fixtures::sample_trail(2)) ==
        "odometry trail before the first key scene of sequence 5");
  CHECK(m.key_scene(2) == nullptr);  // a refused edit leaves nothing behind
  CHECK(m.sequence(5) == nullptr);
  CHECK(m.split(1, 0, 2).find("must leave two non-trivial parts") != std::string::npos);
  CHECK(m.split(4, 1, 2) == "split of unknown sequence 4");
  CHECK(m.put_location({1, mapstore::LocationKind::Convergence, {1, 8}}) == "location 1 names unknown key scene 8");
  CHECK(m.put_place({"", 1}) == "place without a name");
  CHECK(m.put_place({"door", 3}) == "place 'door' names unknown key scene 3");
  CHECK(m.put_sequence({2, {1}, {fixtures::sample_trail(1)}}).find("1 odometry trails for 1 key scenes") !=
        std::string::npos);
  // Places and locations are replaced by their key, not duplicated.
  REQUIRE(m.put_place({"door", 1}).empty());
  REQUIRE(m.put_place({"door", 1}).empty());
  CHECK(m.places.size() == 1);
}

// A descriptor shared by the key scenes that hold its marker: copies are
// references, reads never copy, a change copies first, so no copy sees
// another's change.
TEST_CASE("shared buffers: copies share the values, a change to one copies it first, equality is of the values") {
  mapstore::SharedBuffer<uint8_t> a = std::vector<uint8_t>{1, 2, 3};
  const mapstore::SharedBuffer<uint8_t> b = a;
  CHECK(b.shares(a));
  CHECK(b.data() == std::as_const(a).data());
  CHECK(b == std::vector<uint8_t>{1, 2, 3});
  a[0] = 9;  // a shared buffer: copied, b keeps its values
  CHECK_FALSE(b.shares(a));
  CHECK(b == std::vector<uint8_t>{1, 2, 3});
  CHECK(a == std::vector<uint8_t>{9, 2, 3});
  const mapstore::SharedBuffer<uint8_t> c = std::vector<uint8_t>{9, 2, 3};
  CHECK(c == a);  // equal values, not the same buffer
  CHECK_FALSE(c.shares(a));
  CHECK(mapstore::SharedBuffer<uint8_t>{} == std::vector<uint8_t>{});
  // Made ahead: its room is kept by a change that fits, and by clear() while unshared.
  auto r = mapstore::SharedBuffer<float>::reserved(960);
  const float* room = std::as_const(r).data();
  r.assign(960, 0.5f);
  CHECK(std::as_const(r).data() == room);
  r.clear();
  CHECK(r.empty());
  CHECK(r.capacity() == 960);
  // A copy's clear() empties the copy alone.
  mapstore::SharedBuffer<uint8_t> d = b;
  d.clear();
  CHECK(d.empty());
  CHECK(b.size() == 3);
}

// Replay shares a shared descriptor in from the key scene that stored it.
TEST_CASE("records: a shared descriptor replayed shares the buffers of the marker's earlier key scene") {
  Map map;
  auto first = fixtures::sample_key_scene(1, 1);
  auto second = fixtures::sample_key_scene(2, 1);
  for (std::size_t i = 0; i < second.markers.size(); ++i) {
    second.markers[i].id = first.markers[i].id;  // the same markers seen again
    second.markers[i].shared_descriptor = second.markers[i].kind != mapstore::MarkerKind::Rectangle;
  }
  const auto trail = fixtures::sample_trail(2);
  REQUIRE(replay(map, RecordType::KeyScene,
                 [&](std::span<uint8_t> out) { return mapstore::encode_key_scene(out, first, true, {}); }) == "");
  REQUIRE(replay(map, RecordType::KeyScene,
                 [&](std::span<uint8_t> out) { return mapstore::encode_key_scene(out, second, true, trail); }) == "");
  REQUIRE(map.key_scenes.size() == 2);
  int shared = 0;
  for (std::size_t i = 0; i < map.key_scenes[1].markers.size(); ++i) {
    const auto& now = map.key_scenes[1].markers[i];
    const auto& then = map.key_scenes[0].markers[i];
    if (now.kind == mapstore::MarkerKind::SsdPatch) shared += now.patch.pixels.shares(then.patch.pixels);
    if (now.kind == mapstore::MarkerKind::ColourPatch) shared += now.colour.histogram.shares(then.colour.histogram);
    CHECK(now.patch == then.patch);
    CHECK(now.colour == then.colour);
  }
  CHECK(shared == 10);
}
