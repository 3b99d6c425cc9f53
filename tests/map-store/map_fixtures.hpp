// Test maps for the map-store suite: deterministic key scenes that fill
// every field (all three marker kinds, depth, thumbnail, odometry trails),
// a scratch directory per test, and file helpers for damaging copies.
#pragma once

#include <doctest/doctest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "map_store/model.hpp"

namespace fixtures {

// A marker of each kind cycles through; everything derives from `seed`.
inline mapstore::Marker sample_marker(uint32_t id, mapstore::MarkerKind kind, uint32_t seed) {
  mapstore::Marker m;
  m.id = id;
  m.kind = kind;
  for (int c = 0; c < 4; ++c) m.corners[c] = {10.5f * c + seed % 97, 7.25f * c + seed % 53};
  switch (kind) {
    case mapstore::MarkerKind::SsdPatch:
      m.patch.side = 21;
      m.patch.pixels.resize(21 * 21);
      for (std::size_t i = 0; i < m.patch.pixels.size(); ++i) m.patch.pixels[i] = static_cast<uint8_t>(i * 7 + seed);
      m.depth = {true, 3.5f + seed % 5, 0.04f, -0.3f, 0.01f};
      break;
    case mapstore::MarkerKind::ColourPatch:
      m.colour.hue_bins = 30;
      m.colour.saturation_bins = 32;
      m.colour.histogram.assign(30 * 32, 0.0f);
      for (int i = 0; i < 40; ++i) m.colour.histogram[(i * 23 + seed) % 960] = 0.025f;
      m.colour.area_px = 400.0f + seed;
      break;
    case mapstore::MarkerKind::Rectangle:
      m.rectangle = {1.6f, 80.0f + seed % 10, 12.5f, 44.0f};
      break;
  }
  return m;
}

// About what the Teacher records: 8 SSD patches, 2 colour patches, one
// rectangle and a 64 x 48 thumbnail.
inline mapstore::KeyScene sample_key_scene(uint32_t id, uint32_t sequence) {
  mapstore::KeyScene k;
  k.id = id;
  k.sequence = sequence;
  k.frame = {1000u + id * 7u, 12.5 + id * 0.25, "frame_" + std::to_string(id) + ".png"};
  k.pose = {0.5 * id, -0.125 * id, 0.01 * id, -0.02 * id};
  k.reason = static_cast<mapstore::Reason>(id % 6);
  k.servoable = id % 3 != 0;
  for (uint32_t i = 0; i < 11; ++i) {
    const auto kind = i < 8 ? mapstore::MarkerKind::SsdPatch
                            : (i < 10 ? mapstore::MarkerKind::ColourPatch : mapstore::MarkerKind::Rectangle);
    k.markers.push_back(sample_marker(id * 100 + i, kind, id * 31 + i));
  }
  k.thumbnail.width = 64;
  k.thumbnail.height = 48;
  k.thumbnail.pixels.resize(64 * 48);
  for (std::size_t i = 0; i < k.thumbnail.pixels.size(); ++i) k.thumbnail.pixels[i] = static_cast<uint8_t>(i + id);
  return k;
}

inline mapstore::Trail sample_trail(uint32_t id, int n = 5) {
  mapstore::Trail t;
  for (int i = 0; i < n; ++i)
    t.push_back({id + 0.1 * i, 0.5f * id + 0.1f * i, -0.125f * id, 0.01f * i, -0.02f * i});
  return t;
}

// A scratch directory, removed with everything in it at scope exit.
class TempDir {
 public:
  TempDir() {
    std::string tmpl = (std::filesystem::temp_directory_path() / "navd-map-XXXXXX").string();
    REQUIRE(::mkdtemp(tmpl.data()) != nullptr);
    path_ = tmpl;
  }
  ~TempDir() { std::filesystem::remove_all(path_); }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  std::string file(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

inline std::vector<uint8_t> read_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  REQUIRE(in.good());
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// A new file each time: ext4 flushes a file truncated and rewritten in place
// on close (auto_da_alloc), which makes the every-byte loops crawl.
inline void write_bytes(const std::string& path, const std::vector<uint8_t>& bytes) {
  std::filesystem::remove(path);
  std::ofstream out(path, std::ios::binary);
  out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  REQUIRE(out.good());
}

inline uint64_t file_size(const std::string& path) { return std::filesystem::file_size(path); }

}  // namespace fixtures
