// The Nomad 200 host packet protocol (../shared/design/NOMAD200.md), both
// directions: command encoders, state-packet encode/decode for a configured
// sensor mask, and a streaming frame decoder that takes bytes in arbitrary
// chunks, resynchronises after garbage and reports every rejected frame.
// Shared by navd's driver and by nomad-sim, so both speak the same bytes.
// Fixed-size buffers only: safe to use from the servo thread.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

namespace fio::nomad {

// Frame: 0x01 | len_lo len_hi | type | payload | checksum | 0x5C, where len
// counts type + payload + checksum.
inline constexpr uint8_t kStart = 0x01;
inline constexpr uint8_t kEnd = 0x5C;
inline constexpr std::size_t kMaxFrame = 255;                  // frames stay below 256 bytes
inline constexpr std::size_t kMaxPayload = kMaxFrame - 6;      // start, len(2), type, checksum, end
inline constexpr std::size_t kOverhead = 6;

enum Op : uint8_t {
  kAc = 1,
  kSp = 2,
  kPr = 3,
  kPa = 4,
  kVm = 5,
  kCt = 6,
  kGs = 7,
  kNak = 8,
  kSt = 9,
  kLp = 10,
  kDp = 12,
  kZr = 13,
  kConfTm = 18,
  kDa = 30,
  kWs = 31,
  kMv = 43,
};

const char* op_name(uint8_t op);

// How the controller's counters wrap, as our simulator models it: positions
// (1/10 in) live in the sign-magnitude range -32767..32767, a period of
// 65535; angles (1/10 deg) in 0..3599. The driver unwraps with these periods.
inline constexpr int kPositionPeriod = 65535;
inline constexpr int kAnglePeriod = 3600;
int wrap_position(int64_t tenths_in);
int wrap_angle(int64_t tenths_deg);

// 16-bit little-endian sign-magnitude: bit 15 is the sign, range +-32767.
uint16_t to_sign_magnitude(int value);  // clamps to +-32767
int from_sign_magnitude(uint16_t raw);

// A command (or reply) before framing.
struct Packet {
  uint8_t type = 0;
  uint8_t size = 0;  // payload bytes
  std::array<uint8_t, kMaxPayload> payload{};

  void put_u8(uint8_t v) { payload[size++] = v; }
  void put_u16(uint16_t v) {
    put_u8(static_cast<uint8_t>(v & 0xff));
    put_u8(static_cast<uint8_t>(v >> 8));
  }
  void put_s16(int v) { put_u16(to_sign_magnitude(v)); }
};

// Frames `p` into out (capacity >= p.size + kOverhead); returns the length.
std::size_t encode(const Packet& p, uint8_t* out);

// Command builders, in the robot's units (1/10 in, 1/10 deg, seconds).
Packet ac(unsigned t, unsigned s, unsigned r);
Packet sp(unsigned t, unsigned s, unsigned r);
Packet pr(int t, int s, int r);
Packet pa(int t, int s, int r);
Packet vm(int t, int s, int r);
Packet gs();
Packet st();
Packet lp();
Packet dp(int x, int y);
Packet zr();
Packet conf_tm(uint8_t seconds);
Packet da(int steer, int turret);
Packet ws(bool t, bool s, bool r, uint8_t timeout_s);
struct AxisMode {
  uint16_t mode = 0;  // 0 ignore, 1 vm, 2 pr, 3 limp, 4 ac, 5 sp, 6 pa, 7 torque, 8 max torque
  int value = 0;
};
Packet mv(AxisMode t, AxisMode s, AxisMode r);

// Which sensor groups a state packet carries (the ct command's 7 bytes).
struct SensorMask {
  uint16_t infrared = 0;  // bit i: infrared sensor i+1
  uint16_t sonar = 0;     // bit i: sonar i+1
  bool bumper = false;
  bool x = false, y = false, steer = false, turret = false;
  bool v_trans = false, v_steer = false, v_turret = false;
  bool laser = false;
  bool compass = false;

  static SensorMask odometry_only();  // bumper, pose, velocities: what navd needs
  static SensorMask everything();
  std::array<uint8_t, 7> bytes() const;
  static SensorMask from_bytes(const uint8_t* b);
};

Packet ct(const SensorMask& mask);

// A state packet, in the robot's raw units. Only the groups enabled in the
// mask are meaningful; motor status, clock and voltages are always present.
struct State {
  std::array<uint8_t, 16> infrared{};  // 0..15
  std::array<uint8_t, 16> sonar{};     // inches
  uint32_t bumpers = 0;                // 24 bits, first byte most significant
  int x = 0, y = 0;                    // 1/10 in, wrapped to +-32767
  int steer = 0, turret = 0;           // 1/10 deg
  int v_trans = 0, v_steer = 0, v_turret = 0;
  uint16_t compass = 0;
  uint16_t laser_points = 0;
  uint8_t motor_status = 0;            // bit0 translating, bit1 steering, bit2 turret
  uint32_t clock_ms = 0;
  uint8_t cpu_voltage_raw = 0;
  uint8_t motor_voltage_raw = 0;
};

double cpu_volts(uint8_t raw);
double motor_volts(uint8_t raw);

// The state reply to command `op` (the reply type echoes the opcode).
Packet state_packet(uint8_t op, const State& s, const SensorMask& mask);
// Decodes a state payload; false when its length does not match the mask.
bool decode_state(const uint8_t* payload, std::size_t size, const SensorMask& mask, State& out);

enum class Reject : uint8_t {
  Garbage,      // bytes before a start byte
  BadLength,    // length field outside what a frame can be
  BadChecksum,
  BadEnd,       // no 0x5C where the length says the frame ends
};
const char* reject_name(Reject r);

// Streaming decoder. feed() may be given any number of bytes; each complete
// valid frame is passed to on_frame(const Packet&), each rejection to
// on_reject(Reject, std::size_t bytes_dropped). After a bad frame it resumes
// at the byte after the false start, so one corrupt byte costs one frame.
class Decoder {
 public:
  template <typename OnFrame, typename OnReject>
  void feed(const uint8_t* data, std::size_t n, OnFrame&& on_frame, OnReject&& on_reject) {
    for (std::size_t i = 0; i < n; ++i) {
      buf_[size_++] = data[i];
      if (size_ == buf_.size() || i + 1 == n) parse(on_frame, on_reject);
    }
  }
  void reset() { size_ = 0; }
  std::size_t buffered() const { return size_; }

 private:
  template <typename OnFrame, typename OnReject>
  void parse(OnFrame& on_frame, OnReject& on_reject);
  void drop(std::size_t k);

  std::array<uint8_t, 2 * kMaxFrame> buf_{};
  std::size_t size_ = 0;
};

// Implementation of the template part, kept here so the decoder inlines into
// its callers.
uint8_t checksum(const uint8_t* begin, std::size_t n);

template <typename OnFrame, typename OnReject>
void Decoder::parse(OnFrame& on_frame, OnReject& on_reject) {
  for (;;) {
    std::size_t skip = 0;
    while (skip < size_ && buf_[skip] != kStart) ++skip;
    if (skip > 0) {
      on_reject(Reject::Garbage, skip);
      drop(skip);
    }
    if (size_ < 3) return;
    const std::size_t len = static_cast<std::size_t>(buf_[1]) | static_cast<std::size_t>(buf_[2]) << 8;
    if (len < 2 || len + 4 > kMaxFrame) {
      on_reject(Reject::BadLength, 1);
      drop(1);
      continue;
    }
    const std::size_t total = len + 4;
    if (size_ < total) return;
    if (buf_[total - 1] != kEnd) {
      on_reject(Reject::BadEnd, 1);
      drop(1);
      continue;
    }
    if (checksum(buf_.data(), total - 2) != buf_[total - 2]) {
      on_reject(Reject::BadChecksum, 1);
      drop(1);
      continue;
    }
    Packet p;
    p.type = buf_[3];
    p.size = static_cast<uint8_t>(len - 2);
    for (std::size_t k = 0; k < p.size; ++k) p.payload[k] = buf_[4 + k];
    drop(total);
    on_frame(p);
  }
}

}  // namespace fio::nomad
