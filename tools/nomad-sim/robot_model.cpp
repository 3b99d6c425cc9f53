// RobotModel: see robot_model.hpp. Units inside are SI; the protocol's
// 1/10 in and 1/10 deg appear only where commands are read and states built.
#include "robot_model.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace sim {
namespace {

namespace nomad = fio::nomad;

constexpr double kMPerTenthIn = 0.00254;
constexpr double kRadPerTenthDeg = std::numbers::pi / 1800.0;
constexpr double kSubStep = 0.001;

double slew(double cur, double target, double step) { return cur + std::clamp(target - cur, -step, step); }

int s16(const nomad::Packet& p, int i) {
  return nomad::from_sign_magnitude(static_cast<uint16_t>(p.payload[2 * i] | p.payload[2 * i + 1] << 8));
}
unsigned u16(const nomad::Packet& p, int i) {
  return static_cast<unsigned>(p.payload[2 * i] | p.payload[2 * i + 1] << 8);
}

// Expected payload size of each command the robot accepts; -1 = unknown.
int payload_size(uint8_t op) {
  switch (op) {
    case nomad::kAc: case nomad::kSp: case nomad::kPr: case nomad::kPa: case nomad::kVm: return 6;
    case nomad::kCt: return 7;
    case nomad::kGs: case nomad::kSt: case nomad::kLp: case nomad::kZr: return 0;
    case nomad::kDp: case nomad::kDa: return 4;
    case nomad::kConfTm: return 1;
    case nomad::kWs: return 4;
    case nomad::kMv: return 12;
    default: return -1;
  }
}

}  // namespace

void RobotModel::Axis::step(double dt) {
  switch (mode) {
    case Mode::Velocity:
      vel = slew(vel, target_vel, accel * dt);
      break;
    case Mode::Position: {
      const double err = target_pos - pos;
      // Trapezoidal profile: cruise at speed, brake in time to stop on target.
      const double v_des = std::copysign(std::min(speed, std::sqrt(2.0 * accel * std::abs(err))), err);
      vel = slew(vel, v_des, accel * dt);
      if (std::abs(err) < 1e-5 && std::abs(vel) < accel * dt * 2) {
        pos = target_pos;
        vel = 0.0;
        return;
      }
      break;
    }
    case Mode::Limp:
      vel = slew(vel, 0.0, accel * dt);
      break;
  }
  pos += vel * dt;
}

RobotModel::RobotModel(RobotModelConfig config) : config_(config), rng_(config.seed) {
  const double max[3] = {config.max_trans_mps, config.max_steer_radps, config.max_turret_radps};
  // The controller's power-on accelerations: 30 in/s^2, 90 deg/s^2.
  const double accel[3] = {0.762, 1.571, 1.571};
  for (int a = 0; a < 3; ++a) {
    axis_[a].max_speed = max[a];
    axis_[a].speed = max[a];
    axis_[a].accel = accel[a];
  }
  x_ = config.start_x_m;
  y_ = config.start_y_m;
  axis_[1].pos = axis_[2].pos = config.start_heading_rad;
}

void RobotModel::physics(double dt) {
  if (timeout_s_ > 0 && !timed_out_ && t_ - last_command_t_ > timeout_s_) {
    // The host fell silent: the robot aborts motion by itself.
    timed_out_ = true;
    ++motion_timeouts_;
    for (auto& a : axis_) a.set_velocity(0.0);
  }
  const double heading_before = axis_[1].pos;
  const double dist_before = axis_[0].pos;
  for (auto& a : axis_) a.step(dt);
  double d = axis_[0].pos - dist_before;
  const double heading = 0.5 * (heading_before + axis_[1].pos);
  if (!walls_.empty()) {
    double bearing = 0.0;
    const double nx = x_ + d * std::cos(heading), ny = y_ + d * std::sin(heading);
    if (d != 0.0 && clearance(nx, ny, bearing) < radius_) {
      // Contact: the body stays where it was; the bumper facing the wall
      // closes and the translation amplifier is cut.
      d = 0.0;
      axis_[0].pos = dist_before;
      axis_[0].vel = 0.0;
      axis_[0].set_velocity(0.0);
      const double rel = std::fmod(bearing - config_.start_heading_rad + 4 * std::numbers::pi, 2 * std::numbers::pi);
      bumpers_ |= 1u << std::min(19, static_cast<int>(rel / (2 * std::numbers::pi / 20)));
    } else if (bumpers_ != 0 && clearance(nx, ny, bearing) > radius_ + 0.005) {
      bumpers_ = 0;
    }
  }
  x_ += d * std::cos(heading);
  y_ += d * std::sin(heading);
  double measured = d * (1.0 + config_.odom_slip);
  if (config_.odom_noise > 0.0 && d != 0.0) measured += config_.odom_noise * std::sqrt(std::abs(d)) * gauss_(rng_);
  // Odometry's heading is the steering encoder, which is exact; its frame
  // starts at the robot's start pose (dp/da redefine it).
  const double odom_heading = heading - config_.start_heading_rad + steer_offset_;
  odom_x_ += measured * std::cos(odom_heading);
  odom_y_ += measured * std::sin(odom_heading);
  t_ += dt;
}

void RobotModel::step_to(double t) {
  while (t_ + kSubStep <= t) physics(kSubStep);
}

Action RobotModel::handle(const nomad::Packet& c, double t) {
  step_to(t);
  Action act;
  const int want = payload_size(c.type);
  if (want < 0 || want != c.size) {
    act.nak = true;
    return act;
  }
  last_command_t_ = t;
  timed_out_ = false;
  switch (c.type) {
    case nomad::kAc:
      axis_[0].accel = std::max(1e-3, u16(c, 0) * kMPerTenthIn);
      axis_[1].accel = std::max(1e-3, u16(c, 1) * kRadPerTenthDeg);
      axis_[2].accel = std::max(1e-3, u16(c, 2) * kRadPerTenthDeg);
      break;
    case nomad::kSp:
      axis_[0].speed = std::min(axis_[0].max_speed, u16(c, 0) * kMPerTenthIn);
      axis_[1].speed = std::min(axis_[1].max_speed, u16(c, 1) * kRadPerTenthDeg);
      axis_[2].speed = std::min(axis_[2].max_speed, u16(c, 2) * kRadPerTenthDeg);
      break;
    case nomad::kPr:
      axis_[0].move_to(axis_[0].pos + s16(c, 0) * kMPerTenthIn);
      axis_[1].move_to(axis_[1].pos + s16(c, 1) * kRadPerTenthDeg);
      axis_[2].move_to(axis_[2].pos + s16(c, 2) * kRadPerTenthDeg);
      break;
    case nomad::kPa:
      // Absolute: translation relative to the odometric origin along the
      // current heading is ill-defined; the controller treats it as relative
      // to the current distance counter. Angles are absolute (reported frame).
      axis_[0].move_to(s16(c, 0) * kMPerTenthIn);
      axis_[1].move_to(s16(c, 1) * kRadPerTenthDeg - steer_offset_ + config_.start_heading_rad);
      axis_[2].move_to(s16(c, 2) * kRadPerTenthDeg - turret_offset_ + config_.start_heading_rad);
      break;
    case nomad::kVm:
      axis_[0].set_velocity(s16(c, 0) * kMPerTenthIn);
      axis_[1].set_velocity(s16(c, 1) * kRadPerTenthDeg);
      axis_[2].set_velocity(s16(c, 2) * kRadPerTenthDeg);
      break;
    case nomad::kMv:
      for (int a = 0; a < 3; ++a) {
        const unsigned mode = u16(c, 2 * a);
        const double unit = a == 0 ? kMPerTenthIn : kRadPerTenthDeg;
        const double v = s16(c, 2 * a + 1) * unit;
        if (mode == 1) axis_[a].set_velocity(v);
        else if (mode == 2) axis_[a].move_to(axis_[a].pos + v);
        else if (mode == 3) axis_[a].mode = Mode::Limp;
        else if (mode == 4) axis_[a].accel = std::max(1e-3, std::abs(v));
        else if (mode == 5) axis_[a].speed = std::min(axis_[a].max_speed, std::abs(v));
        else if (mode == 6) axis_[a].move_to(v);
        else if (mode != 0) {
          act.nak = true;  // torque modes are not modelled
          return act;
        }
      }
      break;
    case nomad::kCt:
      mask_ = nomad::SensorMask::from_bytes(c.payload.data());
      break;
    case nomad::kGs:
      break;
    case nomad::kSt:
      for (auto& a : axis_) a.set_velocity(0.0);
      break;
    case nomad::kLp:
      for (auto& a : axis_) a.mode = Mode::Limp;
      break;
    case nomad::kDp:
      odom_x_ = s16(c, 0) * kMPerTenthIn;
      odom_y_ = s16(c, 1) * kMPerTenthIn;
      break;
    case nomad::kDa:
      steer_offset_ = s16(c, 0) * kRadPerTenthDeg - (axis_[1].pos - config_.start_heading_rad);
      turret_offset_ = s16(c, 1) * kRadPerTenthDeg - (axis_[2].pos - config_.start_heading_rad);
      break;
    case nomad::kZr: {
      // Zeroing physically turns steering and turret to their index marks
      // (the start heading here) and answers when done.
      double longest = 0.0;
      for (int a = 1; a < 3; ++a) {
        axis_[a].speed = axis_[a].max_speed;
        axis_[a].move_to(config_.start_heading_rad);
        const double dist = std::abs(axis_[a].pos - config_.start_heading_rad);
        longest = std::max(longest, dist / axis_[a].speed + 2.0 * axis_[a].speed / axis_[a].accel);
      }
      axis_[0].set_velocity(0.0);
      steer_offset_ = turret_offset_ = 0.0;
      act.reply_not_before = t + std::min(120.0, longest);
      break;
    }
    case nomad::kConfTm:
      timeout_s_ = c.payload[0];
      break;
    case nomad::kWs:
      act.wait_axes = true;
      for (int a = 0; a < 3; ++a) act.axes[a] = c.payload[a] != 0;
      act.reply_not_before = t + c.payload[3];
      break;
    default:
      act.nak = true;
  }
  return act;
}

bool RobotModel::axes_still(const bool axes[3]) const {
  for (int a = 0; a < 3; ++a)
    if (axes[a] && std::abs(axis_[a].vel) > 1e-6) return false;
  return true;
}

void RobotModel::set_walls(std::vector<Segment> walls, double radius_m) {
  walls_ = std::move(walls);
  radius_ = radius_m;
}

// Distance from (x, y) to the nearest wall, and the bearing toward it.
double RobotModel::clearance(double x, double y, double& bearing) const {
  double best = 1e9;
  for (const Segment& w : walls_) {
    const double ex = w.bx - w.ax, ey = w.by - w.ay;
    const double len2 = ex * ex + ey * ey;
    const double s = len2 > 0 ? std::clamp(((x - w.ax) * ex + (y - w.ay) * ey) / len2, 0.0, 1.0) : 0.0;
    const double px = w.ax + s * ex - x, py = w.ay + s * ey - y;
    const double dist = std::hypot(px, py);
    if (dist < best) {
      best = dist;
      bearing = std::atan2(py, px);
    }
  }
  return best;
}

nomad::State RobotModel::raw_state() const {
  nomad::State s;
  s.infrared.fill(15);
  s.sonar.fill(255);
  // Sixteen sonars ring the turret, sonar 0 facing the turret's heading, at
  // 22.5 degree steps counter-clockwise; each reads the nearest wall along
  // its axis, from the ring's surface, in inches (6 to 255).
  if (!walls_.empty()) {
    for (int i = 0; i < 16; ++i) {
      const double a = axis_[2].pos + i * std::numbers::pi / 8;
      const double dx = std::cos(a), dy = std::sin(a);
      double best = 1e9;
      for (const Segment& w : walls_) {
        const double ex = w.bx - w.ax, ey = w.by - w.ay;
        const double denom = dx * ey - dy * ex;
        if (std::abs(denom) < 1e-12) continue;
        const double qx = w.ax - x_, qy = w.ay - y_;
        const double t = (qx * ey - qy * ex) / denom, u = (qx * dy - qy * dx) / denom;
        if (t > 0 && u >= 0 && u <= 1) best = std::min(best, t);
      }
      const double inches = (best - radius_) / 0.0254;
      s.sonar[static_cast<std::size_t>(i)] = static_cast<uint8_t>(std::clamp(std::lround(inches), 6L, 255L));
    }
  }
  s.bumpers = bumpers_ | pressed_;
  s.x = nomad::wrap_position(std::llround(odom_x_ / kMPerTenthIn));
  s.y = nomad::wrap_position(std::llround(odom_y_ / kMPerTenthIn));
  s.steer = nomad::wrap_angle(std::llround((axis_[1].pos - config_.start_heading_rad + steer_offset_) / kRadPerTenthDeg));
  s.turret =
      nomad::wrap_angle(std::llround((axis_[2].pos - config_.start_heading_rad + turret_offset_) / kRadPerTenthDeg));
  s.v_trans = static_cast<int>(std::lround(axis_[0].vel / kMPerTenthIn));
  s.v_steer = static_cast<int>(std::lround(axis_[1].vel / kRadPerTenthDeg));
  s.v_turret = static_cast<int>(std::lround(axis_[2].vel / kRadPerTenthDeg));
  s.motor_status = static_cast<uint8_t>((std::abs(axis_[0].vel) > 1e-6) | (std::abs(axis_[1].vel) > 1e-6) << 1 |
                                        (std::abs(axis_[2].vel) > 1e-6) << 2);
  s.clock_ms = static_cast<uint32_t>(t_ * 1000.0);
  s.cpu_voltage_raw = 240;
  s.motor_voltage_raw = 227;
  return s;
}

nomad::Packet RobotModel::reply(uint8_t op) const { return nomad::state_packet(op, raw_state(), mask_); }

Truth RobotModel::truth() const {
  Truth tr;
  tr.t = t_;
  tr.x_m = x_;
  tr.y_m = y_;
  tr.steer_rad = axis_[1].pos;
  tr.turret_rad = axis_[2].pos;
  tr.v_trans_mps = axis_[0].vel;
  tr.v_steer_radps = axis_[1].vel;
  tr.v_turret_radps = axis_[2].vel;
  tr.odom_x_m = odom_x_;
  tr.odom_y_m = odom_y_;
  tr.timed_out = timed_out_;
  tr.bumpers = bumpers_ | pressed_;
  tr.cmd_trans_mps = axis_[0].mode == Mode::Velocity ? axis_[0].target_vel : 0.0;
  return tr;
}

}  // namespace sim
