// Nomad 200 codec: NOMAD200.md's test vectors byte for byte, sign-magnitude,
// round trips of every command and of state packets under many masks.
#include <doctest/doctest.h>

#include <limits>
#include <random>
#include <vector>

#include "fio/nomad_driver.hpp"
#include "fio/nomad_protocol.hpp"

namespace nomad = fio::nomad;

namespace {
std::vector<uint8_t> bytes(const nomad::Packet& p) {
  uint8_t buf[nomad::kMaxFrame];
  const std::size_t n = nomad::encode(p, buf);
  return {buf, buf + n};
}

std::vector<nomad::Packet> decode_all(const std::vector<uint8_t>& stream, int* rejects = nullptr) {
  std::vector<nomad::Packet> out;
  nomad::Decoder d;
  d.feed(
      stream.data(), stream.size(), [&](const nomad::Packet& p) { out.push_back(p); },
      [&](nomad::Reject, std::size_t) {
        if (rejects) ++*rejects;
      });
  return out;
}
}  // namespace

TEST_CASE("NOMAD200.md test vectors") {
  CHECK(bytes(nomad::vm(100, -450, 0)) ==
        std::vector<uint8_t>{0x01, 0x08, 0x00, 0x05, 0x64, 0x00, 0xc2, 0x81, 0x00, 0x00, 0xb5, 0x5c});
  CHECK(bytes(nomad::gs()) == std::vector<uint8_t>{0x01, 0x02, 0x00, 0x07, 0x0a, 0x5c});
  CHECK(bytes(nomad::conf_tm(5)) == std::vector<uint8_t>{0x01, 0x03, 0x00, 0x12, 0x05, 0x1b, 0x5c});
}

TEST_CASE("sign-magnitude integers") {
  CHECK(nomad::to_sign_magnitude(0) == 0x0000);
  CHECK(nomad::to_sign_magnitude(-450) == 0x81c2);
  CHECK(nomad::to_sign_magnitude(32767) == 0x7fff);
  CHECK(nomad::to_sign_magnitude(-32767) == 0xffff);
  CHECK(nomad::to_sign_magnitude(40000) == 0x7fff);   // clamped, never wraps
  // INT_MIN cannot be negated as an int: it must clamp, not overflow (UB).
  CHECK(nomad::to_sign_magnitude(std::numeric_limits<int>::min()) == 0xffff);
  CHECK(nomad::to_sign_magnitude(std::numeric_limits<int>::max()) == 0x7fff);
  CHECK(nomad::to_sign_magnitude(-40000) == 0xffff);
  CHECK(nomad::from_sign_magnitude(0x8000) == 0);     // negative zero
  for (int v = -32767; v <= 32767; v += 97) CHECK(nomad::from_sign_magnitude(nomad::to_sign_magnitude(v)) == v);
}

TEST_CASE("odometry wrap model") {
  CHECK(nomad::wrap_position(0) == 0);
  CHECK(nomad::wrap_position(32767) == 32767);
  CHECK(nomad::wrap_position(32768) == -32767);
  CHECK(nomad::wrap_position(-32768) == 32767);
  CHECK(nomad::wrap_angle(3600) == 0);
  CHECK(nomad::wrap_angle(-1) == 3599);
}

TEST_CASE("every command encodes, decodes back to the same packet, with its opcode") {
  const nomad::Packet cmds[] = {
      nomad::ac(300, 300, 300), nomad::sp(200, 450, 450), nomad::pr(-120, 900, -900), nomad::pa(5, -5, 3599),
      nomad::vm(200, -450, 450), nomad::ct(nomad::SensorMask::everything()), nomad::gs(), nomad::st(), nomad::lp(),
      nomad::dp(-32767, 32767), nomad::zr(), nomad::conf_tm(2), nomad::da(1800, -1800),
      nomad::ws(true, false, true, 30), nomad::mv({1, 100}, {2, -50}, {0, 0})};
  const uint8_t ops[] = {1, 2, 3, 4, 5, 6, 7, 9, 10, 12, 13, 18, 30, 31, 43};
  std::vector<uint8_t> stream;
  int i = 0;
  for (const auto& c : cmds) {
    CHECK(c.type == ops[i++]);
    const auto b = bytes(c);
    CHECK(b.front() == 0x01);
    CHECK(b.back() == 0x5c);
    CHECK(b.size() == c.size + nomad::kOverhead);
    stream.insert(stream.end(), b.begin(), b.end());
  }
  int rejects = 0;
  const auto back = decode_all(stream, &rejects);
  CHECK(rejects == 0);
  REQUIRE(back.size() == std::size(cmds));
  for (std::size_t k = 0; k < back.size(); ++k) {
    CHECK(back[k].type == cmds[k].type);
    CHECK(back[k].size == cmds[k].size);
    CHECK(std::equal(cmds[k].payload.begin(), cmds[k].payload.begin() + cmds[k].size, back[k].payload.begin()));
  }
  CHECK(nomad::SensorMask::from_bytes(back[5].payload.data()).bytes() == nomad::SensorMask::everything().bytes());
}

TEST_CASE("state packets round-trip under random sensor masks; wrong sizes are refused") {
  std::mt19937 rng(7);
  for (int trial = 0; trial < 500; ++trial) {
    nomad::SensorMask m;
    m.infrared = static_cast<uint16_t>(rng());
    m.sonar = static_cast<uint16_t>(rng());
    m.bumper = rng() & 1;
    m.x = rng() & 1, m.y = rng() & 1, m.steer = rng() & 1, m.turret = rng() & 1;
    m.v_trans = rng() & 1, m.v_steer = rng() & 1, m.v_turret = rng() & 1;
    m.compass = rng() & 1;
    m.laser = rng() & 1;
    nomad::State s;
    for (int k = 0; k < 16; ++k) {
      s.infrared[k] = static_cast<uint8_t>(rng() % 16);
      s.sonar[k] = static_cast<uint8_t>(rng());
    }
    s.bumpers = rng() & 0xffffff;
    s.x = static_cast<int>(rng() % 65535) - 32767;
    s.y = -s.x / 3;
    s.steer = static_cast<int>(rng() % 3600);
    s.turret = static_cast<int>(rng() % 3600);
    s.v_trans = -200, s.v_steer = 450, s.v_turret = -1;
    s.compass = 1234;
    s.motor_status = 5;
    s.clock_ms = 0xdeadbeef;
    s.cpu_voltage_raw = 240;
    s.motor_voltage_raw = 227;
    const nomad::Packet p = nomad::state_packet(nomad::kGs, s, m);
    nomad::State out;
    REQUIRE(nomad::decode_state(p.payload.data(), p.size, m, out));
    for (int k = 0; k < 16; ++k) {
      if (m.infrared >> k & 1) CHECK(out.infrared[k] == s.infrared[k]);
      if (m.sonar >> k & 1) CHECK(out.sonar[k] == s.sonar[k]);
    }
    if (m.bumper) CHECK(out.bumpers == s.bumpers);
    if (m.x) CHECK(out.x == s.x);
    if (m.y) CHECK(out.y == s.y);
    if (m.turret) CHECK(out.turret == s.turret);
    if (m.v_trans) CHECK(out.v_trans == -200);
    if (m.compass) CHECK(out.compass == 1234);
    CHECK(out.clock_ms == 0xdeadbeef);
    CHECK(out.motor_status == 5);
    CHECK_FALSE(nomad::decode_state(p.payload.data(), p.size - 1u, m, out));
    CHECK_FALSE(nomad::decode_state(p.payload.data(), p.size + 1u, m, out));
  }
}

TEST_CASE("voltages follow the documented formula") {
  CHECK(nomad::cpu_volts(255) == doctest::Approx(12.0));
  CHECK(nomad::motor_volts(0) == doctest::Approx(2.0 * 12.85 / 5.0));
}

TEST_CASE("odometry across the 16-bit wrap unwraps into a continuous value") {
  fio::Unwrapper u(nomad::kPositionPeriod);
  // Drive forward 200 m in 1 m steps (3937 tenths of an inch each): the raw
  // counter wraps about every 83 m.
  int64_t truth = -20000;
  u.reset(nomad::wrap_position(truth));
  bool wrapped = false;
  for (int i = 0; i < 200; ++i) {
    const int before = nomad::wrap_position(truth);
    truth += 3937;
    const int raw = nomad::wrap_position(truth);
    wrapped = wrapped || raw < before;
    CHECK(u.update(raw) == truth);
  }
  CHECK(wrapped);
  // And backwards through the wrap again.
  for (int i = 0; i < 100; ++i) {
    truth -= 3937;
    CHECK(u.update(nomad::wrap_position(truth)) == truth);
  }
  fio::Unwrapper a(nomad::kAnglePeriod);
  a.reset(3590);
  CHECK(a.update(5) == 3605);   // through 0 degrees turning left
  CHECK(a.update(3595) == 3595);
  CHECK(a.update(3500) == 3500);
}
