// The traversal: see pipeline/repeater.hpp.
#include "pipeline/repeater.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <numbers>

#include "pipeline/teacher.hpp"

namespace pipeline {

namespace {

double wrap(double a) { return std::remainder(a, 2.0 * std::numbers::pi); }

cv::Point2f centre_of(const mapstore::Marker& m) {
  cv::Point2f c(0, 0);
  for (const auto& p : m.corners) c += cv::Point2f(p.x, p.y) * 0.25f;
  return c;
}

bool contains(const std::vector<uint32_t>& sorted, uint32_t id) {
  return std::binary_search(sorted.begin(), sorted.end(), id);
}

}  // namespace

const char* repeat_state_name(RepeatState s) {
  switch (s) {
    case RepeatState::Idle: return "idle";
    case RepeatState::Repeating: return "repeating";
    case RepeatState::Blocked: return "blocked";
    case RepeatState::Arrived: return "arrived";
    case RepeatState::Failed: return "failed";
  }
  return "?";
}

Repeater::Repeater(const mapstore::Map& map, const CameraModel& camera, RepeatConfig config)
    : map_(map), camera_(camera), config_(config) {
  config_.servo.focal_px = camera_.focal_px();
  config_.servo.mount_forward_m = camera_.mount_forward_m;
  law_ = ServoLaw(config_.servo);
  tracks_.resize(static_cast<std::size_t>(std::max(1, config_.max_markers)));
  for (auto& t : tracks_) t.tracker = SsdPatchTracker(config_.tracker);
  points_.reserve(tracks_.size());
  events_.reserve(64);
}

std::string Repeater::start(uint32_t current, const std::string& place) {
  stop();
  path_ = plan_path(map_, current, place);
  if (!path_.ok()) return path_.refusal;
  ScheduleConfig sc;
  sc.scene = config_.scene;
  sc.kinds = 1u << static_cast<unsigned>(mapstore::MarkerKind::SsdPatch);
  sc.min_markers = config_.min_set_markers;
  schedule_ = greedy_schedule(map_, path_, sc);
  if (path_.steps.size() == 1) {
    // Already at the place's key scene: converge on it.
    Leg l;
    l.kind = Leg::Servo;
    for (const auto& m : scene_at(0).markers) l.markers.push_back(m.id);
    std::sort(l.markers.begin(), l.markers.end());
    schedule_.legs = {l};
  }
  if (schedule_.legs.empty()) return "no schedule for the path";
  status_ = {};
  status_.state = RepeatState::Repeating;
  status_.key_scene = current;
  status_.goal = path_.steps.back().key_scene;
  status_.reason = "acquiring the first marker set";
  events_.clear();
  final_phase_since_s_ = -1.0;
  mode_ = Mode::Acquire;
  leg_ = 0;
  pending_handoff_ = true;  // begin_leg(0) on the first frame
  return "";
}

void Repeater::stop() {
  mode_ = Mode::Idle;
  for (auto& t : tracks_) t.live = t.wanted = false;
  if (status_.state == RepeatState::Repeating || status_.state == RepeatState::Blocked) {
    status_.state = RepeatState::Idle;
    status_.reason = "stopped";
  }
}

const mapstore::KeyScene& Repeater::scene_at(std::size_t step) const {
  return *map_.key_scene(path_.steps[step].key_scene);
}

const mapstore::Marker* Repeater::stored(const mapstore::KeyScene& k, uint32_t id) const {
  for (const auto& m : k.markers)
    if (m.id == id) return &m;
  return nullptr;
}

Repeater::Track* Repeater::track_of(uint32_t id) {
  for (auto& t : tracks_)
    if ((t.live || t.wanted) && t.id == id) return &t;
  return nullptr;
}

Repeater::Track* Repeater::free_track() {
  for (auto& t : tracks_)
    if (!t.live && !t.wanted) return &t;
  for (auto& t : tracks_)
    if (!t.live) return &t;
  return nullptr;
}

std::size_t Repeater::next_servo_leg(std::size_t after) const {
  for (std::size_t i = after + 1; i < schedule_.legs.size(); ++i) {
    if (schedule_.legs[i].kind == Leg::Servo) return i;
    if (schedule_.legs[i].kind == Leg::Gap) return schedule_.legs.size();
  }
  return schedule_.legs.size();
}

double Repeater::speed_bound(std::size_t from, std::size_t to) const {
  if (to <= from) return config_.min_speed_mps;
  const auto& a = scene_at(from);
  const auto& b = scene_at(to);
  const double dt = b.frame.stamp_s - a.frame.stamp_s;
  const double m = path_.steps[to].metres - path_.steps[from].metres;
  const double v = dt > 0 ? config_.speed_margin * m / dt : config_.min_speed_mps;
  return std::clamp(v, config_.min_speed_mps, config_.servo.limits.max_trans_mps);
}

Repeater::Prediction Repeater::offset_from(const mapstore::KeyScene& k) const {
  Prediction p;
  float dx[64], dy[64];
  int n = 0;
  for (const auto& t : tracks_) {
    if (!t.live || n >= 64) continue;
    const auto* m = stored(k, t.id);
    if (m == nullptr) continue;
    const cv::Point2f d = t.pos - centre_of(*m);
    dx[n] = d.x, dy[n] = d.y;
    ++n;
  }
  if (n == 0) return p;
  std::nth_element(dx, dx + n / 2, dx + n);
  std::nth_element(dy, dy + n / 2, dy + n);
  p.shift = {dx[n / 2], dy[n / 2]};
  // Spread about the median: the offset varies with depth over the image.
  float s = 0.0f;
  for (const auto& t : tracks_) {
    if (!t.live) continue;
    const auto* m = stored(k, t.id);
    if (m == nullptr) continue;
    const cv::Point2f d = t.pos - centre_of(*m) - p.shift;
    s = std::max(s, std::hypot(d.x, d.y));
  }
  p.sigma = std::max(static_cast<float>(config_.acquire_sigma_floor_px), s);
  p.known = true;
  return p;
}

bool Repeater::find_patch(const cv::Mat& tmpl, cv::Point2f predicted, float radius, cv::Point2f& found) const {
  const cv::Mat& g = *grey_;
  const int half = tmpl.rows / 2;
  const cv::Rect image(0, 0, g.cols, g.rows);
  const cv::Rect win = cv::Rect(cv::Point(cvFloor(predicted.x - radius) - half, cvFloor(predicted.y - radius) - half),
                                cv::Point(cvCeil(predicted.x + radius) + half + 1, cvCeil(predicted.y + radius) + half + 1)) &
                       image;
  if (win.width < tmpl.cols + 2 || win.height < tmpl.rows + 2) return false;
  cv::Mat w, res;
  g(win).convertTo(w, CV_32F);
  cv::matchTemplate(w, tmpl, res, cv::TM_CCOEFF_NORMED);
  double best = 0;
  cv::Point at;
  cv::minMaxLoc(res, nullptr, &best, nullptr, &at);
  if (best < config_.acquire_min_ncc) return false;
  // Sub-pixel peak: a parabola through the neighbours on each axis.
  auto vertex = [](float a, float b, float c) {
    const float d = a - 2 * b + c;
    return d < 0 ? std::clamp(0.5f * (a - c) / d, -0.5f, 0.5f) : 0.0f;
  };
  float sx = 0, sy = 0;
  if (at.x > 0 && at.x + 1 < res.cols)
    sx = vertex(res.at<float>(at.y, at.x - 1), res.at<float>(at.y, at.x), res.at<float>(at.y, at.x + 1));
  if (at.y > 0 && at.y + 1 < res.rows)
    sy = vertex(res.at<float>(at.y - 1, at.x), res.at<float>(at.y, at.x), res.at<float>(at.y + 1, at.x));
  found = cv::Point2f(static_cast<float>(win.x + at.x + half) + sx, static_cast<float>(win.y + at.y + half) + sy);
  return true;
}

int Repeater::acquire(const std::vector<uint32_t>& ids, const mapstore::KeyScene& k, const Prediction& p) {
  const float radius = p.known ? 3.0f * p.sigma + static_cast<float>(config_.acquire_sigma_floor_px)
                               : static_cast<float>(config_.acquire_window_px);
  int live = 0;
  for (uint32_t id : ids) {
    Track* t = track_of(id);
    if (t != nullptr && t->live) {
      t->wanted = true;
      ++live;
      continue;
    }
    const auto* m = stored(k, id);
    if (m == nullptr || m->kind != mapstore::MarkerKind::SsdPatch || m->patch.side == 0) continue;
    if (t == nullptr) {
      t = free_track();
      if (t == nullptr) continue;
      t->id = id;
      t->tmpl = from_stored(*m).descriptor.patch;
    }
    t->wanted = true;
    const cv::Point2f predicted = centre_of(*m) + p.shift;
    // The stored template is the marker's look when first acquired; the key
    // scene's patch square says how much it had grown since.
    const float side = static_cast<float>(cv::norm(cv::Point2f(m->corners[1].x - m->corners[0].x,
                                                               m->corners[1].y - m->corners[0].y)));
    const double scale = std::clamp(side / static_cast<float>(m->patch.side), 0.5f, 3.0f);
    const cv::Mat* tmpl = &t->tmpl;
    if (std::abs(scale - 1.0) > 0.04) {
      int n = static_cast<int>(std::lround(m->patch.side * scale));
      n += (n % 2 == 0);
      cv::resize(t->tmpl, scaled_, cv::Size(n, n), 0, 0, scale > 1 ? cv::INTER_LINEAR : cv::INTER_AREA);
      tmpl = &scaled_;
    }
    cv::Point2f found;
    if (!find_patch(*tmpl, predicted, radius, found)) continue;
    if (!t->tracker.init(pyramid_, found)) continue;
    t->live = true;
    t->pos = found;
    t->residual_px = 0.5f;
    ++live;
  }
  return live;
}

bool Repeater::servoable(const std::vector<uint32_t>& ids) {
  Scene s;
  for (const auto& t : tracks_)
    if (t.live && contains(ids, t.id)) {
      Marker m;
      m.id = t.id;
      m.state.position = t.pos;
      m.state.tracked = true;
      s.markers.push_back(std::move(m));
    }
  SceneConfig tracked = config_.scene;
  tracked.min_points = std::min(tracked.min_points, config_.min_tracked_points);
  return supports_servoing(s, tracked);
}

void Repeater::record_handoff(double t_s, bool ok, const char* outcome, int acquired) {
  HandoffEvent e;
  e.t_s = t_s;
  e.leg = leg_;
  e.key_scene = scene_at(schedule_.legs[leg_].from).id;
  e.after = handoff_after_;
  e.ok = ok;
  e.while_moving = handoff_while_moving_;
  e.acquired = acquired;
  e.waited_s = handoff_while_moving_ ? 0.0 : t_s - handoff_started_s_;
  e.outcome = outcome;
  events_.push_back(e);
  if (ok) ++status_.handoffs;
  else ++status_.handoff_failures;
}

void Repeater::fail(const char* reason) {
  mode_ = Mode::Done;
  status_.state = RepeatState::Failed;
  status_.reason = reason;
}

void Repeater::begin_leg(std::size_t i, double t_s, bool while_moving) {
  // A join only says the two key scenes are one view: go on to the next leg,
  // whose markers are sought at their positions in the equivalent scene.
  while (i < schedule_.legs.size() && schedule_.legs[i].kind == Leg::Join) {
    handoff_after_ = Leg::Join;
    ++i;
  }
  if (i >= schedule_.legs.size()) {
    mode_ = Mode::Done;
    status_.state = RepeatState::Arrived;
    status_.reason = "at the goal";
    return;
  }
  leg_ = i;
  status_.leg = i;
  const Leg& L = schedule_.legs[i];
  mode_since_s_ = t_s;
  law_.reset();
  if (L.kind == Leg::Gap) {
    const auto& a = scene_at(L.from);
    const auto& step = path_.steps[L.to];
    const auto* seq = map_.sequence(step.sequence);
    const double turn = odo_.turret_rad - a.pose.turret_rad;
    const double c = std::cos(turn), s = std::sin(turn);
    auto place = [&](double x, double y, double turret) {
      const double dx = x - a.pose.x_m, dy = y - a.pose.y_m;
      return cv::Point3d(odo_.x_m + c * dx - s * dy, odo_.y_m + s * dx + c * dy, turret + turn);
    };
    gap_path_.clear();
    if (seq != nullptr && step.edge < seq->trails.size())
      for (const auto& p : seq->trails[step.edge]) gap_path_.push_back(place(p.x_m, p.y_m, p.turret_rad));
    const auto& b = scene_at(L.to);
    gap_path_.push_back(place(b.pose.x_m, b.pose.y_m, b.pose.turret_rad));
    gap_next_ = 0;
    gap_start_s_ = t_s;
    gap_driven_m_ = 0.0;
    gap_last_ = {odo_.x_m, odo_.y_m};
    for (auto& t : tracks_) t.live = t.wanted = false;
    mode_ = Mode::Gap;
    status_.target = b.id;
    status_.reason = "replaying the taught odometry across a gap";
    handoff_after_ = Leg::Gap;
    return;
  }
  // The view's offset from the key scene the new set starts at, while the
  // old set still says it (a handoff or a join: the same view).
  acquire_base_ = {};
  if (status_.target != 0 && handoff_after_ != Leg::Gap)
    if (const auto* k = map_.key_scene(status_.target)) acquire_base_ = offset_from(*k);
  acquire_base_.known = false;  // a guess for the window's centre only
  acquire_turret_ = odo_.turret_rad;
  turning_ = false;
  for (auto& t : tracks_)
    if (!contains(L.markers, t.id)) t.live = t.wanted = false;
    else t.wanted = true;
  status_.tracked = static_cast<int>(
      std::count_if(tracks_.begin(), tracks_.end(), [](const Track& t) { return t.live && t.wanted; }));
  target_ = L.to > L.from ? L.from + 1 : L.from;
  status_.target = scene_at(target_).id;
  handoff_while_moving_ = while_moving;
  if (servoable(L.markers)) {
    if (i > 0) record_handoff(t_s, true, while_moving ? "acquired while moving" : "acquired", status_.tracked);
    mode_ = Mode::Servo;
    status_.reason = "servoing";
  } else {
    mode_ = Mode::Acquire;
    handoff_started_s_ = t_s;
    handoff_failed_logged_ = false;
    status_.reason = "searching for the next marker set";
  }
}

VelocityCommand Repeater::replay(double t_s) {
  VelocityCommand cmd;
  const cv::Point2d here(odo_.x_m, odo_.y_m);
  gap_driven_m_ += cv::norm(here - gap_last_);
  gap_last_ = here;
  if (t_s - gap_start_s_ > config_.gap_max_s || gap_driven_m_ > config_.gap_max_m) {
    status_.reason = "gap replay reached its bound";
    begin_leg(leg_ + 1, t_s, false);
    return cmd;
  }
  while (gap_next_ + 1 < gap_path_.size()) {
    const cv::Point3d& p = gap_path_[gap_next_];
    if (cv::norm(cv::Point2d(p.x, p.y) - here) > 0.08) break;
    ++gap_next_;
  }
  const cv::Point3d& p = gap_path_[gap_next_];
  const cv::Point2d d(p.x - here.x, p.y - here.y);
  const double dist = cv::norm(d);
  const double turret_err = wrap(p.z - odo_.turret_rad);
  const bool last = gap_next_ + 1 == gap_path_.size();
  if (last && dist < config_.gap_tolerance_m && std::abs(turret_err) < 0.01) {
    status_.gap_m += gap_driven_m_;
    begin_leg(leg_ + 1, t_s, false);
    return cmd;
  }
  const auto& lim = config_.servo.limits;
  double v = std::min(config_.gap_speed_mps, last ? 0.6 * dist + 0.01 : config_.gap_speed_mps);
  double delta = wrap(std::atan2(d.y, d.x) - odo_.steer_rad);
  if (std::abs(delta) > std::numbers::pi / 2) {
    delta = wrap(delta + std::numbers::pi);
    v = -v;
  }
  const double cm = std::cos(config_.servo.max_misalign_rad);
  cmd.hold = false;
  cmd.trans_mps = dist < config_.gap_tolerance_m ? 0.0 : v * std::max(0.0, (std::cos(delta) - cm) / (1.0 - cm));
  cmd.steer_radps = dist < config_.gap_tolerance_m ? 0.0 : std::clamp(3.0 * delta, -lim.max_steer_radps, lim.max_steer_radps);
  cmd.turret_radps = std::clamp(1.5 * turret_err, -lim.max_turret_radps, lim.max_turret_radps);
  return cmd;
}

VelocityCommand Repeater::servo(double t_s) {
  const Leg& L = schedule_.legs[leg_];
  const auto& K = scene_at(target_);
  const std::size_t last_step = path_.steps.size() - 1;
  const std::size_t next = next_servo_leg(leg_);
  points_.clear();
  int tracked = 0;
  for (const auto& t : tracks_) {
    if (!t.live || !contains(L.markers, t.id)) continue;
    const auto* m = stored(K, t.id);
    if (m == nullptr) continue;
    ++tracked;
    const cv::Point2d now = camera_.level(cv::Point2d(t.pos));
    const cv::Point2d goal = camera_.level(cv::Point2d(centre_of(*m)));
    const bool known = m->depth.known && m->depth.depth_m > 0;
    const double z = known ? m->depth.depth_m : config_.default_depth_m;
    const double var = known ? m->depth.depth_var : config_.default_depth_var;
    points_.push_back({now.x, now.y, goal.x, goal.y, z, servo_weight(z, var, t.residual_px)});
  }
  status_.tracked = tracked;
  if (!servoable(L.markers)) {
    mode_ = Mode::Blocked;
    mode_since_s_ = t_s;
    status_.reason = "markers lost: stopped, searching";
    return {};
  }
  const bool at_leg_end = target_ == L.to;
  const bool final_target = at_leg_end;  // a handoff while moving usually comes first
  const bool goal = target_ == last_step;
  const std::size_t from = target_ > 0 ? target_ - 1 : 0;
  // A handoff point needs the next set in view, not the goal's precision;
  // the goal gets the fine tolerance, loosened only after a long final phase
  // (markers disagreeing by more than the fine tolerance: said in reason).
  double tolerance = goal ? 0.0 : config_.handoff_tolerance_px;
  const bool settling = goal && final_phase_since_s_ >= 0 && t_s - final_phase_since_s_ > config_.goal_settle_s;
  if (settling) tolerance = config_.goal_loose_px;
  const ServoOutput out =
      law_.step(points_, {odo_.steer_rad, odo_.turret_rad}, final_target, speed_bound(from, target_), tolerance);
  if (goal && final_phase_since_s_ < 0 && out.solution.ok && out.solution.motion_px < config_.servo.final_phase_px)
    final_phase_since_s_ = t_s;
  status_.pixel_error = out.solution.rms_px;
  status_.condition = out.solution.condition;
  if (!out.solution.ok) {
    mode_ = Mode::Blocked;
    mode_since_s_ = t_s;
    status_.reason = out.solution.failure;
    return {};
  }
  if (!at_leg_end && out.passed) {
    status_.key_scene = K.id;
    ++target_;
    status_.target = scene_at(target_).id;
    law_.reset();
    return out.command;
  }
  if (tracked < static_cast<int>(L.markers.size()) && t_s - last_search_s_ >= config_.reacquire_period_s) {
    // Lost markers of the set, sought again where the others say they are.
    last_search_s_ = t_s;
    acquire(L.markers, K, offset_from(K));
  }
  if (at_leg_end && next < schedule_.legs.size() && out.solution.rms_px < config_.handoff_start_px) {
    // Acquire the next set while still moving.
    const Leg& N = schedule_.legs[next];
    const Prediction p = offset_from(K);
    acquire(N.markers, scene_at(N.from), p);
    if (servoable(N.markers)) {
      status_.key_scene = K.id;
      handoff_after_ = Leg::Servo;
      for (std::size_t j = leg_ + 1; j < next; ++j)
        if (schedule_.legs[j].kind == Leg::Join) handoff_after_ = Leg::Join;
      begin_leg(next, t_s, !out.reached);
      return mode_ == Mode::Servo ? out.command : VelocityCommand{};
    }
  }
  if (out.reached) {
    status_.key_scene = K.id;
    if (target_ == last_step) {
      mode_ = Mode::Done;
      status_.state = RepeatState::Arrived;
      status_.reason = settling ? "at the goal, within the loose tolerance" : "at the goal";
      return {};
    }
    handoff_after_ = Leg::Servo;
    begin_leg(leg_ + 1, t_s, false);
    return {};
  }
  return out.command;
}

RepeatOutput Repeater::step(const cv::Mat& grey, uint64_t frame_seq, const OdometrySample& odometry, double t_s) {
  RepeatOutput out;
  out.status = &status_;
  const double dt = last_t_s_ > 0 ? std::max(0.0, t_s - last_t_s_) : 0.0;
  last_t_s_ = t_s;
  if (mode_ == Mode::Idle || mode_ == Mode::Done || grey.empty()) {
    out.command.frame_seq = frame_seq;
    return out;
  }
  grey_ = &grey;
  odo_ = odometry;
  pyramid_.build(grey, config_.tracker.levels);
  for (auto& t : tracks_) {
    if (!t.live) continue;
    const SsdTrackResult r = t.tracker.track(pyramid_);
    if (!r.ok) {
      t.live = false;
      continue;
    }
    t.pos = r.centre;
    t.residual_px = 0.2f + 10.0f * std::max(0.0f, 1.0f - r.ncc);
  }
  if (pending_handoff_) {
    pending_handoff_ = false;
    handoff_after_ = Leg::Servo;
    begin_leg(0, t_s, false);
  }
  VelocityCommand cmd;
  switch (mode_) {
    case Mode::Servo: cmd = servo(t_s); break;
    case Mode::Gap: cmd = replay(t_s); break;
    case Mode::Acquire: {
      const Leg& L = schedule_.legs[leg_];
      const auto& k = scene_at(L.from);
      const double waited = t_s - handoff_started_s_;
      Prediction p = offset_from(k);
      if (!p.known) {
        p = acquire_base_;
        p.shift.x += static_cast<float>(camera_.K(0, 0) * std::tan(odo_.turret_rad - acquire_turret_));
      }
      if (turning_) {
        // The open-loop turret correction: turn, then search.
        const double e = wrap(turret_goal_ - odo_.turret_rad);
        if (std::abs(e) > 0.005) {
          cmd.hold = false;
          cmd.turret_radps = std::clamp(2.0 * e, -config_.servo.limits.max_turret_radps,
                                        config_.servo.limits.max_turret_radps);
          status_.reason = "turning the turret towards the predicted markers";
          break;
        }
        turning_ = false;
      } else if (!p.known && status_.tracked == 0) {
        // Predictions outside the image: bring them in by turning the turret.
        float xs[64];
        int n = 0, inside = 0;
        for (uint32_t id : L.markers) {
          const auto* m = stored(k, id);
          if (m == nullptr || n >= 64) continue;
          const cv::Point2f q = centre_of(*m) + p.shift;
          xs[n++] = q.x;
          inside += q.x >= 0 && q.x < grey.cols && q.y >= 0 && q.y < grey.rows;
        }
        if (n > 0 && inside == 0) {
          std::nth_element(xs, xs + n / 2, xs + n);
          const double turn = -std::atan((xs[n / 2] - camera_.K(0, 2)) / camera_.K(0, 0));
          turret_goal_ = odo_.turret_rad + std::clamp(turn, -config_.max_turret_correction_rad,
                                                      config_.max_turret_correction_rad);
          turning_ = true;
          ++status_.turret_corrections;
          break;
        }
      }
      // Widen the search as the wait goes on.
      if (waited > config_.handoff_timeout_s) p.known = false, p.shift = {0, 0};
      const int n = acquire(L.markers, k, p);
      status_.tracked = n;
      if (servoable(L.markers)) {
        if (leg_ > 0) record_handoff(t_s, true, "acquired after stopping", n);
        mode_ = Mode::Servo;
        status_.reason = "servoing";
        break;
      }
      if (waited > config_.handoff_timeout_s && !handoff_failed_logged_) {
        handoff_failed_logged_ = true;
        if (leg_ > 0) record_handoff(t_s, false, "next marker set not found in time", n);
      }
      if (waited > config_.max_blocked_s) fail("no valid marker set found");
      break;
    }
    case Mode::Blocked: {
      const Leg& L = schedule_.legs[leg_];
      const auto& k = scene_at(target_);
      if (t_s - last_search_s_ >= config_.reacquire_period_s) {
        last_search_s_ = t_s;
        Prediction p = offset_from(k);
        if (t_s - mode_since_s_ > config_.handoff_timeout_s) p.known = false;
        status_.tracked = acquire(L.markers, k, p);
        // The next set may be in view where this one no longer is.
        const std::size_t next = next_servo_leg(leg_);
        if (!servoable(L.markers) && next < schedule_.legs.size()) {
          const Leg& N = schedule_.legs[next];
          const auto& kn = scene_at(N.from);
          Prediction q = offset_from(kn);
          if (t_s - mode_since_s_ > config_.handoff_timeout_s) q.known = false;
          acquire(N.markers, kn, q);
          if (servoable(N.markers)) {
            handoff_after_ = Leg::Servo;
            begin_leg(next, t_s, false);
            break;
          }
        }
      }
      if (servoable(L.markers)) {
        mode_ = Mode::Servo;
        status_.reason = "servoing";
        law_.reset();
      } else if (t_s - mode_since_s_ > config_.max_blocked_s) {
        fail("markers lost for too long");
      }
      break;
    }
    case Mode::Idle:
    case Mode::Done: break;
  }
  const bool stopped = mode_ == Mode::Blocked || (mode_ == Mode::Acquire && !turning_);
  if (stopped) status_.blocked_s += dt;
  if (status_.state == RepeatState::Repeating || status_.state == RepeatState::Blocked)
    status_.state = stopped ? RepeatState::Blocked : RepeatState::Repeating;
  if (mode_ == Mode::Done || stopped) cmd = {};
  cmd.frame_seq = frame_seq;
  out.command = cmd;
  grey_ = nullptr;
  return out;
}

}  // namespace pipeline
