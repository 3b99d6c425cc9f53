// navmap, run as the operator runs it, on maps this test writes: info (human
// and JSON with the CONTRACTS.md keys), check (on a good map, a damaged one
// and a torn one), export --dot, teach's refusal of a recording it cannot
// teach from, and --help everywhere.
#include <doctest/doctest.h>

#include <nlohmann/json.hpp>

#include <filesystem>
#include <fstream>

#include "map_fixtures.hpp"
#include "map_store/map_file.hpp"
#include "tool_run.hpp"

namespace {

using fixtures::TempDir;
using mapstore::RecordType;

using testutil::Run;

Run navmap(const std::vector<std::string>& args) { return testutil::run_tool("navmap", args); }

// Sequence 1 = (1, 2, 3) split at 2 into (1, 2) and sequence 2 = (2, 3), a
// divergence at 2 and a place at 3; written as one batch and sealed.
std::string write_map(const TempDir& dir) {
  const std::string path = dir.file("route.navmap");
  mapstore::MapFile f;
  REQUIRE(mapstore::MapFile::create(path, f).ok());
  for (uint32_t id = 1; id <= 3; ++id) {
    const auto k = fixtures::sample_key_scene(id, 1);
    const auto trail = id == 1 ? mapstore::Trail{} : fixtures::sample_trail(id);
    REQUIRE(f.append(RecordType::KeyScene, mapstore::encoded([&](std::span<uint8_t> o) {
                       return mapstore::encode_key_scene(o, k, true, trail);
                     })).ok());
  }
  REQUIRE(f.append(RecordType::Split, mapstore::encoded([](std::span<uint8_t> o) {
                     return mapstore::encode_split(o, 1, 1, 2);
                   })).ok());
  REQUIRE(f.append(RecordType::Location, mapstore::encoded([](std::span<uint8_t> o) {
                     return mapstore::encode_location(o, {1, mapstore::LocationKind::Divergence, {2}});
                   })).ok());
  REQUIRE(f.append(RecordType::Place, mapstore::encoded([](std::span<uint8_t> o) {
                     return mapstore::encode_place(o, {"the \"lab\"", 3});
                   })).ok());
  REQUIRE(f.seal().ok());
  return path;
}

// A copy of `path` with the bits of `mask` flipped at byte `at`.
std::string damaged_copy(const TempDir& dir, const std::string& path, std::size_t at, uint8_t mask) {
  auto bytes = fixtures::read_bytes(path);
  bytes[at] ^= mask;
  const std::string damaged = dir.file("damaged.navmap");
  fixtures::write_bytes(damaged, bytes);
  return damaged;
}

}  // namespace

TEST_CASE("navmap info --json: the contract's keys, with the map's content") {
  TempDir dir;
  const std::string path = write_map(dir);
  const Run r = navmap({"info", path, "--json"});
  REQUIRE_MESSAGE(r.code == 0, r.err);
  const auto j = nlohmann::json::parse(r.out);
  CHECK(j["bytes"] == fixtures::file_size(path));
  REQUIRE(j["key_scenes"].size() == 3);
  const auto& k2 = j["key_scenes"][1];
  CHECK(k2["id"] == 2);
  CHECK(k2["sequence"] == 1);
  CHECK(k2["frame"] == "frame_2.png");
  CHECK(k2["reason"] == "disappeared");
  CHECK(k2["servoable"] == true);
  REQUIRE(k2["markers"].size() == 11);
  CHECK(k2["markers"][0]["kind"] == "ssd");
  CHECK(k2["markers"][0]["corners"].size() == 4);
  CHECK(k2["markers"][0]["depth"]["depth_m"].is_number());
  CHECK(k2["markers"][10]["depth"].is_null());
  CHECK(j["key_scenes"][2]["servoable"] == false);
  REQUIRE(j["sequences"].size() == 2);
  CHECK(j["sequences"][0]["key_scenes"] == std::vector<int>{1, 2});
  CHECK(j["sequences"][1]["key_scenes"] == std::vector<int>{2, 3});
  CHECK(j["sequences"][1]["odometry_samples"] == 5);
  CHECK(j["locations"][0]["kind"] == "divergence");
  CHECK(j["places"][0]["name"] == "the \"lab\"");
  CHECK(j["places"][0]["key_scene"] == 3);
  CHECK(j["torn_tail"] == false);
}

TEST_CASE("navmap info: a human summary; a missing or damaged map is an error naming the file") {
  TempDir dir;
  const std::string path = write_map(dir);
  const Run r = navmap({"info", path});
  REQUIRE(r.code == 0);
  CHECK(r.out.find("3 key scenes, 2 sequences, 1 locations, 1 places") != std::string::npos);
  CHECK(r.out.find("frame_3.png") != std::string::npos);

  const Run missing = navmap({"info", dir.file("none.navmap")});
  CHECK(missing.code == 1);
  CHECK(missing.err.find(dir.file("none.navmap")) != std::string::npos);

  const std::string damaged = damaged_copy(dir, path, mapstore::kFileHeaderBytes + 40, 0x01);
  const Run bad = navmap({"info", damaged});
  CHECK(bad.code == 1);
  CHECK(bad.err.find(damaged + ": byte 64: record 1") != std::string::npos);
}

TEST_CASE("navmap check: 0 on a good map; 1 and the first bad record's offset on a damaged or torn one") {
  TempDir dir;
  const std::string path = write_map(dir);
  const Run good = navmap({"check", path});
  CHECK(good.code == 0);
  CHECK(good.out.find(": ok, 7 records") != std::string::npos);

  const std::string damaged = damaged_copy(dir, path, mapstore::kFileHeaderBytes + 100, 0x80);
  const Run bad = navmap({"check", damaged});
  CHECK(bad.code == 1);
  CHECK(bad.out == damaged + ": first bad record at byte 64\n");
  CHECK(bad.err.find("payload checksum mismatch") != std::string::npos);

  const auto bytes = fixtures::read_bytes(path);
  const std::string torn = dir.file("torn.navmap");
  fixtures::write_bytes(torn, {bytes.begin(), bytes.end() - 3});
  const Run cut = navmap({"check", torn, "--json"});
  CHECK(cut.code == 1);
  const auto j = nlohmann::json::parse(cut.out);
  CHECK(j["ok"] == false);
  CHECK(j["bad_offset"].get<uint64_t>() > mapstore::kFileHeaderBytes);
  CHECK(j["error"].get<std::string>().find("torn tail") != std::string::npos);
}

TEST_CASE("navmap export --dot: sequences, locations and places as a graph") {
  TempDir dir;
  const std::string path = write_map(dir);
  const Run r = navmap({"export", "--dot", path});
  REQUIRE(r.code == 0);
  CHECK(r.out.rfind("digraph map {", 0) == 0);
  CHECK(r.out.find("k1 -> k2 [label=\"S1\"]") != std::string::npos);
  CHECK(r.out.find("k2 -> k3 [label=\"S2\"]") != std::string::npos);
  CHECK(r.out.find("L1 divergence") != std::string::npos);
  CHECK(r.out.find("label=\"the \\\"lab\\\"\"") != std::string::npos);
  CHECK(r.out.find("-> k3 [style=dotted]") != std::string::npos);
}

TEST_CASE("navmap: --help for every command; a bad command line exits 2") {
  for (const auto& args : std::vector<std::vector<std::string>>{
           {"--help"}, {"info", "--help"}, {"check", "--help"}, {"export", "--help"}}) {
    const Run r = navmap(args);
    CHECK(r.code == 0);
    CHECK(r.out.find("Usage:") != std::string::npos);
  }
  CHECK(navmap({}).code == 2);
  CHECK(navmap({"info"}).code == 2);
  CHECK(navmap({"info", "x", "--bogus"}).code == 2);
  CHECK(navmap({"export", "x"}).code == 2);
}

TEST_CASE("navmap teach: an image with no line in poses.jsonl is named, and no map is made") {
  const TempDir dir;
  const std::string rec = dir.file("rec");
  std::filesystem::create_directory(rec);
  for (const char* name : {"frame_000001.pgm", "frame_000002.pgm"})
    std::ofstream(rec + "/" + name, std::ios::binary) << "P5\n4 3\n255\n" << std::string(12, '\x80');
  std::ofstream(rec + "/poses.jsonl")
      << R"({"file": "frame_000001.pgm", "t": 0.0, "odom_x": 0, "odom_y": 0, "steer": 0, "turret": 0})" << "\n";
  const std::string out = dir.file("taught.navmap");
  const Run r = navmap({"teach", "--sequence", rec, "--camera",
                        NAVD_SOURCE_DIR "/tools/nomad-sim/cameras/nomad-camera.yaml", "--out", out, "--quiet"});
  CHECK(r.code == 1);
  CHECK_MESSAGE(r.err.find("frame_000002.pgm has no line in poses.jsonl") != std::string::npos, r.err);
  CHECK_FALSE(std::filesystem::exists(out));
}
