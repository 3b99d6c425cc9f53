// Nomad 200 codec: see fio/nomad_protocol.hpp and NOMAD200.md.
#include "fio/nomad_protocol.hpp"

#include <algorithm>
#include <cstring>

namespace fio::nomad {

const char* op_name(uint8_t op) {
  switch (op) {
    case kAc: return "ac";
    case kSp: return "sp";
    case kPr: return "pr";
    case kPa: return "pa";
    case kVm: return "vm";
    case kCt: return "ct";
    case kGs: return "gs";
    case kNak: return "nak";
    case kSt: return "st";
    case kLp: return "lp";
    case kDp: return "dp";
    case kZr: return "zr";
    case kConfTm: return "conf_tm";
    case kDa: return "da";
    case kWs: return "ws";
    case kMv: return "mv";
    default: return "unknown";
  }
}

int wrap_position(int64_t v) {
  int64_t r = (v + 32767) % kPositionPeriod;
  if (r < 0) r += kPositionPeriod;
  return static_cast<int>(r - 32767);
}

int wrap_angle(int64_t v) {
  int64_t r = v % kAnglePeriod;
  if (r < 0) r += kAnglePeriod;
  return static_cast<int>(r);
}

uint16_t to_sign_magnitude(int value) {
  // Widened before negating: -INT_MIN does not fit an int.
  const int64_t wide = value;
  const int mag = static_cast<int>(std::min<int64_t>(32767, wide < 0 ? -wide : wide));
  return static_cast<uint16_t>(mag | (value < 0 ? 0x8000 : 0));
}

int from_sign_magnitude(uint16_t raw) {
  const int mag = raw & 0x7fff;
  return (raw & 0x8000) ? -mag : mag;
}

uint8_t checksum(const uint8_t* begin, std::size_t n) {
  unsigned sum = 0;
  for (std::size_t i = 0; i < n; ++i) sum += begin[i];
  return static_cast<uint8_t>(sum & 0xff);
}

std::size_t encode(const Packet& p, uint8_t* out) {
  const std::size_t len = static_cast<std::size_t>(p.size) + 2;
  out[0] = kStart;
  out[1] = static_cast<uint8_t>(len & 0xff);
  out[2] = static_cast<uint8_t>(len >> 8);
  out[3] = p.type;
  std::memcpy(out + 4, p.payload.data(), p.size);
  out[4 + p.size] = checksum(out, 4 + p.size);
  out[5 + p.size] = kEnd;
  return p.size + kOverhead;
}

namespace {
Packet three_u16(uint8_t op, unsigned t, unsigned s, unsigned r) {
  Packet p;
  p.type = op;
  p.put_u16(static_cast<uint16_t>(std::min(t, 65535u)));
  p.put_u16(static_cast<uint16_t>(std::min(s, 65535u)));
  p.put_u16(static_cast<uint16_t>(std::min(r, 65535u)));
  return p;
}
Packet three_s16(uint8_t op, int t, int s, int r) {
  Packet p;
  p.type = op;
  p.put_s16(t);
  p.put_s16(s);
  p.put_s16(r);
  return p;
}
Packet bare(uint8_t op) {
  Packet p;
  p.type = op;
  return p;
}
}  // namespace

Packet ac(unsigned t, unsigned s, unsigned r) { return three_u16(kAc, t, s, r); }
Packet sp(unsigned t, unsigned s, unsigned r) { return three_u16(kSp, t, s, r); }
Packet pr(int t, int s, int r) { return three_s16(kPr, t, s, r); }
Packet pa(int t, int s, int r) { return three_s16(kPa, t, s, r); }
Packet vm(int t, int s, int r) { return three_s16(kVm, t, s, r); }
Packet gs() { return bare(kGs); }
Packet st() { return bare(kSt); }
Packet lp() { return bare(kLp); }
Packet zr() { return bare(kZr); }

Packet dp(int x, int y) {
  Packet p;
  p.type = kDp;
  p.put_s16(x);
  p.put_s16(y);
  return p;
}

Packet conf_tm(uint8_t seconds) {
  Packet p;
  p.type = kConfTm;
  p.put_u8(seconds);
  return p;
}

Packet da(int steer, int turret) {
  Packet p;
  p.type = kDa;
  p.put_s16(steer);
  p.put_s16(turret);
  return p;
}

Packet ws(bool t, bool s, bool r, uint8_t timeout_s) {
  Packet p;
  p.type = kWs;
  p.put_u8(t);
  p.put_u8(s);
  p.put_u8(r);
  p.put_u8(timeout_s);
  return p;
}

Packet mv(AxisMode t, AxisMode s, AxisMode r) {
  Packet p;
  p.type = kMv;
  for (const AxisMode& a : {t, s, r}) {
    p.put_u16(a.mode);
    p.put_s16(a.value);
  }
  return p;
}

SensorMask SensorMask::odometry_only() {
  SensorMask m;
  m.bumper = m.x = m.y = m.steer = m.turret = m.v_trans = m.v_steer = m.v_turret = true;
  return m;
}

SensorMask SensorMask::everything() {
  SensorMask m = odometry_only();
  m.infrared = m.sonar = 0xffff;
  m.compass = true;
  return m;
}

std::array<uint8_t, 7> SensorMask::bytes() const {
  std::array<uint8_t, 7> b{};
  b[0] = static_cast<uint8_t>(infrared & 0xff);
  b[1] = static_cast<uint8_t>(infrared >> 8);
  b[2] = static_cast<uint8_t>(sonar & 0xff);
  b[3] = static_cast<uint8_t>(sonar >> 8);
  b[4] = static_cast<uint8_t>(bumper | x << 1 | y << 2 | steer << 3 | turret << 4 | v_trans << 5 | v_steer << 6 |
                              v_turret << 7);
  b[5] = laser;
  b[6] = compass;
  return b;
}

SensorMask SensorMask::from_bytes(const uint8_t* b) {
  SensorMask m;
  m.infrared = static_cast<uint16_t>(b[0] | b[1] << 8);
  m.sonar = static_cast<uint16_t>(b[2] | b[3] << 8);
  m.bumper = b[4] & 1;
  m.x = b[4] & 2;
  m.y = b[4] & 4;
  m.steer = b[4] & 8;
  m.turret = b[4] & 16;
  m.v_trans = b[4] & 32;
  m.v_steer = b[4] & 64;
  m.v_turret = b[4] & 128;
  m.laser = b[5] & 1;
  m.compass = b[6] & 1;
  return m;
}

Packet ct(const SensorMask& mask) {
  Packet p;
  p.type = kCt;
  for (uint8_t b : mask.bytes()) p.put_u8(b);
  return p;
}

double cpu_volts(uint8_t raw) { return (2.0 + 3.0 * raw / 255.0) * 12.0 / 5.0; }
double motor_volts(uint8_t raw) { return (2.0 + 3.0 * raw / 255.0) * 12.85 / 5.0; }

Packet state_packet(uint8_t op, const State& s, const SensorMask& m) {
  Packet p;
  p.type = op;
  // Infrared: one nibble per enabled sensor, low nibble first.
  int nibble = 0;
  for (int i = 0; i < 16; ++i) {
    if (!(m.infrared >> i & 1)) continue;
    if (nibble % 2 == 0) p.put_u8(s.infrared[i] & 0x0f);
    else p.payload[p.size - 1] = static_cast<uint8_t>(p.payload[p.size - 1] | (s.infrared[i] & 0x0f) << 4);
    ++nibble;
  }
  for (int i = 0; i < 16; ++i)
    if (m.sonar >> i & 1) p.put_u8(s.sonar[i]);
  if (m.bumper) {
    p.put_u8(static_cast<uint8_t>(s.bumpers >> 16));
    p.put_u8(static_cast<uint8_t>(s.bumpers >> 8));
    p.put_u8(static_cast<uint8_t>(s.bumpers));
  }
  if (m.x) p.put_s16(s.x);
  if (m.y) p.put_s16(s.y);
  if (m.steer) p.put_s16(s.steer);
  if (m.turret) p.put_s16(s.turret);
  if (m.v_trans) p.put_s16(s.v_trans);
  if (m.v_steer) p.put_s16(s.v_steer);
  if (m.v_turret) p.put_s16(s.v_turret);
  if (m.compass) p.put_u16(s.compass);
  if (m.laser) p.put_u16(0);  // no laser on our robot: zero points
  p.put_u8(s.motor_status);
  p.put_u8(static_cast<uint8_t>(s.clock_ms));
  p.put_u8(static_cast<uint8_t>(s.clock_ms >> 8));
  p.put_u8(static_cast<uint8_t>(s.clock_ms >> 16));
  p.put_u8(static_cast<uint8_t>(s.clock_ms >> 24));
  p.put_u8(s.cpu_voltage_raw);
  p.put_u8(s.motor_voltage_raw);
  return p;
}

bool decode_state(const uint8_t* b, std::size_t n, const SensorMask& m, State& out) {
  std::size_t i = 0;
  auto need = [&](std::size_t k) { return i + k <= n; };
  auto u16 = [&] {
    const uint16_t v = static_cast<uint16_t>(b[i] | b[i + 1] << 8);
    i += 2;
    return v;
  };
  int nibble = 0;
  for (int s = 0; s < 16; ++s) {
    if (!(m.infrared >> s & 1)) continue;
    if (nibble % 2 == 0 && !need(1)) return false;
    const uint8_t byte = b[i];
    out.infrared[s] = nibble % 2 == 0 ? (byte & 0x0f) : (byte >> 4);
    if (nibble % 2 == 1) ++i;
    ++nibble;
  }
  if (nibble % 2 == 1) ++i;
  for (int s = 0; s < 16; ++s) {
    if (!(m.sonar >> s & 1)) continue;
    if (!need(1)) return false;
    out.sonar[s] = b[i++];
  }
  if (m.bumper) {
    if (!need(3)) return false;
    out.bumpers = static_cast<uint32_t>(b[i]) << 16 | static_cast<uint32_t>(b[i + 1]) << 8 | b[i + 2];
    i += 3;
  }
  int* fields[] = {&out.x, &out.y, &out.steer, &out.turret, &out.v_trans, &out.v_steer, &out.v_turret};
  const bool on[] = {m.x, m.y, m.steer, m.turret, m.v_trans, m.v_steer, m.v_turret};
  for (int f = 0; f < 7; ++f) {
    if (!on[f]) continue;
    if (!need(2)) return false;
    *fields[f] = from_sign_magnitude(u16());
  }
  if (m.compass) {
    if (!need(2)) return false;
    out.compass = u16();
  }
  if (m.laser) {
    if (!need(2)) return false;
    out.laser_points = u16();
    if (!need(static_cast<std::size_t>(out.laser_points) * 4)) return false;
    i += static_cast<std::size_t>(out.laser_points) * 4;
  }
  if (!need(7)) return false;
  out.motor_status = b[i++];
  out.clock_ms = static_cast<uint32_t>(b[i]) | static_cast<uint32_t>(b[i + 1]) << 8 |
                 static_cast<uint32_t>(b[i + 2]) << 16 | static_cast<uint32_t>(b[i + 3]) << 24;
  i += 4;
  out.cpu_voltage_raw = b[i++];
  out.motor_voltage_raw = b[i++];
  return i == n;
}

const char* reject_name(Reject r) {
  switch (r) {
    case Reject::Garbage: return "garbage before start byte";
    case Reject::BadLength: return "bad length";
    case Reject::BadChecksum: return "bad checksum";
    case Reject::BadEnd: return "bad end byte";
  }
  return "?";
}

void Decoder::drop(std::size_t k) {
  std::memmove(buf_.data(), buf_.data() + k, size_ - k);
  size_ -= k;
}

}  // namespace fio::nomad
