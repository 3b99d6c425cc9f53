// The simulated human guide of tests and the demo: walks the robot along a
// world's route by teleop, as a person beside it would. It sees the robot's
// true pose, and answers with the synchro drive's command (translation
// along the wheels' heading, steering rate, turret rate; the base never
// rotates, SERVO.md "Frames") within the driver's limits. It holds the
// corridor's centre line with a look-ahead, slows for gentle bends, and at a
// sharp corner, a place or the end it stops, steers the wheels and turns the
// turret to the new heading, then goes on. Standing on a marked waypoint it
// presses MARK with the place's name and waits a moment; after the last,
// DONE. Deterministic;
// time is passed in; no allocation per update.
#pragma once

#include <string_view>

#include "fio/nomad_driver.hpp"
#include "world.hpp"

namespace sim {

struct GuideConfig {
  double lookahead_m = 0.8;       // the centre line is rejoined over this distance
  double sharp_turn_rad = 0.35;   // a bend sharper than this (20 deg) is a stop-and-turn corner
  double decel_mps2 = 0.25;       // braking toward a stop, well inside the driver's 0.762
  double arrive_m = 0.01;         // a stop is reached within this distance
  double aligned_rad = 0.01;      // wheels and turret count as turned within this
  double steer_gain = 2.5;        // 1/s: steering rate per radian of steering error
  double turret_gain = 2.5;
  double min_speed_mps = 0.03;    // creeping speed for the last centimetres of a stop
  double mark_dwell_s = 1.0;      // standing at a place after MARK, as a person would
};

// One update's answer: the teleop command and, at most one, an event.
struct GuideCommand {
  double trans_mps = 0.0, steer_radps = 0.0, turret_radps = 0.0;
  std::string_view mark;  // non-empty on the update the guide presses MARK (points into the route)
  bool done = false;      // the route is finished and the robot stands still (stays true)
};

class Guide {
 public:
  // The route must outlive the guide; limits are the driver's speeds.
  Guide(const Route& route, const fio::DriverConfig& limits = {}, GuideConfig config = {});

  // The robot's true pose (world frame: x, y, steering and turret headings)
  // at time t; updates may come at any rate, in time order.
  GuideCommand update(double x_m, double y_m, double steer_rad, double turret_rad, double t);

  bool done() const { return phase_ == Phase::Done; }
  std::size_t waypoint() const { return next_; }  // index of the waypoint being driven to
  const Route& route() const { return route_; }

 private:
  enum class Phase { Turn, Drive, Settle, Done };
  // The segment ending at waypoint k, and its heading.
  cv::Point2d from(std::size_t k) const;
  double heading(std::size_t k) const;
  double turret_target(std::size_t k) const;
  bool stops_at(std::size_t k) const;  // a place, a sharp corner or the end
  GuideCommand update_drive(double x, double y, double steer, double turret);

  const Route& route_;
  fio::DriverConfig limits_;
  GuideConfig config_;
  Phase phase_ = Phase::Turn;
  std::size_t next_ = 0;
  double last_x_ = 0.0, last_y_ = 0.0, last_t_ = -1.0;
  bool mark_pressed_ = false;  // at the current stop
  double mark_t_ = 0.0;
};

}  // namespace sim
