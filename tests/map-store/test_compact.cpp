// Format 2's compact key scenes: the thumbnail codec (close to the original,
// a fraction of its size, every damaged stream refused), descriptors stored
// once per marker and shared by later key scenes, and format-1 key scene
// records still read; format 4's range-coded thumbnails and SSD templates,
// lossless over format 3's.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>

#include "map_fixtures.hpp"
#include "map_store/map_file.hpp"
#include "map_store/records.hpp"
#include "map_store/thumbnail.hpp"

namespace {

using mapstore::Map;
using mapstore::RecordType;

// A corridor-like view: a floor-to-ceiling gradient, a dark door, a bright
// poster with stripes, a little pixel noise.
std::vector<uint8_t> view(int w, int h) {
  std::vector<uint8_t> p(static_cast<std::size_t>(w) * h);
  uint32_t noise = 12345;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      double v = 60 + 120.0 * y / h;
      if (x > 8 && x < 20 && y > 10 && y < 44) v = 40;
      if (x > 34 && x < 54 && y > 8 && y < 24) v = (x / 3) % 2 ? 220 : 150;
      noise = noise * 1664525u + 1013904223u;
      v += static_cast<double>(noise >> 29) - 3.5;
      p[static_cast<std::size_t>(y) * w + x] = static_cast<uint8_t>(std::clamp(v, 0.0, 255.0));
    }
  return p;
}

double mean_abs_error(const std::vector<uint8_t>& a, const std::vector<uint8_t>& b) {
  double e = 0;
  for (std::size_t i = 0; i < a.size(); ++i) e += std::abs(static_cast<int>(a[i]) - static_cast<int>(b[i]));
  return e / static_cast<double>(a.size());
}

template <typename Encode>
std::string replay(Map& map, RecordType type, Encode&& encode) {
  const auto payload = mapstore::encoded(encode);
  return mapstore::apply_record(map, type, payload);
}

}  // namespace

TEST_CASE("thumbnail codec: a 64 x 48 view in a fraction of its bytes, close to the original; odd sizes too") {
  for (const auto& [w, h] : {std::pair{64, 48}, std::pair{37, 21}}) {
    const auto raw = view(w, h);
    std::vector<uint8_t> coded, decoded;
    mapstore::encode_thumbnail(raw, w, h, mapstore::kThumbnailQuality, coded);
    REQUIRE(mapstore::decode_thumbnail(coded, w, h, decoded));
    REQUIRE(decoded.size() == raw.size());
    const double err = mean_abs_error(raw, decoded);
    MESSAGE(w << " x " << h << ": " << coded.size() << " bytes of " << raw.size() << ", mean error " << err);
    CHECK(err < 5.0);
    CHECK(coded.size() * 3 < raw.size());
    // Deterministic: the same pixels code to the same bytes.
    std::vector<uint8_t> again;
    mapstore::encode_thumbnail(raw, w, h, mapstore::kThumbnailQuality, again);
    CHECK(again == coded);
  }
}

TEST_CASE("thumbnail codec: every truncation, an extra byte, a wrong size and noise are refused or decoded whole") {
  const auto raw = view(64, 48);
  std::vector<uint8_t> coded, out;
  mapstore::encode_thumbnail(raw, 64, 48, 60, coded);
  for (std::size_t n = 0; n < coded.size(); ++n)
    CHECK_FALSE(mapstore::decode_thumbnail(std::span<const uint8_t>(coded).first(n), 64, 48, out));
  auto longer = coded;
  longer.push_back(0);
  CHECK_FALSE(mapstore::decode_thumbnail(longer, 64, 48, out));
  CHECK_FALSE(mapstore::decode_thumbnail(coded, 64, 56, out));  // more blocks than were coded
  // A size its bytes cannot hold is refused before any pixel is sized (the
  // map reader's fuzzer found 77 bytes claiming 65535 x 65535: 4 GB).
  std::vector<uint8_t> unsized;
  CHECK_FALSE(mapstore::decode_thumbnail(coded, 65535, 65535, unsized));
  CHECK(unsized.capacity() == 0);
  auto bad = coded;
  bad[0] = 0;  // quality 0
  CHECK_FALSE(mapstore::decode_thumbnail(bad, 64, 48, out));
  // Random bytes never crash; when they happen to decode, it is a whole image.
  uint32_t s = 7;
  for (int trial = 0; trial < 200; ++trial) {
    std::vector<uint8_t> junk(1 + trial % 300);
    for (auto& b : junk) b = static_cast<uint8_t>((s = s * 1103515245u + 12345u) >> 24);
    junk[0] = 50;
    if (mapstore::decode_thumbnail(junk, 64, 48, out)) CHECK(out.size() == 64u * 48u);
  }
}

TEST_CASE("compact key scenes: shared descriptors and coded thumbnails replay to the live map, in far fewer bytes") {
  Map live, replayed;
  std::size_t compact = 0, full = 0;
  for (uint32_t id = 1; id <= 3; ++id) {
    auto k = fixtures::sample_key_scene(id, 1);
    k.thumbnail.pixels = view(64, 48);
    mapstore::compress_thumbnail(k.thumbnail);
    const auto thumbnail = k.thumbnail;
    CHECK(thumbnail.coded.size() * 3 < thumbnail.pixels.size());
    // From the second key scene on, the first one's SSD and colour markers
    // are tracked still: their ids again, descriptors shared.
    if (id > 1)
      for (auto& m : k.markers) {
        if (m.kind == mapstore::MarkerKind::Rectangle) continue;
        m.id -= (id - 1) * 100;
        m.patch = {};
        m.colour = {};
        m.shared_descriptor = true;
      }
    const mapstore::Trail trail = id == 1 ? mapstore::Trail{} : fixtures::sample_trail(id);
    compact += mapstore::encode_key_scene({}, k, true, trail);
    REQUIRE(live.add_key_scene(k, true, trail).empty());
    full += mapstore::encode_key_scene_v1({}, live.key_scenes.back(), true, trail);
    REQUIRE(replay(replayed, RecordType::KeyScene,
                   [&](std::span<uint8_t> o) { return mapstore::encode_key_scene(o, k, true, trail); })
                .empty());
    // The live map holds every descriptor, as the first key scene stored it.
    const auto& added = live.key_scenes.back();
    CHECK(added.markers[0].patch == live.key_scenes.front().markers[0].patch);
    CHECK(added.markers[8].colour == live.key_scenes.front().markers[8].colour);
    CHECK(added.thumbnail == thumbnail);
  }
  CHECK(replayed == live);
  MESSAGE("three key scenes: " << compact << " bytes compact, " << full << " as format 1");
  CHECK(compact * 2 < full);

  // A snapshot of it writes the same compact records and reads back equal.
  fixtures::TempDir dir;
  const std::string path = dir.file("compact.navmap");
  REQUIRE(mapstore::write_snapshot(path, live).ok());
  Map snap;
  mapstore::ReadReport report;
  REQUIRE(mapstore::read_map(path, snap, report).ok());
  CHECK(snap == live);
  CHECK(report.header.version == mapstore::kFormatVersion);
}

TEST_CASE("compact key scenes: a shared descriptor no earlier key scene holds, or of a rectangle, is refused") {
  Map m;
  auto k = fixtures::sample_key_scene(1, 1);
  k.markers[0].shared_descriptor = true;
  k.markers[0].patch = {};
  CHECK(replay(m, RecordType::KeyScene, [&](std::span<uint8_t> o) { return mapstore::encode_key_scene(o, k, true, {}); })
            .find("shared descriptor of a marker no earlier key scene holds: marker 100") != std::string::npos);
  CHECK(m.key_scenes.empty());
  auto r = fixtures::sample_key_scene(2, 1);
  r.markers[10].shared_descriptor = true;  // a rectangle: flagged in the file is malformed
  auto payload = mapstore::encoded([&](std::span<uint8_t> o) { return mapstore::encode_key_scene(o, r, true, {}); });
  // The encoder never writes the flag for a rectangle; set it by hand.
  const auto p = mapstore::encoded([&](std::span<uint8_t> o) {
    auto plain = r;
    plain.markers[10].shared_descriptor = false;
    return mapstore::encode_key_scene(o, plain, true, {});
  });
  CHECK(payload == p);
  CHECK(m.add_key_scene(r, true, {}) == "shared descriptor of rectangle marker 210");
}

TEST_CASE("compact key scenes: a format-1 key scene record still replays, every descriptor and raw pixels") {
  const auto k = fixtures::sample_key_scene(4, 1);
  Map a, b;
  REQUIRE(replay(a, RecordType::KeySceneV1, [&](std::span<uint8_t> o) { return mapstore::encode_key_scene_v1(o, k, true, {}); })
              .empty());
  REQUIRE(replay(b, RecordType::KeyScene, [&](std::span<uint8_t> o) { return mapstore::encode_key_scene(o, k, true, {}); })
              .empty());
  CHECK(a == b);
  CHECK(a.key_scenes[0] == k);
  // The two layouts are not interchangeable: read as the other, each is malformed.
  Map c;
  CHECK(replay(c, RecordType::KeyScene, [&](std::span<uint8_t> o) { return mapstore::encode_key_scene_v1(o, k, true, {}); })
            .find("malformed") != std::string::npos);
}

TEST_CASE("compact key scenes: a point marker's box in four floats, a rectangle's colour edges; bit for bit") {
  auto k = fixtures::sample_key_scene(5, 1);
  const auto size_of = [](const mapstore::KeyScene& s) {
    return mapstore::encoded([&](std::span<uint8_t> o) { return mapstore::encode_key_scene(o, s, true, {}); }).size();
  };
  std::size_t squares = 0, rect = k.markers.size();
  for (std::size_t i = 0; i < k.markers.size(); ++i) {
    auto& m = k.markers[i];
    if (m.kind == mapstore::MarkerKind::Rectangle) {
      rect = i;
      continue;
    }
    // The Teacher's patch square about its centre (pipeline::to_stored).
    const float x = 100.3f + static_cast<float>(i), y = 61.7f, h = 10.5f;
    m.corners = {{{x - h, y - h}, {x + h, y - h}, {x + h, y + h}, {x - h, y + h}}};
    ++squares;
  }
  REQUIRE(squares > 0);
  REQUIRE(rect < k.markers.size());
  k.markers[rect].rectangle.colour_edges = true;
  Map a;
  REQUIRE(replay(a, RecordType::KeyScene, [&](std::span<uint8_t> o) { return mapstore::encode_key_scene(o, k, true, {}); })
              .empty());
  CHECK(a.key_scenes[0] == k);  // every corner bit for bit, the flag kept
  // 16 bytes fewer per box than its four corners.
  auto skewed = k;
  for (auto& m : skewed.markers)
    if (m.kind != mapstore::MarkerKind::Rectangle) m.corners[2].x += 0.25f;  // no longer a box
  CHECK(size_of(skewed) == size_of(k) + 16 * squares);
  Map b;
  REQUIRE(replay(b, RecordType::KeyScene, [&](std::span<uint8_t> o) { return mapstore::encode_key_scene(o, skewed, true, {}); })
              .empty());
  CHECK(b.key_scenes[0] == skewed);
  // A rectangle flagged as a box is malformed.
  const auto payload = mapstore::encoded([&](std::span<uint8_t> o) { return mapstore::encode_key_scene(o, k, true, {}); });
  std::size_t flags_at = 0;
  {
    auto plain = k;
    plain.markers[rect].rectangle.colour_edges = false;
    const auto p = mapstore::encoded([&](std::span<uint8_t> o) { return mapstore::encode_key_scene(o, plain, true, {}); });
    REQUIRE(p.size() == payload.size());
    const auto diff = std::mismatch(p.begin(), p.end(), payload.begin());
    REQUIRE(diff.first != p.end());
    flags_at = static_cast<std::size_t>(diff.first - p.begin());
    CHECK(payload[flags_at] == 0x02);
  }
  auto bad = payload;
  bad[flags_at] = 0x04;
  Map c;
  CHECK(mapstore::apply_record(c, RecordType::KeyScene, bad).find("malformed") != std::string::npos);
}

TEST_CASE("format 4: range-coded thumbnails decode to the pixels of codec 1, smaller; every damaged stream refused") {
  const auto raw = view(64, 48);
  std::vector<uint8_t> golomb, range, a, b;
  mapstore::encode_thumbnail(raw, 64, 48, 40, golomb, mapstore::ThumbnailCodec::Dct);
  mapstore::encode_thumbnail(raw, 64, 48, 40, range);
  CHECK(mapstore::thumbnail_codec(golomb) == mapstore::ThumbnailCodec::Dct);
  CHECK(mapstore::thumbnail_codec(range) == mapstore::ThumbnailCodec::DctRange);
  REQUIRE(mapstore::decode_thumbnail(golomb, 64, 48, a));
  REQUIRE(mapstore::decode_thumbnail(range, 64, 48, b));
  CHECK(a == b);  // the same levels: what the relocaliser and the contact sheet see is unchanged
  MESSAGE("64 x 48 at quality 40: codec 1 " << golomb.size() << " bytes, codec 2 " << range.size());
  CHECK(range.size() < golomb.size());
  std::vector<uint8_t> out;
  for (std::size_t n = 0; n < range.size(); ++n)
    CHECK_FALSE(mapstore::decode_thumbnail(std::span<const uint8_t>(range).first(n), 64, 48, out));
  auto longer = range;
  longer.push_back(0);
  CHECK_FALSE(mapstore::decode_thumbnail(longer, 64, 48, out));
  CHECK_FALSE(mapstore::decode_thumbnail(range, 64, 56, out));
  std::vector<uint8_t> unsized;
  CHECK_FALSE(mapstore::decode_thumbnail(range, 65535, 65535, unsized));
  CHECK(unsized.capacity() == 0);
  // A flat 1024 x 1024 view, the largest codec 2 takes, in very few bytes:
  // the size bound must not refuse it.
  const std::vector<uint8_t> flat(1024 * 1024, 90);
  std::vector<uint8_t> coded_flat, decoded_flat;
  mapstore::encode_thumbnail(flat, 1024, 1024, 40, coded_flat);
  REQUIRE(mapstore::decode_thumbnail(coded_flat, 1024, 1024, decoded_flat));
  CHECK(std::all_of(decoded_flat.begin(), decoded_flat.end(), [&](uint8_t v) { return v == decoded_flat[0]; }));
  CHECK(std::abs(decoded_flat[0] - 90) <= 8);
  MESSAGE("flat 1024 x 1024: " << coded_flat.size() << " bytes");
  // Flipped bytes: refused or decoded to the right size, never a crash.
  for (std::size_t i = 1; i < range.size(); ++i) {
    auto junk = range;
    junk[i] ^= 0x5a;
    if (mapstore::decode_thumbnail(junk, 64, 48, out)) CHECK(out.size() == 64u * 48u);
  }
}

TEST_CASE("format 4: SSD templates range-coded in key scene records, bit for bit; a template the coding cannot shrink stays raw") {
  auto k = fixtures::sample_key_scene(1, 1);
  // A view's template (smooth, some noise), and one of noise only.
  const auto smooth = view(21, 21);
  k.markers[0].patch.pixels = smooth;
  uint32_t noise = 99;
  for (auto& p : k.markers[1].patch.pixels) {
    noise = noise * 1664525u + 1013904223u;
    p = static_cast<uint8_t>(noise >> 24);
  }
  const auto v4 = mapstore::encoded([&](std::span<uint8_t> o) { return mapstore::encode_key_scene(o, k, true, {}); });
  const auto v3 = mapstore::encoded([&](std::span<uint8_t> o) { return mapstore::encode_key_scene_v3(o, k, true, {}); });
  MESSAGE("key scene record, 8 templates: " << v4.size() << " bytes coded, " << v3.size() << " raw");
  CHECK(v4.size() + 8 * 100 < v3.size());
  Map a, b;
  REQUIRE(mapstore::apply_record(a, RecordType::KeyScene, v4).empty());
  REQUIRE(mapstore::apply_record(b, RecordType::KeyScene, v3).empty());
  CHECK(a == b);
  CHECK(a.key_scenes[0].markers[0].patch.pixels == smooth);
  CHECK(a.key_scenes[0].markers[1].patch == k.markers[1].patch);
  const auto& noisy = k.markers[1].patch.pixels;  // stored raw: its bytes are in the record as they are
  CHECK(std::search(v4.begin(), v4.end(), noisy.begin(), noisy.end()) != v4.end());
  CHECK(std::search(v4.begin(), v4.end(), smooth.begin(), smooth.end()) == v4.end());
  // The encoder fits what it says in a slot of exactly that size, and
  // reports the size it needs when the slot is short.
  std::vector<uint8_t> slot(v4.size());
  CHECK(mapstore::encode_key_scene(slot, k, true, {}) == v4.size());
  CHECK(slot == v4);
  std::vector<uint8_t> small(v4.size() / 2);
  CHECK(mapstore::encode_key_scene(small, k, true, {}) == v4.size());
  // Every byte flipped: refused or a whole key scene, never a crash.
  for (std::size_t i = 0; i < v4.size(); ++i) {
    auto junk = v4;
    junk[i] ^= 0x21;
    Map m;
    if (mapstore::apply_record(m, RecordType::KeyScene, junk).empty()) CHECK(m.key_scenes.size() == 1);
  }
  // Cut short anywhere: refused.
  for (std::size_t n = 0; n < v4.size(); n += 7) {
    Map m;
    CHECK_FALSE(mapstore::apply_record(m, RecordType::KeyScene, std::span<const uint8_t>(v4).first(n)).empty());
  }
}

TEST_CASE("deferred decoding: an open that leaves templates and thumbnails coded checks every CRC, decodes to the eager map, "
          "and a bad stream is named at decode") {
  fixtures::TempDir dir;
  const std::string path = dir.file("deferred.navmap");
  // Three key scenes: view-like templates (range-coded), the first tracked
  // through all three (shared), coded thumbnails.
  {
    mapstore::MapFile f;
    REQUIRE(mapstore::MapFile::create(path, f).ok());
    for (uint32_t id = 1; id <= 3; ++id) {
      auto k = fixtures::sample_key_scene(id, 1);
      for (std::size_t i = 0; i < 8; ++i) {
        k.markers[i].patch.pixels = view(21, 21);
        std::rotate(k.markers[i].patch.pixels.begin(), k.markers[i].patch.pixels.begin() + 7 * i + id,
                    k.markers[i].patch.pixels.end());
      }
      k.markers[0].id = 1;
      k.markers[0].shared_descriptor = id > 1;
      k.thumbnail = {64, 48, view(64, 48), {}};
      mapstore::compress_thumbnail(k.thumbnail);
      const auto trail = id == 1 ? mapstore::Trail{} : fixtures::sample_trail(id, 3);
      REQUIRE(f.append(RecordType::KeyScene, mapstore::encoded([&](std::span<uint8_t> o) {
                         return mapstore::encode_key_scene(o, k, true, trail);
                       })).ok());
    }
    REQUIRE(f.seal().ok());
  }
  Map eager, deferred;
  mapstore::ReadReport r;
  {
    mapstore::MapFile f;
    REQUIRE(mapstore::MapFile::open(path, eager, r, f).ok());
  }
  {
    mapstore::MapFile f;
    REQUIRE(mapstore::MapFile::open(path, deferred, r, f, mapstore::Decode::Deferred).ok());
  }
  const auto& first = deferred.key_scenes[0];
  CHECK(first.thumbnail.pixels.empty());
  CHECK_FALSE(first.thumbnail.coded.empty());
  CHECK(first.markers[0].patch.pixels.empty());
  CHECK_FALSE(first.markers[0].patch.coded.empty());
  CHECK(deferred == eager);  // equality is of the pixels the coded bytes stand for
  // A snapshot of the still-coded map writes the file's bytes again.
  const std::string copy = dir.file("copy.navmap");
  REQUIRE(mapstore::write_snapshot(copy, deferred).ok());
  Map back;
  REQUIRE(mapstore::read_map(copy, back, r).ok());
  CHECK(back == eager);
  REQUIRE(mapstore::decode_deferred(deferred) == "");
  CHECK(deferred.key_scenes[2].markers[0].patch.pixels == eager.key_scenes[2].markers[0].patch.pixels);
  CHECK(deferred.key_scenes[1].thumbnail.pixels == eager.key_scenes[1].thumbnail.pixels);
  CHECK(deferred.key_scenes[1].markers[0].patch.coded.empty());
  CHECK(deferred == eager);
  // Damage is still refused at open, by offset, decoding deferred or not.
  auto bytes = fixtures::read_bytes(path);
  bytes[bytes.size() / 2] ^= 0x10;
  fixtures::write_bytes(path, bytes);
  Map m;
  mapstore::MapFile f;
  const auto s = mapstore::MapFile::open(path, m, r, f, mapstore::Decode::Deferred);
  CHECK_FALSE(s.ok());
  CHECK(s.message.find(path + ": byte ") == 0);
  // A stream that passed its CRCs but does not decode (only a bug writes
  // one) is found by decode_deferred, naming where; an eager open refuses it.
  auto k = fixtures::sample_key_scene(7, 1);
  k.markers[2].patch.pixels.clear();
  k.markers[2].patch.coded = {0, 1, 2, 3, 4, 5};
  const auto bad_template = mapstore::encoded([&](std::span<uint8_t> o) { return mapstore::encode_key_scene(o, k, true, {}); });
  Map t;
  CHECK_FALSE(mapstore::apply_record(t, RecordType::KeyScene, bad_template).empty());
  REQUIRE(mapstore::apply_record(t, RecordType::KeyScene, bad_template, true).empty());
  CHECK(mapstore::decode_deferred(t) == "key scene 7: marker " + std::to_string(k.markers[2].id) + ": malformed SSD template");
  k = fixtures::sample_key_scene(8, 1);
  k.thumbnail = {64, 48, view(64, 48), {}};
  mapstore::compress_thumbnail(k.thumbnail);
  k.thumbnail.coded.pop_back();
  const auto bad_thumbnail = mapstore::encoded([&](std::span<uint8_t> o) { return mapstore::encode_key_scene(o, k, true, {}); });
  Map u;
  CHECK_FALSE(mapstore::apply_record(u, RecordType::KeyScene, bad_thumbnail).empty());
  REQUIRE(mapstore::apply_record(u, RecordType::KeyScene, bad_thumbnail, true).empty());
  CHECK(mapstore::decode_deferred(u) == "key scene 8: malformed thumbnail");
}
