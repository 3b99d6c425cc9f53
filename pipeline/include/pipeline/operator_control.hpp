// What each control-socket request does to the daemon: the handler the
// control thread gives to control::ControlServer. It runs on the control
// thread only (not real-time), so it may build JSON and wait briefly for the
// servo stage to acknowledge a clear.
#pragma once

#include "pipeline/control_protocol.hpp"
#include "pipeline/daemon.hpp"

namespace pipeline {

control::Reply handle_request(Daemon& daemon, const control::ControlRequest& request);

// The status reply: CONTRACTS.md's keys first, then navd's own (holds,
// odometry, sonar, counters).
control::Reply status_reply(const DaemonStatus& status);

}  // namespace pipeline
