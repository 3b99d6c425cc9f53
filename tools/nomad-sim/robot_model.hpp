// nomad-sim's robot: the Nomad 200's synchro drive (translation along the
// steering heading; steering and turret as independent rate- and
// acceleration-limited axes; the base never rotates), its odometry with
// configurable noise and wheel slip, the motion timeout, and the robot side
// of every command in NOMAD200.md. Deterministic for a seed; time is passed in.
#pragma once

#include <cstdint>
#include <random>
#include <vector>

#include "fio/nomad_protocol.hpp"

namespace sim {

struct RobotModelConfig {
  // Spec-sheet limits of the real robot (the driver clamps tighter).
  double max_trans_mps = 0.508;     // 20 in/s
  double max_steer_radps = 1.047;   // 60 deg/s
  double max_turret_radps = 1.571;  // 90 deg/s
  double odom_noise = 0.0;          // odometry distance noise, metres per sqrt(metre) travelled
  double odom_slip = 0.0;           // systematic wheel slip: odometry reads (1 + slip) x true distance
  double start_x_m = 0.0, start_y_m = 0.0, start_heading_rad = 0.0;
  uint64_t seed = 1;
};

// Ground truth in SI units.
struct Truth {
  double t = 0.0;
  double x_m = 0.0, y_m = 0.0;
  double steer_rad = 0.0, turret_rad = 0.0;  // physical angles (world frame)
  double v_trans_mps = 0.0, v_steer_radps = 0.0, v_turret_radps = 0.0;
  double odom_x_m = 0.0, odom_y_m = 0.0;     // what odometry believes
  bool timed_out = false;                     // stopped by the motion timeout
  uint32_t bumpers = 0;  // bit i: the bumper 18 x i degrees counter-clockwise of the base's start heading is closed
  double cmd_trans_mps = 0.0;  // the translation speed commanded in velocity mode (0 in other modes and after the motion timeout)
};

// What the serial side must do with a command.
struct Action {
  bool nak = false;
  double reply_not_before = 0.0;  // zr and ws: reply once motion has finished (or at this time)
  bool wait_axes = false;         // ws: reply as soon as these axes are still
  bool axes[3] = {false, false, false};
};

class RobotModel {
 public:
  explicit RobotModel(RobotModelConfig config);

  // Advances physics to time t (seconds since start); small fixed sub-steps.
  void step_to(double t);
  // Applies one decoded command at time t.
  Action handle(const fio::nomad::Packet& command, double t);
  // The state reply for command op, in the mask the host configured.
  fio::nomad::Packet reply(uint8_t op) const;
  bool axes_still(const bool axes[3]) const;

  Truth truth() const;
  const fio::nomad::SensorMask& mask() const { return mask_; }
  uint64_t motion_timeouts() const { return motion_timeouts_; }
  uint8_t conf_timeout_s() const { return timeout_s_; }
  // Walls the robot body (a disc of `radius_m`) cannot pass: contact stops
  // translation and sets the bumper bits facing the wall.
  struct Segment {
    double ax, ay, bx, by;
  };
  void set_walls(std::vector<Segment> walls, double radius_m = 0.235);
  uint32_t bumpers() const { return bumpers_ | pressed_; }
  // Bumpers closed from outside (a person's hand, an injected fault), on
  // top of any wall contact, until released with 0. Motion goes on: the
  // host must stop it.
  void press_bumpers(uint32_t bits) { pressed_ = bits; }

 private:
  enum class Mode : uint8_t { Velocity, Position, Limp };
  struct Axis {
    Mode mode = Mode::Velocity;
    double pos = 0.0, vel = 0.0;
    double target_vel = 0.0, target_pos = 0.0;
    double speed = 0.0;  // for position moves
    double accel = 0.0;
    double max_speed = 0.0;
    void step(double dt);
    void set_velocity(double v) {
      mode = Mode::Velocity;
      target_vel = v < -max_speed ? -max_speed : (v > max_speed ? max_speed : v);
    }
    void move_to(double p) {
      mode = Mode::Position;
      target_pos = p;
    }
  };
  void physics(double dt);
  fio::nomad::State raw_state() const;

  RobotModelConfig config_;
  Axis axis_[3];  // translation (distance travelled), steering, turret
  double t_ = 0.0;
  double x_ = 0.0, y_ = 0.0;
  double odom_x_ = 0.0, odom_y_ = 0.0;
  double steer_offset_ = 0.0, turret_offset_ = 0.0;  // da: reported = physical + offset
  double last_command_t_ = 0.0;
  uint8_t timeout_s_ = 0;
  bool timed_out_ = false;
  uint64_t motion_timeouts_ = 0;
  uint32_t bumpers_ = 0;
  uint32_t pressed_ = 0;
  std::vector<Segment> walls_;
  double radius_ = 0.235;
  double clearance(double x, double y, double& bearing) const;
  fio::nomad::SensorMask mask_ = fio::nomad::SensorMask::odometry_only();
  std::mt19937_64 rng_;
  std::normal_distribution<double> gauss_{0.0, 1.0};
};

}  // namespace sim
