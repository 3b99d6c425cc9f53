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

int to_tenth_in(double m) { return static_cast<int>(std::lround(m * kTenthInchPerMeter)); }
int to_tenth_deg(double rad) { return static_cast<int>(std::lround(rad * kTenthDegPerRad)); }

// Moves `current` toward `target` by at most max_step.
double slew(double current, double target, double max_step) {
  return current + std::clamp(target - current, -max_step, max_step);
}

constexpr int64_t kMinBackoffNs = 100 * rt::kNsPerMs;
constexpr int64_t kMaxBackoffNs = 5 * rt::kNsPerSec;
constexpr int kFailuresBeforeReconnect = 3;

}  // namespace

const char* link_status_name(LinkStatus s) {
  switch (s) {
    case LinkStatus::Ok: return "ok";
    case LinkStatus::Nak: return "nak";
    case LinkStatus::Timeout: return "timeout";
    case LinkStatus::HangUp: return "hang-up";
    case LinkStatus::IoError: return "i/o error";
    case LinkStatus::NotConnected: return "not connected";
  }
  return "?";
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
  rt::Status opened = port_.open(path, config_.baud);
  if (!opened) {
    std::snprintf(last_error_, sizeof last_error_, "%s", opened.error().message.c_str());
    return opened;
  }
  decoder_.reset();
  unwrap_primed_ = false;
  connected_ = true;
  // Connect handshake: ct answers with the first state; the handshake
  // allows the library's generous 1 s per reply.
  const int handshake_ms = std::max(1000, config_.reply_timeout_ms);
  const struct {
    nomad::Packet packet;
    const char* what;
  } steps[] = {
      {nomad::ct(config_.mask), "sensor mask (ct)"},
      {nomad::conf_tm(static_cast<uint8_t>(std::clamp(std::lround(config_.motion_timeout_s), 0L, 255L))),
       "motion timeout (conf_tm)"},
      {nomad::ac(static_cast<unsigned>(to_tenth_in(config_.max_trans_accel)),
                 static_cast<unsigned>(to_tenth_deg(config_.max_steer_accel)),
                 static_cast<unsigned>(to_tenth_deg(config_.max_turret_accel))),
       "accelerations (ac)"},
  };
  for (const auto& step : steps) {
    const LinkStatus st = exchange(step.packet, handshake_ms);
    if (st != LinkStatus::Ok) {
      char msg[200];
      std::snprintf(msg, sizeof msg, "%s: handshake failed at %s: %s", path.c_str(), step.what, link_status_name(st));
      connected_ = false;
      port_.close();
      std::snprintf(last_error_, sizeof last_error_, "%s", msg);
      return rt::make_error(msg);
    }
  }
  cmd_trans_ = cmd_steer_ = cmd_turret_ = 0.0;
  last_drive_ns_ = 0;
  consecutive_failures_ = 0;
  backoff_ns_ = 0;
  return rt::Ok{};
}

void NomadDriver::disconnect() {
  connected_ = false;
  port_.close();
}

void NomadDriver::absorb_state(const nomad::Packet& reply) {
  nomad::State raw = state_.raw;
  if (!nomad::decode_state(reply.payload.data(), reply.size, config_.mask, raw)) {
    ++counters_.unexpected_replies;
    return;
  }
  if (!unwrap_primed_) {
    ux_.reset(raw.x);
    uy_.reset(raw.y);
    usteer_.reset(raw.steer);
    uturret_.reset(raw.turret);
    unwrap_primed_ = true;
  }
  state_.raw = raw;
  state_.x_m = static_cast<double>(ux_.update(raw.x)) / kTenthInchPerMeter;
  state_.y_m = static_cast<double>(uy_.update(raw.y)) / kTenthInchPerMeter;
  state_.steer_rad = static_cast<double>(usteer_.update(raw.steer)) / kTenthDegPerRad;
  state_.turret_rad = static_cast<double>(uturret_.update(raw.turret)) / kTenthDegPerRad;
  state_.v_trans_mps = raw.v_trans / kTenthInchPerMeter;
  state_.v_steer_radps = raw.v_steer / kTenthDegPerRad;
  state_.v_turret_radps = raw.v_turret / kTenthDegPerRad;
  state_.bumpers = raw.bumpers;
  state_.motor_status = raw.motor_status;
  state_.clock_ms = raw.clock_ms;
  state_.cpu_volts = nomad::cpu_volts(raw.cpu_voltage_raw);
  state_.motor_volts = nomad::motor_volts(raw.motor_voltage_raw);
  ++state_.seq;
  state_.stamp_ns = rt::now_ns();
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
    ++consecutive_failures_;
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
      result = LinkStatus::Nak;
      done = true;
    } else if (p.type == command.type) {
      absorb_state(p);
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
  consecutive_failures_ = 0;
  return result;
}

LinkStatus NomadDriver::drive(double trans_mps, double steer_radps, double turret_radps, int64_t now_ns) {
  const double dt = last_drive_ns_ == 0 ? 0.0 : static_cast<double>(now_ns - last_drive_ns_) / rt::kNsPerSec;
  last_drive_ns_ = now_ns;
  const double t = std::clamp(trans_mps, -config_.max_trans_mps, config_.max_trans_mps);
  const double s = std::clamp(steer_radps, -config_.max_steer_radps, config_.max_steer_radps);
  const double r = std::clamp(turret_radps, -config_.max_turret_radps, config_.max_turret_radps);
  // The host-side slew keeps commands continuous; the robot also applies
  // the accelerations sent with ac at connect.
  const double step = std::min(dt, 0.5);
  cmd_trans_ = slew(cmd_trans_, t, config_.max_trans_accel * step);
  cmd_steer_ = slew(cmd_steer_, s, config_.max_steer_accel * step);
  cmd_turret_ = slew(cmd_turret_, r, config_.max_turret_accel * step);
  return exchange(nomad::vm(to_tenth_in(cmd_trans_), to_tenth_deg(cmd_steer_), to_tenth_deg(cmd_turret_)),
                  config_.reply_timeout_ms);
}

LinkStatus NomadDriver::stop() {
  cmd_trans_ = cmd_steer_ = cmd_turret_ = 0.0;
  return exchange(nomad::st(), config_.reply_timeout_ms);
}

LinkStatus NomadDriver::limp() {
  cmd_trans_ = cmd_steer_ = cmd_turret_ = 0.0;
  return exchange(nomad::lp(), config_.reply_timeout_ms);
}

LinkStatus NomadDriver::refresh() { return exchange(nomad::gs(), config_.reply_timeout_ms); }

LinkStatus NomadDriver::define_position(double x_m, double y_m) {
  // The reply carries the new position: re-prime the unwrappers on it
  // instead of reading the jump as motion.
  unwrap_primed_ = false;
  return exchange(nomad::dp(to_tenth_in(x_m), to_tenth_in(y_m)), config_.reply_timeout_ms);
}

// Runs on the servo thread only after a fault; connect() builds its error
// message with std::string, the one allocation on this path.
bool NomadDriver::reconnect_if_due(int64_t now_ns) {
  if (connected() && consecutive_failures_ < kFailuresBeforeReconnect) return false;
  if (now_ns < next_reconnect_ns_) return false;
  backoff_ns_ = backoff_ns_ == 0 ? kMinBackoffNs : std::min(kMaxBackoffNs, backoff_ns_ * 2);
  next_reconnect_ns_ = now_ns + backoff_ns_;
  port_.close();
  connected_ = false;
  if (!connect(path_)) return false;
  ++counters_.reconnects;
  return true;
}

}  // namespace fio
