// Streaming decoder under hostile input: arbitrary chunking, garbage
// between frames, corrupted frames, and a deterministic random-garbage run.
// Each rejection carries its reason; the decoder never reads outside its
// buffer (the fuzz target in tests/fuzz checks that under ASan).
#include <doctest/doctest.h>

#include <random>
#include <vector>

#include "fio/nomad_protocol.hpp"

namespace nomad = fio::nomad;

namespace {
struct Collect {
  std::vector<nomad::Packet> frames;
  int garbage = 0, bad_length = 0, bad_checksum = 0, bad_end = 0;
  void feed(nomad::Decoder& d, const uint8_t* p, std::size_t n) {
    d.feed(
        p, n, [&](const nomad::Packet& f) { frames.push_back(f); },
        [&](nomad::Reject r, std::size_t k) {
          if (r == nomad::Reject::Garbage) garbage += static_cast<int>(k);
          if (r == nomad::Reject::BadLength) ++bad_length;
          if (r == nomad::Reject::BadChecksum) ++bad_checksum;
          if (r == nomad::Reject::BadEnd) ++bad_end;
        });
  }
};
std::vector<uint8_t> frame(const nomad::Packet& p) {
  uint8_t buf[nomad::kMaxFrame];
  return {buf, buf + nomad::encode(p, buf)};
}
}  // namespace

TEST_CASE("a frame split into single bytes decodes once") {
  const auto f = frame(nomad::vm(1, 2, 3));
  nomad::Decoder d;
  Collect c;
  for (uint8_t b : f) c.feed(d, &b, 1);
  REQUIRE(c.frames.size() == 1);
  CHECK(c.frames[0].type == nomad::kVm);
  CHECK(d.buffered() == 0);
}

TEST_CASE("each kind of bad frame is rejected with its reason and the next frame still decodes") {
  const auto good = frame(nomad::gs());
  SUBCASE("garbage before the start byte") {
    std::vector<uint8_t> s = {0x33, 0x44, 0x5c};
    s.insert(s.end(), good.begin(), good.end());
    nomad::Decoder d;
    Collect c;
    c.feed(d, s.data(), s.size());
    CHECK(c.garbage == 3);
    CHECK(c.frames.size() == 1);
  }
  SUBCASE("bad checksum") {
    auto bad = good;
    bad[4] ^= 0xff;
    bad.insert(bad.end(), good.begin(), good.end());
    nomad::Decoder d;
    Collect c;
    c.feed(d, bad.data(), bad.size());
    CHECK(c.bad_checksum == 1);
    CHECK(c.frames.size() == 1);
  }
  SUBCASE("bad end byte") {
    auto bad = good;
    bad.back() = 0x00;
    bad.insert(bad.end(), good.begin(), good.end());
    nomad::Decoder d;
    Collect c;
    c.feed(d, bad.data(), bad.size());
    CHECK(c.bad_end == 1);
    CHECK(c.frames.size() == 1);
  }
  SUBCASE("impossible lengths") {
    std::vector<uint8_t> s = {0x01, 0x00, 0x00, 0x01, 0xff, 0xff, 0x01, 0x01, 0x00};
    s.insert(s.end(), good.begin(), good.end());
    nomad::Decoder d;
    Collect c;
    c.feed(d, s.data(), s.size());
    CHECK(c.bad_length >= 3);  // a length byte can itself look like a start byte
    CHECK(c.frames.size() == 1);
  }
  SUBCASE("a truncated frame followed by a good one") {
    auto s = frame(nomad::vm(100, 100, 100));
    s.resize(7);
    s.insert(s.end(), good.begin(), good.end());
    nomad::Decoder d;
    Collect c;
    c.feed(d, s.data(), s.size());
    CHECK(c.frames.size() == 1);
    CHECK(c.frames[0].type == nomad::kGs);
  }
}

TEST_CASE("deterministic random garbage: every real frame survives, chunked at random") {
  std::mt19937 rng(20261212);
  std::vector<uint8_t> stream;
  std::vector<uint8_t> sent_types;
  for (int i = 0; i < 3000; ++i) {
    const int gap = static_cast<int>(rng() % 12);
    for (int g = 0; g < gap; ++g) stream.push_back(static_cast<uint8_t>(rng()));
    const nomad::Packet p = nomad::vm(static_cast<int>(rng() % 400) - 200, static_cast<int>(rng() % 900) - 450, i);
    const auto f = frame(p);
    stream.insert(stream.end(), f.begin(), f.end());
    sent_types.push_back(p.type);
  }
  nomad::Decoder d;
  Collect c;
  for (std::size_t pos = 0; pos < stream.size();) {
    const std::size_t n = std::min<std::size_t>(1 + rng() % 300, stream.size() - pos);
    c.feed(d, stream.data() + pos, n);
    pos += n;
  }
  // Every real frame is recovered in order (its turret value is its index);
  // a false frame would have to pass both the end byte and the checksum.
  int next = 0;
  for (const auto& f : c.frames) {
    if (f.type != nomad::kVm || f.size != 6) continue;
    const int idx = nomad::from_sign_magnitude(static_cast<uint16_t>(f.payload[4] | f.payload[5] << 8));
    if (idx == next) ++next;
  }
  CHECK(next == 3000);
  CHECK(c.frames.size() <= 3000 + 3);
  CHECK(c.garbage > 0);
}
