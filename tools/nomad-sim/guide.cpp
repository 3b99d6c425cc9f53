// Guide: see guide.hpp.
#include "guide.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace sim {
namespace {

double wrap(double a) { return std::atan2(std::sin(a), std::cos(a)); }

// Moved less than this between two updates, per second: standing still.
constexpr double kStillMps = 0.002;

}  // namespace

Guide::Guide(const Route& route, const fio::DriverConfig& limits, GuideConfig config)
    : route_(route), limits_(limits), config_(config) {}

cv::Point2d Guide::from(std::size_t k) const {
  return k == 0 ? cv::Point2d(route_.start_x, route_.start_y) : route_.waypoints[k - 1].at;
}

double Guide::heading(std::size_t k) const {
  const cv::Point2d d = route_.waypoints[k].at - from(k);
  return std::atan2(d.y, d.x);
}

double Guide::turret_target(std::size_t k) const {
  const auto& t = route_.waypoints[k].turret_rad;
  return t ? *t : heading(k);
}

bool Guide::stops_at(std::size_t k) const {
  if (k + 1 >= route_.waypoints.size() || !route_.waypoints[k].mark.empty()) return true;
  return std::abs(wrap(heading(k + 1) - heading(k))) > config_.sharp_turn_rad;
}

GuideCommand Guide::update(double x, double y, double steer, double turret, double t) {
  GuideCommand cmd;
  bool still = false;
  if (last_t_ >= 0.0 && t > last_t_) still = std::hypot(x - last_x_, y - last_y_) / (t - last_t_) < kStillMps;
  last_x_ = x, last_y_ = y, last_t_ = t;
  const double max_steer = limits_.max_steer_radps, max_turret = limits_.max_turret_radps;
  auto toward = [](double err, double gain, double limit) { return std::clamp(gain * err, -limit, limit); };

  switch (phase_) {
    case Phase::Done:
      cmd.done = true;
      return cmd;

    case Phase::Turn: {
      // Standing: wheels and turret to the next segment's headings.
      const double steer_err = wrap(heading(next_) - steer);
      const double turret_err = wrap(turret_target(next_) - turret);
      if (std::abs(steer_err) < config_.aligned_rad && std::abs(turret_err) < config_.aligned_rad) {
        phase_ = Phase::Drive;
        return update_drive(x, y, steer, turret);
      }
      cmd.steer_radps = toward(steer_err, config_.steer_gain, max_steer);
      cmd.turret_radps = toward(turret_err, config_.turret_gain, max_turret);
      return cmd;
    }

    case Phase::Drive:
      return update_drive(x, y, steer, turret);

    case Phase::Settle: {
      if (!still) return cmd;
      const RouteWaypoint& w = route_.waypoints[next_];
      if (!w.mark.empty() && !mark_pressed_) {
        mark_pressed_ = true;
        mark_t_ = t;
        cmd.mark = w.mark;
        return cmd;
      }
      if (mark_pressed_ && t - mark_t_ < config_.mark_dwell_s) return cmd;
      mark_pressed_ = false;
      if (next_ + 1 >= route_.waypoints.size()) {
        phase_ = Phase::Done;
        cmd.done = true;
        return cmd;
      }
      ++next_;
      phase_ = Phase::Turn;
      return cmd;
    }
  }
  return cmd;
}

GuideCommand Guide::update_drive(double x, double y, double steer, double turret) {
  GuideCommand cmd;
  const cv::Point2d a = from(next_), b = route_.waypoints[next_].at;
  const double len = cv::norm(b - a);
  const cv::Point2d u = (b - a) / len;
  const cv::Point2d p(x - a.x, y - a.y);
  const double along = p.dot(u);
  const double across = u.x * p.y - u.y * p.x;  // positive: left of the line
  const double remaining = len - along;
  const bool stop = stops_at(next_);
  if (stop && remaining <= config_.arrive_m) {
    phase_ = Phase::Settle;
    return cmd;
  }
  if (!stop && remaining <= 0.0) {
    ++next_;  // a gentle bend: on along the next segment without stopping
    return update_drive(x, y, steer, turret);
  }
  // Back onto the line over the look-ahead distance.
  const double want = heading(next_) - std::atan2(across, config_.lookahead_m);
  const double steer_err = wrap(want - steer);
  double v = std::min(route_.speed_mps, limits_.max_trans_mps);
  if (stop) {
    v = std::min(v, std::max(config_.min_speed_mps, std::sqrt(2.0 * config_.decel_mps2 * remaining)));
  } else if (remaining < 0.5) {
    const double bend = std::abs(wrap(heading(next_ + 1) - heading(next_)));
    v *= 1.0 - 0.5 * bend / config_.sharp_turn_rad;
  }
  // Wheels pointing elsewhere push the robot off the line: slow, and not
  // at all beyond 60 degrees.
  v *= std::abs(steer_err) < std::numbers::pi / 3 ? std::cos(steer_err) : 0.0;
  cmd.trans_mps = v;
  cmd.steer_radps = std::clamp(config_.steer_gain * steer_err, -limits_.max_steer_radps, limits_.max_steer_radps);
  cmd.turret_radps = std::clamp(config_.turret_gain * wrap(turret_target(next_) - turret), -limits_.max_turret_radps,
                                limits_.max_turret_radps);
  return cmd;
}

}  // namespace sim
