// OperatorInput: see pipeline/operator_input.hpp.
#include "pipeline/operator_input.hpp"

#include <spdlog/spdlog.h>

#include "rt/clock.hpp"

namespace pipeline {

OperatorInput::OperatorInput(const InputConfig& config) {
  for (const std::string& path : {config.device, config.gamepad})
    if (!path.empty()) readers_.push_back(std::make_unique<fio::InputReader>(path, config.map));
}

std::span<const int> OperatorInput::fds() {
  fds_.clear();
  for (const auto& r : readers_)
    if (r->is_open()) fds_.push_back(r->fd());
  return fds_;
}

void OperatorInput::button(Daemon& daemon, fio::OperatorButton b) {
  ModeRequest q;
  switch (b) {
    case fio::OperatorButton::Stop: {
      daemon.halt();  // first: the servo holds from its next cycle
      const std::string r = daemon.stop_motion();
      spdlog::info("input: STOP: {}", r.empty() ? "everything stopped" : r);
      return;
    }
    case fio::OperatorButton::Teach:
      q.kind = daemon.status().navigator.mode == NavigatorStatus::Teach ? ModeRequest::TeachStop
                                                                         : ModeRequest::TeachStart;
      break;
    case fio::OperatorButton::Mark: q.kind = ModeRequest::Mark; break;
    case fio::OperatorButton::Repeat: q.kind = ModeRequest::Repeat; break;
  }
  const std::string r = daemon.navigate(q);
  if (r.empty()) spdlog::info("input: {}: {}", fio::operator_button_name(b), daemon.status().navigator.note);
  else spdlog::warn("input: {}: {}", fio::operator_button_name(b), r);
}

void OperatorInput::on_event(Daemon& daemon, const fio::InputReader& from, const fio::OperatorEvent& e,
                             int64_t now_ns) {
  switch (e.kind) {
    case fio::OperatorEvent::Button: return button(daemon, e.button);
    case fio::OperatorEvent::Teleop:
      teleop_ = e.teleop.deadman;
      command_ = e.teleop.command;
      renewed_ns_ = 0;  // act on it now
      if (!teleop_) (void)daemon.drive(0.0, 0.0, 0.0);
      return;
    case fio::OperatorEvent::Opened: spdlog::info("input: {}: {}", from.path(), e.detail); return;
    case fio::OperatorEvent::Lost:
      spdlog::warn("input: {}: lost ({}); teleop stopped; reopening when it is back", from.path(), e.detail);
      if (teleop_) (void)daemon.drive(0.0, 0.0, 0.0);
      teleop_ = false;
      return;
    case fio::OperatorEvent::OpenFailed: spdlog::warn("input: {}: {}", from.path(), e.detail); return;
    case fio::OperatorEvent::Refused:
      spdlog::warn("input: {}: {} record(s) refused: {}", from.path(), e.count, e.detail);
      return;
  }
  (void)now_ns;
}

void OperatorInput::step(Daemon& daemon, int64_t now_ns) {
  for (const auto& r : readers_)
    for (const fio::OperatorEvent& e : r->poll(now_ns)) on_event(daemon, *r, e, now_ns);
  if (teleop_ && now_ns - renewed_ns_ >= static_cast<int64_t>(kRenewS * rt::kNsPerSec)) {
    renewed_ns_ = now_ns;
    const std::string r = daemon.drive(command_.trans_mps, command_.steer_radps, command_.turret_radps);
    if (!r.empty()) {
      spdlog::warn("input: gamepad: {}", r);
      teleop_ = false;  // said once; the deadman must be pressed again
    }
  }
}

}  // namespace pipeline
