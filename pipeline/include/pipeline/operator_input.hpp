// The operator's buttons and gamepad (fio::InputReader) acting on the
// daemon, on the control thread: TEACH toggles teaching, MARK names the
// current place (place-N), REPEAT repeats to the end of the route taught
// last, STOP halts the servo at once and then stops everything from any
// state. The gamepad drives while its deadman is held, renewed here at
// kRenewS because a stick held still sends nothing; a device that goes
// away stops teleop. Every event and every refusal is logged.
#pragma once

#include <memory>
#include <span>
#include <vector>

#include "fio/input_device.hpp"
#include "pipeline/config.hpp"
#include "pipeline/daemon.hpp"

namespace pipeline {

class OperatorInput {
 public:
  static constexpr double kRenewS = 0.1;  // well inside the 0.5 s teleop deadman

  explicit OperatorInput(const InputConfig& config);
  // The open devices' descriptors, for the control thread's wait.
  std::span<const int> fds();
  // Reads every device and acts; call after each wait (at least every 50 ms).
  void step(Daemon& daemon, int64_t now_ns);
  bool enabled() const { return !readers_.empty(); }

 private:
  void on_event(Daemon& daemon, const fio::InputReader& from, const fio::OperatorEvent& e, int64_t now_ns);
  void button(Daemon& daemon, fio::OperatorButton b);

  std::vector<std::unique_ptr<fio::InputReader>> readers_;
  std::vector<int> fds_;
  bool teleop_ = false;       // the gamepad's deadman is held
  fio::Velocity command_;
  int64_t renewed_ns_ = 0;
};

}  // namespace pipeline
