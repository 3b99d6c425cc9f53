// handle_request: see pipeline/operator_control.hpp.
#include "pipeline/operator_control.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "pipeline/predictor.hpp"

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
                {kHoldLinkDown, "link_down"},      {kHoldStop, "stop"}};
  auto list = nlohmann::ordered_json::array();
  for (const auto& n : kNames)
    if (holds & n.bit) list.push_back(n.name);
  return list;
}

}  // namespace

control::Reply status_reply(const DaemonStatus& d) {
  const ServoStats& v = d.servo;
  const NavigatorStatus& n = d.navigator;
  control::StatusReport r;
  static constexpr control::OperatorState kStates[] = {control::OperatorState::idle, control::OperatorState::teach,
                                                       control::OperatorState::repeat, control::OperatorState::blocked};
  r.state = v.fault != Fault::None ? control::OperatorState::fault : kStates[n.mode];
  r.map = d.map_name;
  r.key_scenes = n.key_scenes;
  r.place = n.place;
  r.goal = n.goal;
  r.link_up = v.link_up;
  r.camera_ok = !d.camera.stalled && !d.camera.failed;
  if (v.fault != Fault::None) r.fault = std::string(fault_name(v.fault)) + ": " + v.fault_reason;
  r.link_quality = v.link_quality;
  control::Reply j = control::status_reply(r);
  j["durable_key_scenes"] = n.durable_key_scenes;
  j["map_loading"] = n.map_loading ? nlohmann::ordered_json{{"decoded_key_scenes", n.decoded_key_scenes},
                                                            {"key_scenes", n.key_scenes}}
                                   : nlohmann::ordered_json(nullptr);
  j["key_scene"] = n.current_key_scene ? nlohmann::ordered_json(n.current_key_scene) : nlohmann::ordered_json(nullptr);
  j["markers"] = n.markers;
  j["servoable"] = n.servoable;
  j["junction"] = n.proposal ? nlohmann::ordered_json{{"key_scene", n.proposal_key_scene}, {"score", n.proposal_score}}
                             : nlohmann::ordered_json(nullptr);
  // What the predictor thread says of the key scene servoed to: the view's
  // offset from it, and how many of its markers not tracked it placed.
  j["prediction"] = n.prediction_key_scene == 0
                        ? nlohmann::ordered_json(nullptr)
                        : nlohmann::ordered_json{
                              {"key_scene", n.prediction_key_scene},
                              {"located", n.prediction_failure == 0},
                              {"reason", failure_name(static_cast<PredictFailure>(n.prediction_failure))},
                              {"right_m", n.prediction_right_m},
                              {"forward_m", n.prediction_forward_m},
                              {"yaw_rad", n.prediction_yaw_rad},
                              {"predicted", n.predicted},
                              {"sigma_px_max", n.prediction_sigma_px}};
  j["note"] = n.note[0] ? nlohmann::ordered_json(n.note) : nlohmann::ordered_json(nullptr);
  j["recovery"] = n.recovery[0] ? nlohmann::ordered_json(n.recovery) : nlohmann::ordered_json(nullptr);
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
  // What the tracking loop made of them: frames it worked on, and those it
  // let go unprocessed because a newer one had come (a loop slower than the
  // camera, as on a loaded machine).
  j["frames_used"] = d.tracking.frames_used;
  j["frames_skipped"] = d.tracking.frames_skipped;
  j["tracking_hz"] = d.tracking_hz;
  j["predictor_hz"] = d.predictor_hz;
  j["servo_hz"] = d.servo_hz;
  j["servo_configured_hz"] = d.servo_configured_hz;
  j["exchanges"] = v.exchanges;
  j["link_failures"] = v.link_failures;
  j["reconnects"] = v.reconnects;
  j["bumper_hits"] = v.bumper_hits;
  j["obstacle_holds"] = v.obstacle_holds;
  j["stale_commands"] = v.stale_commands;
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
    case Command::repeat: {
      ModeRequest m;
      using control::Action;
      if (q.command == Command::teach) m.kind = q.action == Action::start ? ModeRequest::TeachStart : ModeRequest::TeachStop;
      if (q.command == Command::mark) m.kind = ModeRequest::Mark;
      if (q.command == Command::junction)
        m.kind = q.action == Action::accept ? ModeRequest::JunctionAccept : ModeRequest::JunctionReject;
      if (q.command == Command::repeat) m.kind = ModeRequest::Repeat;
      const std::string_view name = q.name.view();
      name.copy(m.name, std::min(name.size(), sizeof m.name - 1));
      return answer(daemon.navigate(m));
    }
    case Command::maps: {
      const DaemonStatus d = daemon.status();
      control::Reply j = control::ok_reply();
      auto maps = nlohmann::ordered_json::array();
      if (!d.map_name.empty())
        maps.push_back({{"map", d.map_name}, {"key_scenes", d.navigator.key_scenes}, {"open", true}});
      j["maps"] = maps;
      return j;
    }
    case Command::where: {
      ModeRequest m;
      m.kind = ModeRequest::Where;
      const ModeReply r = daemon.ask(m);
      if (!r.ok) return control::refusal(r.reason);
      const auto metres = [](double v) { return std::isfinite(v) ? nlohmann::ordered_json(v) : nlohmann::ordered_json(); };
      control::Reply j = control::ok_reply();
      j["key_scene"] = r.key_scene;
      j["score"] = r.score;
      j["offset"] = {{"right_m", metres(r.right_m)}, {"forward_m", metres(r.forward_m)}, {"yaw_rad", metres(r.yaw_rad)}};
      j["confirm"] = "navctl junction accept";
      return j;
    }
  }
  return control::refusal("unknown command");
}

}  // namespace pipeline
