// handle_request: see pipeline/operator_control.hpp.
#include "pipeline/operator_control.hpp"

#include <string>

namespace pipeline {
namespace {

control::Reply answer(const std::string& refusal) {
  return refusal.empty() ? control::ok_reply() : control::refusal(refusal);
}

nlohmann::ordered_json hold_names(uint32_t holds) {
  static constexpr struct {
    uint32_t bit;
    const char* name;
  } kNames[] = {{kHoldNoCommand, "stale_command"}, {kHoldCameraStalled, "camera_stalled"},
                {kHoldObstacle, "obstacle"},       {kHoldBumperContact, "bumper_contact"},
                {kHoldBadCommand, "bad_command"},  {kHoldFault, "fault"},
                {kHoldLinkDown, "link_down"}};
  auto list = nlohmann::ordered_json::array();
  for (const auto& n : kNames)
    if (holds & n.bit) list.push_back(n.name);
  return list;
}

}  // namespace

control::Reply status_reply(const DaemonStatus& d) {
  const ServoStats& v = d.servo;
  control::StatusReport r;
  r.state = v.fault != Fault::None ? control::OperatorState::fault : control::OperatorState::idle;
  r.link_up = v.link_up;
  r.camera_ok = !d.camera.stalled && !d.camera.failed;
  if (v.fault != Fault::None) r.fault = std::string(fault_name(v.fault)) + ": " + v.fault_reason;
  r.link_quality = v.link_quality;
  control::Reply j = control::status_reply(r);
  j["dry_run"] = d.dry_run;
  j["moving"] = v.moving;
  j["teleop"] = v.teleop;
  j["holds"] = hold_names(v.holds);
  j["odometry"] = {{"x_m", v.odometry.x_m},
                   {"y_m", v.odometry.y_m},
                   {"steer_rad", v.odometry.steer_rad},
                   {"turret_rad", v.odometry.turret_rad},
                   {"seq", v.odometry.seq}};
  j["bumpers"] = v.bumpers;
  j["nearest_obstacle_m"] = v.nearest_obstacle_m < 0 ? nlohmann::ordered_json(nullptr)
                                                     : nlohmann::ordered_json(v.nearest_obstacle_m);
  j["camera_frames"] = d.camera.frames;
  j["servo_hz"] = d.servo_hz;
  j["servo_configured_hz"] = d.servo_configured_hz;
  j["exchanges"] = v.exchanges;
  j["link_failures"] = v.link_failures;
  j["reconnects"] = v.reconnects;
  j["bumper_hits"] = v.bumper_hits;
  j["obstacle_holds"] = v.obstacle_holds;
  j["faults"] = v.faults;
  return j;
}

control::Reply handle_request(Daemon& daemon, const control::ControlRequest& q) {
  using control::Command;
  switch (q.command) {
    case Command::status: return status_reply(daemon.status());
    case Command::drive: return answer(daemon.drive(q.trans, q.steer, q.turret));
    case Command::stop: return answer(daemon.stop_motion());
    case Command::clear: return answer(daemon.clear());
    case Command::teach:
    case Command::mark:
    case Command::junction:
    case Command::repeat:
    case Command::where:
    case Command::maps:
      return control::refusal(std::string(control::command_name(q.command)) +
                              ": not available: this navd cannot teach or repeat routes yet");
  }
  return control::refusal("unknown command");
}

}  // namespace pipeline
