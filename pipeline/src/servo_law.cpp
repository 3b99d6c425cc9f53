// The synchro-drive visual servo law: see pipeline/servo_law.hpp and SERVO.md.
#include "pipeline/servo_law.hpp"

#include <Eigen/Dense>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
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
  // Robust weights per point (iteratively reweighted least squares): a
  // marker whose error the planar motion cannot explain (a wrong lock, a
  // point that slid along an edge while teaching) must not steer the robot.
  constexpr std::size_t kMax = 256;
  std::array<double, kMax> robust, residual, sorted;
  robust.fill(1.0);
  auto usable = [](const ServoPoint& p) {
    return p.depth_m > 0.0 && p.weight > 0.0 && std::isfinite(p.x + p.y + p.x_goal + p.y_goal);
  };
  auto point_rows = [](const ServoPoint& p, Eigen::Vector3d& rx, Eigen::Vector3d& ry) {
    Eigen::Vector3d gx, gy;
    rows(p.x, p.y, p.depth_m, rx, ry);
    rows(p.x_goal, p.y_goal, p.depth_m, gx, gy);
    rx = 0.5 * (rx + gx);
    ry = 0.5 * (ry + gy);
  };
  Eigen::Matrix3d A;
  Eigen::Vector3d b, d;
  Eigen::Matrix3d An;
  Eigen::Vector3d delta = Eigen::Vector3d::Zero();
  const int iterations = std::max(1, c.robust_iterations);
  for (int it = 0; it < iterations; ++it) {
    A.setZero();
    b.setZero();
    std::size_t i = 0;
    for (const ServoPoint& p : points) {
      const double r = i < kMax ? robust[i] : 1.0;
      ++i;
      if (!usable(p)) continue;
      Eigen::Vector3d rx, ry;
      point_rows(p, rx, ry);
      const double w = p.weight * r;
      A += w * (rx * rx.transpose() + ry * ry.transpose());
      b += w * (rx * (p.x - p.x_goal) + ry * (p.y - p.y_goal));
    }
    if (A.trace() <= 0.0) break;
    d = A.diagonal().cwiseMax(1e-300).cwiseSqrt().cwiseInverse();
    An = d.asDiagonal() * A * d.asDiagonal();
    // The displacement that explains the error to first order: e = L delta,
    // with the base's sideways displacement damped (side_damping, in the
    // column-normalised system whose diagonal is 1). Markers at one depth,
    // or at the map's default depth for those it never saw move, tell a
    // sideways step from a turn only through their depth spread: undamped,
    // a turn on the spot came out as a metre-scale sideways drive that
    // turned the markers out of view. The damping changes the path, never
    // where the law comes to rest (delta = 0 exactly where b = 0).
    // It grows with the set's ill-conditioning (the fourth power of its
    // condition over max_condition), so well-spread sets are left alone.
    const Eigen::Vector3d g(d(0), 0.0, -c.mount_forward_m * d(2));  // s = t_x - d r in normalised units
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> spread(An, Eigen::EigenvaluesOnly);
    const double lo = spread.eigenvalues()(0), hi = spread.eigenvalues()(2);
    const double ill = lo > hi * 1e-16 ? hi / lo / (c.max_condition * c.max_condition) : 1e16;
    const double mu = c.side_damping * std::min(1e6, ill * ill);
    const Eigen::Matrix3d Ad = An + (mu / g.squaredNorm()) * (g * g.transpose());
    delta = d.asDiagonal() * Ad.ldlt().solve(d.asDiagonal() * b);
    if (it + 1 == iterations || !delta.allFinite()) break;
    std::size_t n = 0;
    i = 0;
    for (const ServoPoint& p : points) {
      if (i >= kMax) break;
      residual[i] = 0.0;
      if (usable(p)) {
        Eigen::Vector3d rx, ry;
        point_rows(p, rx, ry);
        residual[i] = c.focal_px * std::hypot(p.x - p.x_goal - rx.dot(delta), p.y - p.y_goal - ry.dot(delta));
        sorted[n++] = residual[i];
      }
      ++i;
    }
    if (n < 4) {
      // Too few for a median scale. With three, each against the fit to the
      // other two: the pair that agrees with itself best judges the third,
      // which is down-weighted when that fit leaves it far off. Judged once.
      if (n != 3 || it != 0) break;
      std::array<std::size_t, 3> at{};
      std::size_t k = 0;
      for (std::size_t j = 0; j < i && k < 3; ++j)
        if (usable(points[j])) at[k++] = j;
      double best_in = std::numeric_limits<double>::infinity(), best_out = 0.0;
      std::size_t best = kMax;
      for (std::size_t e = 0; e < 3; ++e) {
        Eigen::Matrix3d Ae = Eigen::Matrix3d::Zero();
        Eigen::Vector3d be = Eigen::Vector3d::Zero();
        for (std::size_t q = 0; q < 3; ++q) {
          if (q == e) continue;
          const ServoPoint& p = points[at[q]];
          Eigen::Vector3d rx, ry;
          point_rows(p, rx, ry);
          Ae += p.weight * (rx * rx.transpose() + ry * ry.transpose());
          be += p.weight * (rx * (p.x - p.x_goal) + ry * (p.y - p.y_goal));
        }
        const Eigen::Vector3d de = Ae.diagonal().cwiseMax(1e-300).cwiseSqrt().cwiseInverse();
        const Eigen::Matrix3d Ane = de.asDiagonal() * Ae * de.asDiagonal();
        Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(Ane, Eigen::EigenvaluesOnly);
        const double pair_lo = eig.eigenvalues()(0), pair_hi = eig.eigenvalues()(2);
        // A pair that barely fixes the motion cannot judge anything.
        if (!(pair_lo > 0.0) || std::sqrt(pair_hi / pair_lo) > c.max_condition) continue;
        const Eigen::Vector3d fit = de.asDiagonal() * Ane.ldlt().solve(de.asDiagonal() * be);
        if (!fit.allFinite()) continue;
        double in2 = 0.0, out = 0.0;
        for (std::size_t q = 0; q < 3; ++q) {
          const ServoPoint& p = points[at[q]];
          Eigen::Vector3d rx, ry;
          point_rows(p, rx, ry);
          const double r = c.focal_px * std::hypot(p.x - p.x_goal - rx.dot(fit), p.y - p.y_goal - ry.dot(fit));
          if (q == e) out = r;
          else in2 += 0.5 * r * r;
        }
        if (std::sqrt(in2) < best_in) best_in = std::sqrt(in2), best_out = out, best = at[e];
      }
      const double scale = c.robust_k * std::max(c.robust_floor_px, best_in);
      if (best == kMax || best_out <= scale) break;
      robust[best] = 1.0 / (1.0 + (best_out / scale) * (best_out / scale));
      continue;
    }
    std::nth_element(sorted.begin(), sorted.begin() + n / 2, sorted.begin() + n);
    const double scale = std::max(c.robust_floor_px, 1.4826 * sorted[n / 2]) * c.robust_k;
    for (std::size_t j = 0; j < i; ++j) robust[j] = 1.0 / (1.0 + (residual[j] / scale) * (residual[j] / scale));
  }
  double wsum = 0.0, esum = 0.0, emax = 0.0;
  std::size_t i = 0;
  for (const ServoPoint& p : points) {
    const double r = i < kMax ? robust[i] : 1.0;
    ++i;
    if (!usable(p)) continue;
    const double ex = p.x - p.x_goal, ey = p.y - p.y_goal;
    const double e2 = ex * ex + ey * ey;
    wsum += p.weight * r;
    esum += p.weight * r * e2;
    emax = std::max(emax, std::sqrt(e2));
    if (r < 0.25) ++s.outliers;
  }
  if (wsum <= 0.0 || A.trace() <= 0.0) {
    s.failure = "no usable points";
    return s;
  }
  s.rms_px = c.focal_px * std::sqrt(esum / wsum);
  // The part of the error a planar motion explains: what servoing can
  // still remove. The rest is the markers' disagreement with each other.
  // Judged on the undamped displacement: the damping shortens the step, not
  // the error, and on a set at one depth the damped step met the goal's
  // tolerance 5 cm from the goal.
  {
    const Eigen::Vector3d undamped = d.asDiagonal() * An.ldlt().solve(d.asDiagonal() * b);
    const Eigen::Vector3d& explained = undamped.allFinite() ? undamped : delta;
    double m2 = 0.0;
    std::size_t j = 0;
    for (const ServoPoint& p : points) {
      const double r = j < kMax ? robust[j] : 1.0;
      ++j;
      if (!usable(p)) continue;
      Eigen::Vector3d rx, ry;
      point_rows(p, rx, ry);
      const double mx = rx.dot(explained), my = ry.dot(explained);
      m2 += p.weight * r * (mx * mx + my * my);
    }
    s.motion_px = explained.allFinite() ? c.focal_px * std::sqrt(m2 / wsum) : s.rms_px;
  }
  s.max_px = c.focal_px * emax;
  // Conditioning of the column-normalised system: the units of the three
  // columns (1/m, 1/m, 1) must not decide it.
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(An, Eigen::EigenvaluesOnly);
  const double lo = eig.eigenvalues()(0), hi = eig.eigenvalues()(2);
  s.condition = lo > hi * 1e-16 ? std::sqrt(hi / lo) : std::numeric_limits<double>::infinity();
  s.ill_conditioned = !(s.condition <= c.max_condition);
  if (!std::isfinite(s.condition)) {
    s.failure = "the points do not constrain the planar motion";
    return s;
  }
  const Eigen::Vector3d u = -c.gain * delta;
  if (!u.allFinite()) {
    s.failure = "singular interaction matrix";
    return s;
  }
  s.camera = {u(0), u(1), u(2)};
  s.ok = true;
  return s;
}

ServoSolution solve_turn(std::span<const ServoPoint> points, const ServoLawConfig& c) {
  ServoSolution s;
  s.points = static_cast<int>(points.size());
  // Each point's image motion per radian of turret turn (the camera swings
  // on the mount's arm as it turns: t_x = -d r, yaw = -r), on the mean of
  // its current and target rows. The depth enters only through the arm.
  constexpr std::size_t kMax = 256;
  std::array<double, kMax> robust, residual, sorted;
  robust.fill(1.0);
  auto usable = [](const ServoPoint& p) {
    return p.depth_m > 0.0 && p.weight > 0.0 && std::isfinite(p.x + p.y + p.x_goal + p.y_goal);
  };
  const Eigen::Vector3d arm(-c.mount_forward_m, 0.0, -1.0);
  auto per_radian = [&](const ServoPoint& p, double& gx, double& gy) {
    Eigen::Vector3d rx, ry, qx, qy;
    rows(p.x, p.y, p.depth_m, rx, ry);
    rows(p.x_goal, p.y_goal, p.depth_m, qx, qy);
    gx = 0.5 * (rx + qx).dot(arm);
    gy = 0.5 * (ry + qy).dot(arm);
  };
  double turn = 0.0, gg = 0.0;
  const int iterations = std::max(1, c.robust_iterations);
  for (int it = 0; it < iterations; ++it) {
    double ge = 0.0;
    gg = 0.0;
    std::size_t i = 0;
    for (const ServoPoint& p : points) {
      const double r = i < kMax ? robust[i] : 1.0;
      ++i;
      if (!usable(p)) continue;
      double gx, gy;
      per_radian(p, gx, gy);
      ge += p.weight * r * (gx * (p.x - p.x_goal) + gy * (p.y - p.y_goal));
      gg += p.weight * r * (gx * gx + gy * gy);
    }
    if (!(gg > 0.0)) break;
    turn = ge / gg;
    if (it + 1 == iterations) break;
    std::size_t n = 0;
    i = 0;
    for (const ServoPoint& p : points) {
      if (i >= kMax) break;
      residual[i] = 0.0;
      if (usable(p)) {
        double gx, gy;
        per_radian(p, gx, gy);
        residual[i] = c.focal_px * std::hypot(p.x - p.x_goal - gx * turn, p.y - p.y_goal - gy * turn);
        sorted[n++] = residual[i];
      }
      ++i;
    }
    if (n < 3) break;  // one angle from two points: nothing to judge them by
    std::nth_element(sorted.begin(), sorted.begin() + n / 2, sorted.begin() + n);
    const double scale = std::max(c.robust_floor_px, 1.4826 * sorted[n / 2]) * c.robust_k;
    for (std::size_t j = 0; j < i; ++j) robust[j] = 1.0 / (1.0 + (residual[j] / scale) * (residual[j] / scale));
  }
  double wsum = 0.0, esum = 0.0, msum = 0.0, emax = 0.0;
  std::size_t i = 0;
  for (const ServoPoint& p : points) {
    const double r = i < kMax ? robust[i] : 1.0;
    ++i;
    if (!usable(p)) continue;
    double gx, gy;
    per_radian(p, gx, gy);
    const double ex = p.x - p.x_goal, ey = p.y - p.y_goal;
    wsum += p.weight * r;
    esum += p.weight * r * (ex * ex + ey * ey);
    msum += p.weight * r * (gx * gx + gy * gy) * turn * turn;
    emax = std::max(emax, std::hypot(ex, ey));
    if (r < 0.25) ++s.outliers;
  }
  if (wsum <= 0.0 || !(gg > 0.0) || !std::isfinite(turn)) {
    s.failure = "no usable points";
    return s;
  }
  s.rms_px = c.focal_px * std::sqrt(esum / wsum);
  s.motion_px = c.focal_px * std::sqrt(msum / wsum);
  s.max_px = c.focal_px * emax;
  s.condition = 1.0;  // one unknown
  // The displacement that explains the error is (-d r, 0, -r); the camera
  // velocity removes it at the gain's rate, the base still.
  s.camera = {c.gain * c.mount_forward_m * turn, 0.0, c.gain * turn};
  s.ok = true;
  return s;
}

CameraVelocity camera_velocity(double v, double omega, const DriveAngles& at, double d) {
  const double rel = at.steer_rad - at.turret_rad;
  return {-v * std::sin(rel) - d * omega, v * std::cos(rel), -omega};
}

VelocityCommand to_nomad(const CameraVelocity& u, const DriveAngles& at, double speed_bound, double turret_bound,
                         const ServoLawConfig& c, int* direction, double misalign) {
  VelocityCommand cmd;
  double omega = -u.omega_y;
  const double side = u.v_x + c.mount_forward_m * omega;
  double v = std::hypot(u.v_z, side);
  double delta = wrap(at.turret_rad + std::atan2(-side, u.v_z) - at.steer_rad);
  // Forward when the wheels are within 90 degrees of the wanted direction,
  // else backward; near 90 degrees the last choice stands.
  const double margin = direction != nullptr && *direction != 0 ? c.flip_hysteresis_rad : 0.0;
  const bool backward = direction != nullptr && *direction < 0 ? std::abs(delta) > std::numbers::pi / 2 - margin
                                                               : std::abs(delta) > std::numbers::pi / 2 + margin;
  if (backward) {
    delta = wrap(delta + std::numbers::pi);
    v = -v;
  }
  if (direction != nullptr && std::abs(v) >= c.min_steer_speed_mps) *direction = backward ? -1 : 1;
  const double v_max = std::max(0.0, std::min(speed_bound, c.limits.max_trans_mps));
  const double w_max = std::max(0.0, std::min(turret_bound, c.limits.max_turret_radps));
  double scale = 1.0;
  if (std::abs(v) > v_max) scale = std::min(scale, v_max / std::abs(v));
  if (std::abs(omega) > w_max) scale = std::min(scale, w_max / std::abs(omega));
  v *= scale;
  omega *= scale;
  const double cm = std::cos(misalign > 0 ? misalign : c.max_misalign_rad);
  const double align = std::max(0.0, (std::cos(delta) - cm) / (1.0 - cm));
  cmd.trans_mps = v * align;
  cmd.turret_radps = omega;
  // The wheels turn as fast as the wanted motion is large: a slow, noisy
  // wish near the goal must not swing them from side to side.
  const double urgency = std::min(1.0, std::abs(v) / std::max(1e-6, c.steer_speed_ref_mps));
  cmd.steer_radps = std::abs(v) < c.min_steer_speed_mps
                        ? 0.0
                        : urgency * std::clamp(c.steer_gain * delta, -c.limits.max_steer_radps, c.limits.max_steer_radps);
  cmd.hold = false;
  return cmd;
}

void ServoLaw::cruise(CameraVelocity& u, std::span<const ServoPoint> points, double speed_bound, bool brake) const {
  const ServoLawConfig& c = config_;
  if (!(c.gain > 0.0)) return;
  double nearest = std::numeric_limits<double>::infinity();
  for (const ServoPoint& p : points)
    if (p.depth_m > 0.0 && p.weight > 0.0) nearest = std::min(nearest, p.depth_m);
  const double v_cap = std::min({speed_bound, c.limits.max_trans_mps, c.cruise_depth_rate * nearest});
  const double w_cap = std::min(c.cruise_turret_radps, c.limits.max_turret_radps);
  if (!(v_cap > 0.0) || !(w_cap > 0.0)) return;
  // What is left to the target: the base's translation and the turn.
  const double omega = -u.omega_y;
  const double metres = std::hypot(u.v_z, u.v_x + c.mount_forward_m * omega) / c.gain;
  const double radians = std::abs(omega) / c.gain;
  // Get there as soon as the taught speed, the turret's cruise rate and the
  // shortest approach time allow, all axes together so the path is kept;
  // to stop there (a turn), no faster than the turret can stop from
  // (w = sqrt(2 alpha theta): theta / w = sqrt(theta / 2 alpha)).
  double turn_s = radians / w_cap, drive_s = metres / v_cap, least_s = c.cruise_min_s;
  if (brake) {
    // Never harder than the driver lets the turret stop (navd.yaml may lower it).
    const double alpha = std::min(c.brake_turret_radps2, c.limits.max_turret_accel / 3.0);
    if (alpha > 0.0) turn_s = std::max(turn_s, std::sqrt(radians / (2.0 * alpha)));
    least_s = c.brake_min_s;
  }
  const double seconds = std::max({drive_s, turn_s, least_s});
  const double k = 1.0 / (c.gain * seconds);
  if (k <= 1.0) return;
  if (turn_s > drive_s) {
    // A turn (on the spot, mostly): only the turn is sped up. The base's
    // translation stays what the law asked, never amplified: at the demo's
    // first corner the amplified remainder drove the base 0.6 m off.
    const double side = u.v_x + c.mount_forward_m * omega;
    u.omega_y *= k;
    u.v_x = side + c.mount_forward_m * u.omega_y;
    return;
  }
  u.v_x *= k;
  u.v_z *= k;
  u.omega_y *= k;
}

void ServoLaw::creep(CameraVelocity& u) const {
  const ServoLawConfig& c = config_;
  const double omega = std::abs(u.omega_y);
  const double v = std::hypot(u.v_z, u.v_x - c.mount_forward_m * u.omega_y);
  // Scaled up together until one axis reaches its floor: the one that
  // needs the least, so neither is driven past what the error asks.
  double k = std::numeric_limits<double>::infinity();
  if (v > 0.0 && c.final_min_trans_mps > 0.0) k = std::min(k, c.final_min_trans_mps / v);
  if (omega > 0.0 && c.final_min_turret_radps > 0.0) k = std::min(k, c.final_min_turret_radps / omega);
  if (!std::isfinite(k) || k <= 1.0) return;
  u.v_x *= k;
  u.v_z *= k;
  u.omega_y *= k;
}

std::uint64_t ServoLaw::set_signature(std::span<const ServoPoint> points) {
  // The sum of the ids' splitmix64 mixes: the same whatever order the
  // points come in, and a swapped marker changes it but for a 2^-64 chance.
  std::uint64_t sum = points.size();
  for (const ServoPoint& p : points) {
    std::uint64_t z = p.id + 0x9e3779b97f4a7c15ull;
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    sum += z ^ (z >> 31);
  }
  return sum;
}

double ServoLaw::median_of_recent() const {
  const std::size_t n = std::min(spot_recent_n_, spot_recent_.size());
  std::array<double, kSpotFrames> v{};
  std::copy_n(spot_recent_.begin(), n, v.begin());
  std::sort(v.begin(), v.begin() + n);
  return n % 2 == 1 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

ServoOutput ServoLaw::step(std::span<const ServoPoint> points, const DriveAngles& at, bool final_target,
                           double speed_bound, double tolerance_px, TaughtMotion motion, double spot_off_m) {
  ServoOutput out;
  // A handoff point of a turn on the spot: known before a goal that turns
  // only is solved as a turn (it is still the goal).
  const bool brisk = final_target && motion == TaughtMotion::turn;
  ServoLawConfig solve = config_;
  // Without one triangulated depth the set's translation rests on the map's
  // default depth, and an ill-conditioned one reads a turn as a sideways
  // step: building_loop's loop, after the turn on the spot at its north-west
  // corner (key scenes 225-240, no depths), servoed a 9 cm via-point on four
  // such markers (condition 60), and cruise scaled the reading to 0.4 m/s
  // sideways, 1.2 m off the trail in 3 s (seed 1, west-hall and home).
  const bool no_depth = std::none_of(points.begin(), points.end(), [](const ServoPoint& p) { return p.depth_known; });
  const bool at_spot = motion == TaughtMotion::turn_at_goal || motion == TaughtMotion::mark_at_goal;
  if (!at_spot && !no_depth) solve.side_damping = 0.0;
  // The goal of a turn on the spot: the whole law while its error does not
  // grow and the base does not move away from the spot; then the turn alone.
  bool solved = false;
  if (at_spot && !spot_turn_only_) {
    out.solution = solve_camera_velocity(points, solve);
    solved = true;
    // A goal marked where the robot stopped, every depth known, its set
    // conditioned within mark_max_condition and of mark_min_points points:
    // the whole law, neither
    // damped nor guarded, since its translation is read right. Guarded, the
    // rise fired on the trackers' noise as the base crept in (corridor's
    // lab-door, seeds 1, 2, 6: 1.9-2.8 cm short). Other sets keep both (the
    // damping needs the guard: damped alone, seed 19's set cut to three
    // markers drove the base 11 cm aside). Without them l_corner's far-end
    // (an end wall) wandered 25 s, 0.57 degrees off at the end (0.43 with
    // them), and lab-door seed 9's set, cut to three of five markers 1.2 cm
    // short, drove the base 9 cm aside (1.22 cm with them).
    const bool trusted = motion == TaughtMotion::mark_at_goal && out.solution.ok &&
                         out.solution.condition <= config_.mark_max_condition &&
                         out.solution.points >= config_.mark_min_points;
    if (trusted) {
      solve.side_damping = 0.0;
      out.solution = solve_camera_velocity(points, solve);
    }
    // A marker joining, leaving or swapped for another changes the error
    // without any motion (l_corner's corner: 13.8 to 16.9 px as a sixth
    // came in): the least error is counted again from there.
    const std::uint64_t set = set_signature(points);
    if (set != spot_set_) spot_least_px_ = -1.0, spot_recent_n_ = 0, spot_set_ = set;
    if (out.solution.ok) {
      // The error's median over the last frames against the least such
      // median: against the least single frame, the frame-to-frame noise of
      // a good convergence latched it (corridor's kitchen and lab-door,
      // turned to only at 0.70 and 1.06 cm).
      spot_recent_[spot_recent_n_ % spot_recent_.size()] = out.solution.motion_px;
      ++spot_recent_n_;
      const double e = median_of_recent();
      spot_least_px_ = spot_least_px_ < 0 ? e : std::min(spot_least_px_, e);
      spot_turn_only_ =
          !trusted && e > std::max(spot_least_px_ * config_.spot_rise_ratio, spot_least_px_ + config_.spot_rise_px);
    }
    if (spot_off_m >= 0) {
      spot_least_m_ = spot_least_m_ < 0 ? spot_off_m : std::min(spot_least_m_, spot_off_m);
      spot_turn_only_ = spot_turn_only_ || spot_off_m > spot_least_m_ + config_.spot_margin_m;
    }
    if (spot_turn_only_) settled_ = 0, solved = false;
  }
  if (at_spot && spot_turn_only_) {
    motion = TaughtMotion::turn;
    out.turned_only = true;
  }
  if (!solved)
    out.solution = motion == TaughtMotion::turn ? solve_turn(points, config_) : solve_camera_velocity(points, solve);
  if (!out.solution.ok) {
    settled_ = 0;
    return out;  // hold
  }
  // Tolerances on the error a planar motion can still remove.
  const double rms = out.solution.motion_px;
  if (!final_target) {
    out.passed = rms <= config_.via_tolerance_px;
  } else if (rms <= (tolerance_px > 0 ? tolerance_px : config_.fine_tolerance_px)) {
    out.reached = ++settled_ >= config_.settle_frames;
  } else {
    settled_ = 0;
  }
  if (out.reached) return out;  // hold
  double turret_bound = config_.limits.max_turret_radps;
  double misalign = config_.max_misalign_rad;
  const bool final_phase = final_target && rms < config_.final_phase_px;
  if (final_phase) {
    misalign = config_.final_misalign_rad;
    if (!brisk) {
      speed_bound = std::min(speed_bound, config_.final_max_trans_mps);
      turret_bound = config_.final_max_turret_radps;
    }
  }
  CameraVelocity u = out.solution.camera;
  if ((!final_target || brisk) && rms < config_.cruise_max_px) cruise(u, points, speed_bound, brisk);
  if (final_phase) creep(u);
  out.command = to_nomad(u, at, speed_bound, turret_bound, config_, &direction_, misalign);
  return out;
}

}  // namespace pipeline
