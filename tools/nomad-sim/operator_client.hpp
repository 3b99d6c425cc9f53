// The simulated guide as navd's operator (nomad-sim --operate): a person
// walking beside the robot who sees where it truly is, and teaches navd a
// world's route through navd's control socket (pipeline/CONTROL.md) as they
// would with navctl: waits until navd is idle with the robot link and the
// camera up, `teach start`, teleop `drive` renewed at ~10 Hz along the route
// (sim::Guide, from the ground truth), `mark NAME` at the route's places,
// answers a proposed junction by what they see (accept only where the robot
// has truly been before), and `teach stop` at the end. Real time: navd runs in
// real time. Each request is logged with navd's refusals; a refusal of
// something teaching needs ends the run with the reason.
#pragma once

#include <nlohmann/json.hpp>

#include <atomic>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "guide.hpp"
#include "pipeline/control_client.hpp"

namespace sim {

using pipeline::control::ControlClient;

// The robot's true pose as the person sees it (nomad-sim's ground truth; t on
// the truth log's clock).
struct TruePose {
  double t = 0.0, x = 0.0, y = 0.0, steer = 0.0, turret = 0.0;
};

struct OperatorConfig {
  std::string socket;                // navd's control socket
  std::string marks_out;             // JSON lines, one per MARK: place, x, y, steer, turret, t; empty: none
  double rate_hz = 10.0;             // drive renewals (navd's deadman is 0.5 s)
  double ready_timeout_s = 60.0;     // navd up, idle, link and camera up
  double settle_timeout_s = 10.0;    // teach stop -> idle
  double revisit_m = 0.5;            // a junction is true when the robot is this near where it was ...
  double revisit_after_s = 20.0;     // ... at the proposed key scene, more than this long before
  int max_refused_drives = 5;        // in a row: teleop is not getting through
};

// Where the robot truly was when navd first reported each key scene as its
// current one (status `key_scene`): what the person beside it remembers of
// the places navd recorded.
using SceneTruth = std::map<int64_t, TruePose>;

// A person's answer to navd's proposal that the robot is back at key scene
// `candidate`: true when the robot is now within revisit_m of where it was
// when navd recorded that key scene, more than revisit_after_s ago. A key
// scene never reported is judged by the nearest one reported within two ids
// of it (key scenes are numbered along the route); none: false.
bool junction_is_true(const SceneTruth& scenes, int64_t candidate, const TruePose& now, double revisit_m,
                      double revisit_after_s);

struct OperatorResult {
  bool ok = false;
  std::string error;  // why not, one line
  int marks = 0, junctions_accepted = 0, junctions_rejected = 0, junctions_withdrawn = 0, refusals = 0;
  int64_t key_scenes = 0;  // after teach stop
  double teach_start_t = 0.0, teach_stop_t = 0.0;  // truth clock
};

class Operator {
 public:
  // truth() returns the robot's current true pose; stop ends the run early.
  Operator(const Route& route, OperatorConfig config, std::function<TruePose()> truth,
           const std::atomic<bool>& stop, const fio::DriverConfig& limits = {});

  // Teaches the route to the end (or fails); logs to standard error.
  OperatorResult run();

 private:
  // Sends a request, logging it and a refusal; nullopt when navd is gone. An
  // answer to a junction proposal navd withdrew meanwhile (it proposes and
  // withdraws as the view changes) is logged as withdrawn, not counted as a
  // refusal.
  std::optional<pipeline::control::Reply> send(const pipeline::control::ControlRequest& q, bool log = true,
                                               bool answers_proposal = false);
  std::optional<pipeline::control::Reply> status();
  bool wait_ready();
  bool fail(const std::string& why);
  bool write_mark(std::string_view place, const TruePose& p);
  void sleep_until_tick(int64_t& next_ns) const;

  const Route& route_;
  OperatorConfig config_;
  std::function<TruePose()> truth_;
  const std::atomic<bool>& stop_;
  fio::DriverConfig limits_;
  ControlClient client_;
  OperatorResult result_;
  std::FILE* marks_ = nullptr;
  std::string last_state_;
};

}  // namespace sim
