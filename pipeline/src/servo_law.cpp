// The synchro-drive visual servo law: see pipeline/servo_law.hpp and SERVO.md.
#include "pipeline/servo_law.hpp"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <numbers>

namespace pipeline {

namespace {

double wrap(double a) { return std::remainder(a, 2.0 * std::numbers::pi); }

// The x and y rows of the 3-DOF interaction matrix at (x, y) and depth z.
void rows(double x, double y, double z, Eigen::Vector3d& rx, Eigen::Vector3d& ry) {
  rx << -1.0 / z, x / z, -(1.0 + x * x);
  ry << 0.0, y / z, -x * y;
}

}  // namespace

double servo_weight(double depth_m, double depth_var, double residual_px, double depth_px) {
  const double rel = depth_m > 0 && depth_var > 0 ? std::sqrt(depth_var) / depth_m : 0.0;
  const double track = 0.2 + std::max(0.0, residual_px);
  return 1.0 / (track * track + (depth_px * rel) * (depth_px * rel));
}

ServoSolution solve_camera_velocity(std::span<const ServoPoint> points, const ServoLawConfig& c) {
  ServoSolution s;
  s.points = static_cast<int>(points.size());
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  double wsum = 0.0, esum = 0.0, emax = 0.0;
  for (const ServoPoint& p : points) {
    if (!(p.depth_m > 0.0) || !(p.weight > 0.0) || !std::isfinite(p.x + p.y + p.x_goal + p.y_goal)) continue;
    Eigen::Vector3d rx, ry, gx, gy;
    rows(p.x, p.y, p.depth_m, rx, ry);
    rows(p.x_goal, p.y_goal, p.depth_m, gx, gy);
    rx = 0.5 * (rx + gx);
    ry = 0.5 * (ry + gy);
    const double ex = p.x - p.x_goal, ey = p.y - p.y_goal;
    A += p.weight * (rx * rx.transpose() + ry * ry.transpose());
    b += p.weight * (rx * ex + ry * ey);
    const double e2 = ex * ex + ey * ey;
    wsum += p.weight;
    esum += p.weight * e2;
    emax = std::max(emax, std::sqrt(e2));
  }
  if (wsum <= 0.0) {
    s.failure = "no usable points";
    return s;
  }
  s.rms_px = c.focal_px * std::sqrt(esum / wsum);
  s.max_px = c.focal_px * emax;
  // Conditioning of the column-normalised system: the units of the three
  // columns (1/m, 1/m, 1) must not decide it.
  const Eigen::Vector3d d = A.diagonal().cwiseMax(1e-300).cwiseSqrt().cwiseInverse();
  const Eigen::Matrix3d An = d.asDiagonal() * A * d.asDiagonal();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(An, Eigen::EigenvaluesOnly);
  const double lo = eig.eigenvalues()(0), hi = eig.eigenvalues()(2);
  s.condition = lo > hi * 1e-16 ? std::sqrt(hi / lo) : std::numeric_limits<double>::infinity();
  s.ill_conditioned = !(s.condition <= c.max_condition);
  if (!std::isfinite(s.condition)) {
    s.failure = "the points do not constrain the planar motion";
    return s;
  }
  const Eigen::Vector3d u = -c.gain * (d.asDiagonal() * An.ldlt().solve(d.asDiagonal() * b));
  if (!u.allFinite()) {
    s.failure = "singular interaction matrix";
    return s;
  }
  s.camera = {u(0), u(1), u(2)};
  s.ok = true;
  return s;
}

CameraVelocity camera_velocity(double v, double omega, const DriveAngles& at, double d) {
  const double rel = at.steer_rad - at.turret_rad;
  return {-v * std::sin(rel) - d * omega, v * std::cos(rel), -omega};
}

VelocityCommand to_nomad(const CameraVelocity& u, const DriveAngles& at, double speed_bound, double turret_bound,
                         const ServoLawConfig& c) {
  VelocityCommand cmd;
  double omega = -u.omega_y;
  const double side = u.v_x + c.mount_forward_m * omega;
  double v = std::hypot(u.v_z, side);
  double delta = wrap(at.turret_rad + std::atan2(-side, u.v_z) - at.steer_rad);
  if (std::abs(delta) > std::numbers::pi / 2) {
    delta = wrap(delta + std::numbers::pi);
    v = -v;
  }
  const double v_max = std::max(0.0, std::min(speed_bound, c.limits.max_trans_mps));
  const double w_max = std::max(0.0, std::min(turret_bound, c.limits.max_turret_radps));
  double scale = 1.0;
  if (std::abs(v) > v_max) scale = std::min(scale, v_max / std::abs(v));
  if (std::abs(omega) > w_max) scale = std::min(scale, w_max / std::abs(omega));
  v *= scale;
  omega *= scale;
  const double cm = std::cos(c.max_misalign_rad);
  const double align = std::max(0.0, (std::cos(delta) - cm) / (1.0 - cm));
  cmd.trans_mps = v * align;
  cmd.turret_radps = omega;
  cmd.steer_radps = std::abs(v) < c.min_steer_speed_mps
                        ? 0.0
                        : std::clamp(c.steer_gain * delta, -c.limits.max_steer_radps, c.limits.max_steer_radps);
  cmd.hold = false;
  return cmd;
}

ServoOutput ServoLaw::step(std::span<const ServoPoint> points, const DriveAngles& at, bool final_target,
                           double speed_bound) {
  ServoOutput out;
  out.solution = solve_camera_velocity(points, config_);
  if (!out.solution.ok) {
    settled_ = 0;
    return out;  // hold
  }
  const double rms = out.solution.rms_px;
  if (!final_target) {
    out.passed = rms <= config_.via_tolerance_px;
  } else if (rms <= config_.fine_tolerance_px) {
    out.reached = ++settled_ >= config_.settle_frames;
  } else {
    settled_ = 0;
  }
  if (out.reached) return out;  // hold
  double turret_bound = config_.limits.max_turret_radps;
  if (final_target && rms < config_.final_phase_px) {
    speed_bound = std::min(speed_bound, config_.final_max_trans_mps);
    turret_bound = config_.final_max_turret_radps;
  }
  out.command = to_nomad(out.solution.camera, at, speed_bound, turret_bound, config_);
  return out;
}

}  // namespace pipeline
