// NomadDriver: see fio/nomad_driver.hpp.
#include "fio/nomad_driver.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <numbers>

#include "rt/clock.hpp"

namespace fio {
namespace {

constexpr double kTenthInchPerMeter = 1.0 / 0.00254;
constexpr double kTenthDegPerRad = 1800.0 / std::numbers::pi;

// Every float that becomes a wire integer passes here: bounded to the
// protocol's 16-bit range first, so lround never sees a value it cannot
// represent. Callers refuse non-finite values before this point; 0 is the
// safe answer if one ever slips through.
int to_wire(double v) {
  if (!std::isfinite(v)) return 0;
  return static_cast<int>(std::lround(std::clamp(v, -32767.0, 32767.0)));
}
int to_tenth_in(double m) { return to_wire(m * kTenthInchPerMeter); }
int to_tenth_deg(double rad) { return to_wire(rad * kTenthDegPerRad); }

// Moves `current` toward `target` by at most max_step.
double slew(double current, double target, double max_step) {
  return current + std::clamp(target - current, -max_step, max_step);
}

constexpr int64_t kMinBackoffNs = 100 * rt::kNsPerMs;
constexpr int64_t kMaxBackoffNs = 5 * rt::kNsPerSec;

}  // namespace

const Velocity& CommandShaper::shape(const Velocity& target, int64_t now_ns) {
  const double dt = last_ns_ == 0 ? 0.0 : static_cast<double>(now_ns - last_ns_) / rt::kNsPerSec;
  last_ns_ = now_ns;
  // A long gap (a stalled caller) must not license a jump to full speed.
  const double step = std::clamp(dt, 0.0, 0.5);
  current_.trans_mps = slew(current_.trans_mps, std::clamp(target.trans_mps, -config_.max_trans_mps, config_.max_trans_mps),
                            config_.max_trans_accel * step);
  current_.steer_radps =
      slew(current_.steer_radps, std::clamp(target.steer_radps, -config_.max_steer_radps, config_.max_steer_radps),
           config_.max_steer_accel * step);
  current_.turret_radps =
      slew(current_.turret_radps, std::clamp(target.turret_radps, -config_.max_turret_radps, config_.max_turret_radps),
           config_.max_turret_accel * step);
  return current_;
}

double exchange_wire_seconds(const DriverConfig& config) {
  const std::size_t command = nomad::vm(0, 0, 0).size + nomad::kOverhead;
  const std::size_t reply = nomad::state_packet(nomad::kVm, nomad::State{}, config.mask).size + nomad::kOverhead;
  return static_cast<double>(command + reply) * 10.0 / config.baud;
}

int64_t ReconnectBackoff::failed(int64_t now_ns) {
  delay_ns_ = delay_ns_ == 0 ? kMinBackoffNs : std::min(kMaxBackoffNs, delay_ns_ * 2);
  next_ns_ = now_ns + delay_ns_;
  return delay_ns_;
}

const char* link_status_name(LinkStatus s) {
  switch (s) {
    case LinkStatus::Ok: return "ok";
    case LinkStatus::Nak: return "nak";
    case LinkStatus::Timeout: return "timeout";
    case LinkStatus::HangUp: return "hang-up";
    case LinkStatus::IoError: return "i/o error";
    case LinkStatus::NotConnected: return "not connected";
    case LinkStatus::BadReply: return "bad reply";
    case LinkStatus::Rejected: return "command rejected";
  }
  return "?";
}

void StateAbsorber::absorb(const nomad::State& raw, int64_t stamp_ns, RobotState& out) {
  if (!primed_) {
    ux_.reset(raw.x);
    uy_.reset(raw.y);
    usteer_.reset(raw.steer);
    uturret_.reset(raw.turret);
    primed_ = true;
  }
  out.raw = raw;
  out.x_m = static_cast<double>(ux_.update(raw.x)) / kTenthInchPerMeter;
  out.y_m = static_cast<double>(uy_.update(raw.y)) / kTenthInchPerMeter;
  out.steer_rad = static_cast<double>(usteer_.update(raw.steer)) / kTenthDegPerRad;
  out.turret_rad = static_cast<double>(uturret_.update(raw.turret)) / kTenthDegPerRad;
  out.v_trans_mps = raw.v_trans / kTenthInchPerMeter;
  out.v_steer_radps = raw.v_steer / kTenthDegPerRad;
  out.v_turret_radps = raw.v_turret / kTenthDegPerRad;
  out.bumpers = raw.bumpers;
  out.motor_status = raw.motor_status;
  out.clock_ms = raw.clock_ms;
  out.cpu_volts = nomad::cpu_volts(raw.cpu_voltage_raw);
  out.motor_volts = nomad::motor_volts(raw.motor_voltage_raw);
  ++out.seq;
  out.stamp_ns = stamp_ns;
}

int64_t Unwrapper::update(int raw) {
  if (!primed_) {
    reset(raw);
    return total_;
  }
  int delta = raw - last_;
  if (delta > period_ / 2) delta -= period_;
  if (delta < -period_ / 2) delta += period_;
  total_ += delta;
  last_ = raw;
  return total_;
}

NomadDriver::NomadDriver(DriverConfig config) : config_(config) {}

void NomadDriver::set_error(const char* what, int err) {
  if (err != 0)
    std::snprintf(last_error_, sizeof last_error_, "%s: %s: %s", path_.c_str(), what, std::strerror(err));
  else
    std::snprintf(last_error_, sizeof last_error_, "%s: %s", path_.c_str(), what);
}

rt::Status NomadDriver::connect(const std::string& path) {
  path_ = path;
  connected_ = false;
  if (config_.motion_timeout_s < 1 || config_.motion_timeout_s > 255) {
    std::snprintf(last_error_, sizeof last_error_, "motion timeout must be 1 to 255 whole seconds, got %d",
                  config_.motion_timeout_s);
    return rt::make_error(last_error_);
  }
  rt::Status opened = port_.open(path, config_.baud);
  if (!opened) {
    std::snprintf(last_error_, sizeof last_error_, "%s", opened.error().message.c_str());
    return opened;
  }
  decoder_.reset();
  absorber_.reset();
  connected_ = true;
  // Connect handshake: ct answers with the first state. Every step is
  // idempotent, so a step whose reply was lost on a noisy line is sent
  // again (up to kHandshakeTries) rather than failing the whole connect;
  // each try allows a few reply timeouts, at least 300 ms.
  constexpr int kHandshakeTries = 4;
  const int handshake_ms = std::max(300, 4 * config_.reply_timeout_ms);
  const struct {
    nomad::Packet packet;
    const char* what;
  } steps[] = {
      {nomad::ct(config_.mask), "sensor mask (ct)"},
      {nomad::conf_tm(static_cast<uint8_t>(config_.motion_timeout_s)), "motion timeout (conf_tm)"},
      {nomad::ac(static_cast<unsigned>(to_tenth_in(config_.max_trans_accel)),
                 static_cast<unsigned>(to_tenth_deg(config_.max_steer_accel)),
                 static_cast<unsigned>(to_tenth_deg(config_.max_turret_accel))),
       "accelerations (ac)"},
  };
  for (const auto& step : steps) {
    LinkStatus st = LinkStatus::Ok;
    for (int attempt = 0; attempt < kHandshakeTries; ++attempt) {
      st = exchange(step.packet, handshake_ms);
      if (st == LinkStatus::Ok || st == LinkStatus::HangUp || st == LinkStatus::NotConnected) break;
    }
    if (st != LinkStatus::Ok) {
      char msg[sizeof last_error_ + 200];
      std::snprintf(msg, sizeof msg, "%s: handshake failed at %s: %s (%s)", path.c_str(), step.what,
                    link_status_name(st), last_error_);
      connected_ = false;
      port_.close();
      const std::size_t n = std::min(std::strlen(msg), sizeof last_error_ - 1);
      std::memcpy(last_error_, msg, n);
      last_error_[n] = '\0';
      return rt::make_error(msg);
    }
  }
  shaper_.reset();
  return rt::Ok{};
}

void NomadDriver::disconnect() {
  connected_ = false;
  port_.close();
}

bool NomadDriver::absorb_state(const nomad::Packet& reply) {
  nomad::State raw = state_.raw;
  if (!nomad::decode_state(reply.payload.data(), reply.size, config_.mask, raw)) {
    ++counters_.bad_replies;
    std::snprintf(last_error_, sizeof last_error_,
                  "%s: %s reply carries a %u-byte state, which does not match the sensor mask sent with ct "
                  "(is the robot configured for another mask?)",
                  path_.c_str(), nomad::op_name(reply.type), static_cast<unsigned>(reply.size));
    return false;
  }
  absorber_.absorb(raw, rt::now_ns(), state_);
  return true;
}

LinkStatus NomadDriver::exchange(const nomad::Packet& command, int timeout_ms) {
  if (!connected()) return LinkStatus::NotConnected;
  uint8_t frame[nomad::kMaxFrame];
  const std::size_t n = nomad::encode(command, frame);
  // As the original library: discard whatever is left on the line, then
  // send, then wait for the reply to this command.
  port_.flush_input();
  decoder_.reset();
  const int64_t deadline = rt::now_ns() + static_cast<int64_t>(timeout_ms) * rt::kNsPerMs;
  auto fail = [this](LinkStatus st, const char* what, int err) {
    set_error(what, err);
    if (st == LinkStatus::HangUp) {
      ++counters_.hangups;
      disconnect();
    } else if (st == LinkStatus::Timeout) {
      ++counters_.timeouts;
    } else if (st == LinkStatus::IoError) {
      ++counters_.io_errors;
    }
    return st;
  };
  const IoResult w = port_.write_all(frame, n, timeout_ms);
  if (w.kind == IoResult::HangUp) return fail(LinkStatus::HangUp, "hang-up while writing", w.err);
  if (w.kind == IoResult::Timeout) return fail(LinkStatus::Timeout, "write timed out", 0);
  if (w.kind == IoResult::Error) return fail(LinkStatus::IoError, "write failed", w.err);

  bool done = false;
  LinkStatus result = LinkStatus::Ok;
  auto on_frame = [&](const nomad::Packet& p) {
    if (done) return;
    if (p.type == nomad::kNak) {
      ++counters_.naks;
      std::snprintf(last_error_, sizeof last_error_, "%s: the robot refused %s (NAK)", path_.c_str(),
                    nomad::op_name(command.type));
      result = LinkStatus::Nak;
      done = true;
    } else if (p.type == command.type) {
      if (!absorb_state(p)) result = LinkStatus::BadReply;
      done = true;
    } else {
      ++counters_.unexpected_replies;
    }
  };
  auto on_reject = [&](nomad::Reject r, std::size_t bytes) {
    if (r == nomad::Reject::Garbage) counters_.garbage_bytes += bytes;
    else ++counters_.rejected_frames;
  };
  uint8_t buf[256];
  while (!done) {
    const int64_t left_ns = deadline - rt::now_ns();
    if (left_ns <= 0) return fail(LinkStatus::Timeout, "no reply in time", 0);
    const IoResult r = port_.read_some(buf, sizeof buf, static_cast<int>((left_ns + rt::kNsPerMs - 1) / rt::kNsPerMs));
    if (r.kind == IoResult::Timeout) return fail(LinkStatus::Timeout, "no reply in time", 0);
    if (r.kind == IoResult::HangUp) return fail(LinkStatus::HangUp, "hang-up", r.err);
    if (r.kind == IoResult::Error) return fail(LinkStatus::IoError, "read failed", r.err);
    decoder_.feed(buf, r.bytes, on_frame, on_reject);
  }
  ++counters_.exchanges;
  return result;
}

LinkStatus NomadDriver::drive(double trans_mps, double steer_radps, double turret_radps, int64_t now_ns) {
  if (!std::isfinite(trans_mps) || !std::isfinite(steer_radps) || !std::isfinite(turret_radps)) {
    ++counters_.rejected_commands;
    const LinkStatus st = stop();
    if (st != LinkStatus::Ok) return st;
    std::snprintf(last_error_, sizeof last_error_, "non-finite velocity command (%g, %g, %g) refused; robot stopped",
                  trans_mps, steer_radps, turret_radps);
    return LinkStatus::Rejected;
  }
  // The host-side slew keeps commands continuous; the robot also applies
  // the accelerations sent with ac at connect.
  const Velocity& v = shaper_.shape({trans_mps, steer_radps, turret_radps}, now_ns);
  return exchange(nomad::vm(to_tenth_in(v.trans_mps), to_tenth_deg(v.steer_radps), to_tenth_deg(v.turret_radps)),
                  config_.reply_timeout_ms);
}

LinkStatus NomadDriver::stop() {
  shaper_.reset();
  return exchange(nomad::st(), config_.reply_timeout_ms);
}

LinkStatus NomadDriver::limp() {
  shaper_.reset();
  return exchange(nomad::lp(), config_.reply_timeout_ms);
}

LinkStatus NomadDriver::refresh() { return exchange(nomad::gs(), config_.reply_timeout_ms); }

LinkStatus NomadDriver::define_position(double x_m, double y_m) {
  // The reply carries the new position: re-prime the unwrappers on it
  // instead of reading the jump as motion.
  absorber_.reset();
  return exchange(nomad::dp(to_tenth_in(x_m), to_tenth_in(y_m)), config_.reply_timeout_ms);
}

}  // namespace fio
