// The Nomad 200 driver: one exchange is one command and its state reply,
// bounded by a timeout. Commands go in SI units (m/s, rad/s), clamped to the
// configured speed and acceleration limits; state comes back in SI units with
// the 16-bit odometry wrap unwrapped into continuous values. Runs inside the
// servo thread: no allocation per exchange, no exceptions, no unbounded waits.
// connect() is the exception: it blocks for the handshake and builds message
// strings, so navd runs it on a non-real-time thread (see pipeline/daemon.hpp).
#pragma once

#include <cstdint>
#include <string>

#include "fio/nomad_protocol.hpp"
#include "fio/serial_port.hpp"
#include "rt/result.hpp"

namespace fio {

struct DriverConfig {
  int baud = 9600;
  // conf_tm takes whole seconds and 0 means "no timeout": a fraction of a
  // second would round to 0 and silently disable the robot's own stop, so
  // the driver takes only whole seconds >= 1 and refuses anything else.
  int motion_timeout_s = 2;  // conf_tm: the robot stops by itself when we fall silent
  double max_trans_mps = 0.508;   // 20 in/s
  double max_steer_radps = 0.785; // 45 deg/s
  double max_turret_radps = 0.785;
  double max_trans_accel = 0.762;  // 30 in/s^2
  double max_steer_accel = 1.57;   // 90 deg/s^2
  double max_turret_accel = 1.57;
  int reply_timeout_ms = 250;
  nomad::SensorMask mask = nomad::SensorMask::odometry_only();
};

// A velocity command in SI units, (translation, steering, turret).
struct Velocity {
  double trans_mps = 0.0, steer_radps = 0.0, turret_radps = 0.0;
};

// Clamps commands to the speed limits and slews them by the acceleration
// limits. The driver shapes every vm command with it, and navd's dry run
// dead-reckons through the same shaping, so both move alike.
class CommandShaper {
 public:
  explicit CommandShaper(const DriverConfig& config) : config_(config) {}
  // Inputs must be finite (the driver refuses others first).
  const Velocity& shape(const Velocity& target, int64_t now_ns);
  void reset() { current_ = {}, last_ns_ = 0; }
  const Velocity& current() const { return current_; }

 private:
  const DriverConfig& config_;
  Velocity current_;
  int64_t last_ns_ = 0;
};

// Seconds one vm command and its state reply occupy the line at
// config.baud (10 bits a byte): the floor under any servo period.
double exchange_wire_seconds(const DriverConfig& config);

enum class LinkStatus : uint8_t {
  Ok,
  Nak,           // the robot refused the command
  Timeout,
  HangUp,        // the line went away; the driver disconnected
  IoError,
  NotConnected,
  BadReply,      // a well-framed reply the driver could not use (a state of the wrong size: another sensor mask)
  Rejected,      // a non-finite command, refused before the wire; the robot was told to stop instead
};
const char* link_status_name(LinkStatus s);
// True for outcomes that say the robot cannot be relied on (everything but
// Ok and Rejected, which is our own input's fault).
inline bool link_failed(LinkStatus s) { return s != LinkStatus::Ok && s != LinkStatus::Rejected; }

// The robot in SI units; x, y and angles continuous across the 16-bit wrap.
struct RobotState {
  double x_m = 0.0, y_m = 0.0;
  double steer_rad = 0.0, turret_rad = 0.0;
  double v_trans_mps = 0.0, v_steer_radps = 0.0, v_turret_radps = 0.0;
  uint32_t bumpers = 0;
  uint8_t motor_status = 0;
  uint32_t clock_ms = 0;
  double cpu_volts = 0.0, motor_volts = 0.0;
  nomad::State raw;
  uint64_t seq = 0;        // increments with every decoded state
  int64_t stamp_ns = 0;    // when the reply arrived
};

struct DriverCounters {
  uint64_t exchanges = 0;  // completed with a reply
  uint64_t naks = 0;
  uint64_t timeouts = 0;
  uint64_t rejected_frames = 0;  // bad length, checksum or end byte
  uint64_t garbage_bytes = 0;
  uint64_t unexpected_replies = 0;  // well-formed but for another command (skipped while waiting)
  uint64_t bad_replies = 0;         // a state of the wrong size: the exchange failed
  uint64_t rejected_commands = 0;   // non-finite commands refused
  uint64_t hangups = 0;
  uint64_t io_errors = 0;
};

// When to try connect() again after a failure: 100 ms, doubling to 5 s.
class ReconnectBackoff {
 public:
  bool due(int64_t now_ns) const { return now_ns >= next_ns_; }
  // Call after a failed attempt at now_ns; returns the wait before the next.
  int64_t failed(int64_t now_ns);
  void succeeded() { delay_ns_ = 0, next_ns_ = 0; }

 private:
  int64_t delay_ns_ = 0;
  int64_t next_ns_ = 0;
};

// Follows a wrapping counter and accumulates it into a continuous value.
class Unwrapper {
 public:
  explicit Unwrapper(int period) : period_(period) {}
  void reset(int raw) {
    last_ = raw;
    total_ = raw;
    primed_ = true;
  }
  int64_t update(int raw);

 private:
  int period_;
  int last_ = 0;
  int64_t total_ = 0;
  bool primed_ = false;
};

// A decoded state packet into the host's RobotState: positions and angles
// unwrapped across the counters' wrap, SI units, the state's own sequence
// number and stamp. The driver and the in-process simulator both use it, so
// what the pipeline sees is decoded one way.
class StateAbsorber {
 public:
  void absorb(const nomad::State& raw, int64_t stamp_ns, RobotState& out);
  void reset() { primed_ = false; }

 private:
  Unwrapper ux_{nomad::kPositionPeriod}, uy_{nomad::kPositionPeriod}, usteer_{nomad::kAnglePeriod},
      uturret_{nomad::kAnglePeriod};
  bool primed_ = false;
};

class NomadDriver {
 public:
  explicit NomadDriver(DriverConfig config);

  // Opens the line and performs the handshake: sensor mask (ct, answered by
  // a state), motion timeout (conf_tm), accelerations (ac). Blocks up to a
  // second per step; not for a real-time thread.
  rt::Status connect(const std::string& path);
  void disconnect();
  bool connected() const { return port_.is_open() && connected_; }

  // Velocity mode with limits; now_ns paces the acceleration limit. A
  // non-finite value is refused (Rejected) and the robot is told to stop.
  LinkStatus drive(double trans_mps, double steer_radps, double turret_radps, int64_t now_ns);
  LinkStatus stop();
  LinkStatus limp();
  LinkStatus refresh();  // gs
  LinkStatus define_position(double x_m, double y_m);
  LinkStatus exchange(const nomad::Packet& command, int timeout_ms);

  const RobotState& state() const { return state_; }
  const DriverCounters& counters() const { return counters_; }
  const DriverConfig& config() const { return config_; }
  const char* last_error() const { return last_error_; }

 private:
  void set_error(const char* what, int err);
  bool absorb_state(const nomad::Packet& reply);

  DriverConfig config_;
  SerialPort port_;
  std::string path_;
  bool connected_ = false;
  nomad::Decoder decoder_;
  RobotState state_;
  DriverCounters counters_;
  StateAbsorber absorber_;
  CommandShaper shaper_{config_};
  char last_error_[256] = {};
};

}  // namespace fio
