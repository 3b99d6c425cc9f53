// What the in-process daemon tests share. The configuration they run with: a small synthetic
// camera at 50 fps, no real-time scheduling or memory locking (tests run as
// ordinary processes, several at once).
#pragma once

#include <chrono>
#include <functional>
#include <thread>

#include "pipeline/config.hpp"
#include "pipeline/daemon.hpp"

namespace testutil {

inline pipeline::NavdConfig small_daemon_config() {
  pipeline::NavdConfig c = pipeline::default_config();
  c.camera.width = 160;
  c.camera.height = 120;
  c.camera.fps = 50;
  c.camera.stall_timeout_s = 0.3;
  c.tracking.rate_hz = 50;
  c.servo.rate_hz = 20;
  c.lock_memory = false;
  c.camera.fifo_priority = c.tracking.fifo_priority = c.predictor.fifo_priority = c.servo.fifo_priority = 0;
  return c;
}

// Polls the daemon's status until pred holds or `within` passes.
inline bool eventually(pipeline::Daemon& d, const std::function<bool(const pipeline::DaemonStatus&)>& pred,
                       std::chrono::milliseconds within) {
  const auto until = std::chrono::steady_clock::now() + within;
  while (std::chrono::steady_clock::now() < until) {
    if (pred(d.status())) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return pred(d.status());
}

}  // namespace testutil
