// The traversal: see pipeline/repeater.hpp.
#include "pipeline/repeater.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <numbers>

#include "pipeline/teacher.hpp"

namespace pipeline {

namespace {
// A stored template grows to at most this scale for a search: the key
// scene saw the marker at most three times nearer than it was taken.
constexpr float kMaxTemplateScale = 3.0f;

double wrap(double a) { return std::remainder(a, 2.0 * std::numbers::pi); }

cv::Point2f centre_of(const mapstore::Marker& m) {
  cv::Point2f c(0, 0);
  for (const auto& p : m.corners) c += cv::Point2f(p.x, p.y) * 0.25f;
  return c;
}

bool contains(const std::vector<uint32_t>& sorted, uint32_t id) {
  return std::binary_search(sorted.begin(), sorted.end(), id);
}

cv::Point2d rotated(cv::Point2d v, double a) {
  const double c = std::cos(a), s = std::sin(a);
  return {c * v.x - s * v.y, s * v.x + c * v.y};
}

// Taught point p in this run's odometry, where taught point `from` lies at
// `to` and this run's headings are the taught ones turned by `turn`.
cv::Point2d placed(cv::Point2d to, cv::Point2d from, double turn, cv::Point2d p) { return to + rotated(p - from, turn); }

double to_segment(cv::Point2d p, cv::Point2d a, cv::Point2d b) {
  const cv::Point2d ab = b - a;
  const double n2 = ab.dot(ab);
  const double u = n2 > 0 ? std::clamp((p - a).dot(ab) / n2, 0.0, 1.0) : 0.0;
  return cv::norm(p - (a + u * ab));
}

// No marker set is servoed after leg i: nothing will see where the robot
// ends, so the odometry's word is all there is.
bool only_gaps_after(const Schedule& s, std::size_t i) {
  for (std::size_t j = i + 1; j < s.legs.size(); ++j)
    if (s.legs[j].kind == Leg::Servo) return false;
  return true;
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
  PredictorConfig pc;
  pc.focal_px = camera_.focal_px();
  verifier_ = KeyScenePredictor(pc);
  config_.servo.mount_forward_m = camera_.mount_forward_m;
  law_ = ServoLaw(config_.servo);
  tracks_.resize(static_cast<std::size_t>(std::max(1, config_.max_markers)));
  // Room for every search: the stored templates (the tracker's side, as
  // taught), their largest scale, and windows up to the whole image.
  const int side = config_.tracker.patch;
  for (auto& t : tracks_) {
    t.tracker = SsdPatchTracker(config_.tracker);
    t.tmpl.create(side, side, CV_8UC1);
  }
  const int scaled = static_cast<int>(std::lround(side * kMaxTemplateScale)) + 1;
  scaled_buf_.create(scaled, scaled, CV_8UC1);
  ncc_.reserve(camera_.width, camera_.height);
  points_.reserve(tracks_.size());
  servo_scene_.markers.reserve(tracks_.size());
  events_.reserve(64);
  refusals_.reserve(64);
  anchor_markers_.reserve(tracks_.size());
  motion_.resize(static_cast<std::size_t>(std::max(8.0, 4.0 * config_.stuck_window_s * 30.0)));
}

template <typename F>
void Repeater::taught_points(std::size_t from, std::size_t to, F&& f) const {
  for (std::size_t j = from + 1; j <= to && j < path_.steps.size(); ++j) {
    const auto& step = path_.steps[j];
    const auto* seq = map_.sequence(step.sequence);
    if (seq != nullptr && step.edge < seq->trails.size())
      for (const auto& p : seq->trails[step.edge]) f(p.x_m, p.y_m, p.turret_rad);
    const auto& b = scene_at(j);
    f(b.pose.x_m, b.pose.y_m, b.pose.turret_rad);
  }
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
  goal_markers_.clear();
  for (const auto& m : scene_at(path_.steps.size() - 1).markers)
    if (m.kind == mapstore::MarkerKind::SsdPatch && m.patch.side > 0) goal_markers_.push_back(m.id);
  std::sort(goal_markers_.begin(), goal_markers_.end());
  // A replay's trail (begin_replay): the longest leg's, gaps and servo legs
  // alike (a servo leg is replayed when its set is not found).
  std::size_t longest = 0;
  for (const Leg& L : schedule_.legs) {
    std::size_t n = 0;
    taught_points(L.from, L.to, [&n](double, double, double) { ++n; });
    longest = std::max(longest, n);
  }
  gap_path_.reserve(longest);
  status_ = {};
  anchoring_ = false;
  status_.state = RepeatState::Repeating;
  status_.key_scene = current;
  status_.goal = path_.steps.back().key_scene;
  status_.reason = "acquiring the first marker set";
  events_.clear();
  refusals_.clear();
  refused_leg_ = schedule_.legs.size();
  refused_key_scene_ = 0;
  final_phase_since_s_ = -1.0;
  motion_head_ = motion_count_ = 0;
  commanded_m_ = last_trans_mps_ = 0.0;
  stuck_until_s_ = -1.0;
  frame_ = start_frame_ = {};
  off_trail_hold_ = false;
  blind_m_ = 0.0;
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

Repeater::ViewShift Repeater::offset_from(const mapstore::KeyScene& k) const {
  ViewShift p;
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

bool Repeater::find_patch(const cv::Mat& tmpl, cv::Point2f predicted, float radius, double min_ncc,
                          cv::Point2f& found) const {
  const cv::Mat& g = *grey_;
  const int half = tmpl.rows / 2;
  const cv::Rect image(0, 0, g.cols, g.rows);
  const cv::Rect win = cv::Rect(cv::Point(cvFloor(predicted.x - radius) - half, cvFloor(predicted.y - radius) - half),
                                cv::Point(cvCeil(predicted.x + radius) + half + 1, cvCeil(predicted.y + radius) + half + 1)) &
                       image;
  if (win.width < tmpl.cols + 2 || win.height < tmpl.rows + 2) return false;
  double best = 0;
  cv::Point at;
  best_ncc(g(win), tmpl, ncc_, best, at);
  if (best < min_ncc) return false;
  // Sub-pixel peak: a parabola through the neighbours on each axis.
  auto vertex = [](float a, float b, float c) {
    const float d = a - 2 * b + c;
    return d < 0 ? std::clamp(0.5f * (a - c) / d, -0.5f, 0.5f) : 0.0f;
  };
  float sx = 0, sy = 0;
  if (at.x > 0 && at.x + 1 < ncc_.cols)
    sx = vertex(ncc_.score(at.x - 1, at.y), ncc_.score(at.x, at.y), ncc_.score(at.x + 1, at.y));
  if (at.y > 0 && at.y + 1 < ncc_.rows)
    sy = vertex(ncc_.score(at.x, at.y - 1), ncc_.score(at.x, at.y), ncc_.score(at.x, at.y + 1));
  found = cv::Point2f(static_cast<float>(win.x + at.x + half) + sx, static_cast<float>(win.y + at.y + half) + sy);
  return true;
}

int Repeater::acquire(const std::vector<uint32_t>& ids, const mapstore::KeyScene& k, const ViewShift& p,
                      bool predicted_only) {
  const float radius = p.known ? 3.0f * p.sigma + static_cast<float>(config_.acquire_sigma_floor_px)
                               : static_cast<float>(config_.acquire_window_px);
  search_scene_ = k.id;
  int live = 0;
  for (uint32_t id : ids) {
    Track* t = track_of(id);
    if (t != nullptr && t->live) {
      t->wanted = true;
      ++live;
      continue;
    }
    const auto* m = stored(k, id);
    if (m == nullptr || m->kind != mapstore::MarkerKind::SsdPatch || m->patch.side == 0 ||
        m->patch.pixels.size() != std::size_t{m->patch.side} * m->patch.side)
      continue;
    if (t == nullptr) {
      t = free_track();
      if (t == nullptr) continue;
      t->id = id;
      t->held = false;
      // The stored bytes as they are: the correlation is normalised, so the
      // affine levels they were quantised to change no score.
      cv::Mat(m->patch.side, m->patch.side, CV_8UC1, const_cast<uint8_t*>(m->patch.pixels.data())).copyTo(t->tmpl);
    }
    t->wanted = true;
    cv::Point2f centre = centre_of(*m) + p.shift;
    float r = radius;
    double min_ncc = config_.unpredicted_min_ncc;
    bool windowed = predicted_window(id, k, centre, r);
    cv::Point2f held_centre;
    float held_r = 0.0f;
    const bool held = held_window(*t, held_centre, held_r);
    if (!windowed && held) centre = held_centre, r = held_r;
    if (windowed || held) min_ncc = config_.acquire_min_ncc;
    else if (predicted_only) continue;
    // The stored template is the marker's look when first acquired; a key
    // scene's patch square says how much it had grown since there.
    auto seek = [&](const mapstore::Marker& sized, cv::Point2f& found) {
      const float side = static_cast<float>(cv::norm(cv::Point2f(sized.corners[1].x - sized.corners[0].x,
                                                                 sized.corners[1].y - sized.corners[0].y)));
      const double scale = std::clamp(side / static_cast<float>(m->patch.side), 0.5f, kMaxTemplateScale);
      // Sought with the template resized to an odd side (it has a centre
      // pixel), or as stored within 4% of the key scene's square.
      const bool resized = std::abs(scale - 1.0) > 0.04;
      auto search_at = [&](int side_px, cv::Point2f& at) {
        const cv::Mat* tmpl = &t->tmpl;
        if (resized || side_px != t->tmpl.rows) {
          if (side_px > scaled_buf_.cols) scaled_buf_.create(side_px, side_px, CV_8UC1);  // a map taught with larger patches
          scaled_ = scaled_buf_(cv::Rect(0, 0, side_px, side_px));
          if (scale > 1) resample(t->tmpl, scaled_);
          else resample_area(t->tmpl, scaled_);
          tmpl = &scaled_;
        }
        return find_patch(*tmpl, centre, r, min_ncc, at);
      };
      const double want = m->patch.side * scale;
      int n = m->patch.side;
      if (resized) {
        n = static_cast<int>(std::lround(want));
        n += (n % 2 == 0);
        // A shrink never grows the template: rounding up to odd could, for
        // an even stored side.
        if (scale < 1) n = std::min(n, m->patch.side % 2 == 1 ? int{m->patch.side} : m->patch.side - 1);
      }
      if (search_at(n, found)) return true;
      // Not found, and the odd side on the other side of the key scene's
      // square is nearer to it: tried too. Rounded up to odd, l_corner's
      // marker 115 at key scene 47 (seed 1, door-b; 19.5 px there) was
      // sought with its 21 px template unscaled and scored 0.78, under the
      // 0.8 needed (at 19 px: 0.91); the three found lay nearly in a line,
      // and the handoff failed. Only on a miss: searched at the nearest odd
      // side always, every find moved and corridor seed 2's corridor-end
      // ended 23.8 cm off.
      const int other = n > want ? n - 2 : n + 2;
      return other >= 3 && (scale >= 1 || other <= m->patch.side) && std::abs(other - want) < std::abs(n - want) &&
             search_at(other, found);
    };
    cv::Point2f found;
    bool ok = seek(*m, found);
    // Lost while servoing, the marker is sought where it was last tracked
    // too, when a prediction missed, and at its size in the key scene before
    // the target: the robot stands between the two (status_.key_scene is no
    // guide: anchoring and replays leave it a leg behind). At l_corner, 7.5 Hz,
    // seed 2, an occluder left two markers of a set 0.7 m short of its
    // target; the prediction resting on them put marker 26 20 px off with a
    // 7 px window, and at the target's size (32 px, 26 where the robot
    // stood) it scored under the threshold in its held window: never
    // re-found, the set was never servoable again and its leg was replayed
    // blind.
    if (!ok && windowed && held) {
      centre = held_centre, r = held_r, windowed = false;
      ok = seek(*m, found);
    }
    if (!ok && held)
      if (const auto& before = scene_at(target_ > 0 ? target_ - 1 : 0); before.id != k.id)
        if (const auto* there = stored(before, id); there != nullptr) ok = seek(*there, found);
    if (!ok) continue;
    if (!t->tracker.init(pyramid_, found)) continue;
    t->live = true;
    t->prev_live = false;
    t->pos = found;
    t->residual_px = 0.5f;
    ++(windowed ? status_.predicted_finds : status_.unpredicted_finds);
    ++live;
  }
  return live;
}

bool Repeater::held_window(const Track& lost, cv::Point2f& centre, float& radius) const {
  // Only while stopped: moving, the markers still tracked have moved on
  // with the robot since the lost one was last seen.
  if (!lost.held || mode_ != Mode::Blocked) return false;
  // Not for good: a marker dragged by an occluder before it was lost was
  // last seen where it is not.
  if (last_t_s_ - mode_since_s_ > 2.0 * config_.handoff_timeout_s) return false;
  const double moved = std::hypot(odo_.x_m - lost.held_odo.x, odo_.y_m - lost.held_odo.y);
  if (!(moved < config_.held_max_m)) return false;
  // The image has shifted since as the still tracked markers have (the
  // turret's turn, mostly); without any, by the turret's turn alone.
  float dx[64], dy[64];
  int n = 0;
  for (const auto& t : tracks_)
    if (t.live && t.held && n < 64) dx[n] = t.pos.x - t.held_pos.x, dy[n++] = t.pos.y - t.held_pos.y;
  // A turn left (turret angle up) moves the image right, as in acquire.
  cv::Point2f shift(static_cast<float>(camera_.K(0, 0) * std::tan(odo_.turret_rad - lost.held_odo.z)), 0.0f);
  float spread = 0.0f;
  if (n > 0) {
    std::nth_element(dx, dx + n / 2, dx + n);
    std::nth_element(dy, dy + n / 2, dy + n);
    shift = {dx[n / 2], dy[n / 2]};
    for (int i = 0; i < n; ++i) spread = std::max(spread, std::hypot(dx[i] - shift.x, dy[i] - shift.y));
  }
  centre = lost.held_pos + shift;
  radius = static_cast<float>(config_.held_window_px + config_.held_px_per_m * moved) + spread;
  return true;
}

bool Repeater::predicted_window(uint32_t id, const mapstore::KeyScene& k, cv::Point2f& centre, float& radius) const {
  const MarkerPredictions* pr = predictions_;
  if (pr == nullptr || pr->key_scene != k.id) return false;
  for (int i = 0; i < pr->count && i < MarkerPredictions::kMax; ++i) {
    if (pr->id[i] != id) continue;
    if (!std::isfinite(pr->x[i] + pr->y[i] + pr->sigma_px[i])) return false;
    // The prediction rests on an earlier frame: the image has moved since by
    // about the tracked markers' motion per frame times its age.
    const float age = static_cast<float>(frame_seq_ > pr->based_on_frame_seq ? frame_seq_ - pr->based_on_frame_seq : 0);
    centre = cv::Point2f(pr->x[i], pr->y[i]) + age * frame_motion_;
    const float motion = age * std::hypot(frame_motion_.x, frame_motion_.y);
    radius = std::clamp(static_cast<float>(config_.predict_sigmas) * pr->sigma_px[i] + 0.5f * motion,
                        static_cast<float>(config_.predict_min_window_px), static_cast<float>(config_.predict_max_window_px));
    return true;
  }
  return false;
}

int Repeater::verify_leg(const Leg& L) {
  // The check places a marker only by its depth in the key scene it is run
  // in, from three depths up. Where the leg's first key scene cannot place
  // every live marker of the set, its first target checks the set again:
  // the structure places the view from anywhere, not only from beside the
  // key scene. On corridor, seed 5, the
  // first search took a look-alike of marker 1 (68 px from where its key
  // scene put it, the other five within 17 px); leg 0's six markers (four
  // without depth) left it to the law's robust weights, but it was carried
  // unchecked into leg 1's set of four, whose depths are known only at its
  // target. The law took it there: the trail frame's first views put the
  // robot 0.72 m to the left and 9 degrees turned, and the off-trail hold
  // stopped it for good. Three depths at the first key scene alone would
  // let a look-alike without one there pass unseen (review S24).
  bool checked = false;
  const int dropped = verify(L.markers, scene_at(L.from), &checked);
  if (checked || L.to <= L.from) return dropped;
  return dropped + verify(L.markers, scene_at(L.from + 1));
}

int Repeater::verify(const std::vector<uint32_t>& ids, const mapstore::KeyScene& k, bool* checked) {
  int dropped = 0;
  if (checked != nullptr) *checked = false;
  for (;;) {
    // The live markers of the set with a depth in the map.
    std::array<Track*, kPredictMaxPoints> at{};
    int n = 0, live = 0, unplaced = 0;
    verify_scene_.reset(0);
    for (auto& t : tracks_) {
      if (!t.live || !contains(ids, t.id)) continue;
      ++live;
      const auto* m = stored(k, t.id);
      if (m == nullptr || !m->depth.known || !(m->depth.depth_m > 0) || n >= kPredictMaxPoints) {
        ++unplaced;
        continue;
      }
      verify_scene_.point[n] = known_point(camera_.level(cv::Point2d(centre_of(*m))), m->depth);
      verify_scene_.seen[n] = false;
      at[n++] = &t;
    }
    if (live >= config_.verify_below_markers) {
      if (checked != nullptr) *checked = true;
      return dropped;
    }
    if (n < 3) return dropped;
    if (checked != nullptr) *checked = unplaced == 0;
    verify_scene_.points = n;
    for (int i = 0; i < n; ++i) verify_scene_.observe(i, camera_.level(cv::Point2d(at[i]->pos)));
    // Each marker against the others: its leave-one-out residual in sigmas.
    const double f = camera_.focal_px();
    int worst = -1;
    double worst_sigmas = 0.0;
    for (int i = 0; i < n; ++i) {
      if (verifier_.locate(verify_scene_, i) != PredictFailure::None) continue;
      const pipeline::Prediction pr = verifier_.predict(i);
      if (!pr.ok()) continue;
      const double err_px = f * std::hypot(pr.level.x - verify_scene_.level[i].x, pr.level.y - verify_scene_.level[i].y);
      const double sigma = pr.sigma_px(f, f);
      const double s = err_px / std::max(std::isfinite(sigma) ? sigma : 0.0, 0.5);
      if (err_px > config_.verify_min_px && s > config_.verify_sigmas && s > worst_sigmas) worst = i, worst_sigmas = s;
    }
    if (worst < 0) return dropped;
    at[worst]->live = false;
    ++dropped;
    ++status_.rejected;
  }
}

bool Repeater::stuck(const VelocityCommand& cmd, double t_s) {
  // Samples older than the window fall out of the ring.
  const std::size_t cap = motion_.size();
  MotionSample now;
  now.t_s = t_s;
  now.commanded_m = commanded_m_;
  now.at = {odo_.x_m, odo_.y_m};
  motion_[(motion_head_ + motion_count_) % cap] = now;
  if (motion_count_ < cap) ++motion_count_;
  else motion_head_ = (motion_head_ + 1) % cap;
  while (motion_count_ > 1 && t_s - motion_[motion_head_].t_s > config_.stuck_window_s)
    motion_head_ = (motion_head_ + 1) % cap, --motion_count_;
  last_trans_mps_ = cmd.hold ? 0.0 : cmd.trans_mps;
  const MotionSample& old = motion_[motion_head_];
  if (t_s - old.t_s < 0.9 * config_.stuck_window_s) return false;
  const double commanded = now.commanded_m - old.commanded_m;
  // The path the odometry drove, not its net displacement: reversing and
  // going forward again ends near where it began while the base moved all
  // along (the demo's mail-room repeat reversed 30 cm and was stopped as
  // stuck, H2).
  double moved = 0.0;
  for (std::size_t i = 1; i < motion_count_; ++i)
    moved += cv::norm(motion_[(motion_head_ + i) % cap].at - motion_[(motion_head_ + i - 1) % cap].at);
  return commanded > config_.stuck_min_m && moved < config_.stuck_fraction * commanded;
}

bool Repeater::servoable(const std::vector<uint32_t>& ids) {
  Scene& s = servo_scene_;
  s.markers.clear();
  for (const auto& t : tracks_)
    if (t.live && contains(ids, t.id)) {
      Marker& m = s.markers.emplace_back();
      m.id = t.id;
      m.state.position = t.pos;
      m.state.tracked = true;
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
  // Never past the capacity reserved at construction: the tracking loop
  // must not allocate once warm. The count says how many were not kept.
  if (events_.size() < events_.capacity()) events_.push_back(e);
  else ++status_.events_dropped;
  if (ok) ++status_.handoffs;
  else ++status_.handoff_failures;
}

double Repeater::odometry_apart(std::size_t step) const {
  const auto& k = scene_at(step);
  // Once enough views placed the trail frame for the key scene's sequence
  // (the off-trail hold's trust), it says where the robot is: a via-point
  // is passed at a coarse tolerance, so the robot may have stood decimetres
  // and degrees off the key scene where reached_odo_ was taken.
  cv::Point2d framed;
  if (frame_.by_view && frame_.turn_count >= config_.frame_gap_min_views && taught_position(frame_, k.sequence, framed))
    return cv::norm(framed - cv::Point2d(k.pose.x_m, k.pose.y_m));
  const Leg& L = schedule_.legs[leg_];
  const std::size_t r = target_ > L.from ? std::min(target_, L.to) - 1 : L.from;
  const auto& reached = scene_at(r);
  const cv::Point2d driven(odo_.x_m - reached_odo_.x, odo_.y_m - reached_odo_.y);
  if (reached.sequence != k.sequence) return std::abs(path_.steps[step].metres - path_.steps[r].metres - cv::norm(driven));
  // This run's headings are the taught ones turned by the turret's
  // difference where the key scene was reached.
  const cv::Point2d at =
      cv::Point2d(reached.pose.x_m, reached.pose.y_m) + rotated(driven, reached.pose.turret_rad - reached_odo_.z);
  return cv::norm(at - cv::Point2d(k.pose.x_m, k.pose.y_m));
}

bool Repeater::plausible(std::size_t next, double t_s, bool while_moving) {
  const Leg& N = schedule_.legs[next];
  const double apart = odometry_apart(N.from);
  if (apart <= config_.refind_max_apart_m) return true;
  const uint32_t k = scene_at(N.from).id;
  // One refusal per set in a row, however many frames find it again; the
  // set refused last is kept apart from the log, which may be full.
  const bool again = refused_leg_ == next && refused_key_scene_ == k;
  refused_leg_ = next;
  refused_key_scene_ = k;
  if (!again) ++status_.sets_refused;
  if (!again && refusals_.size() < refusals_.capacity()) {
    RefusedSet r;
    r.t_s = t_s;
    r.leg = next;
    r.key_scene = k;
    r.while_moving = while_moving;
    r.apart_m = apart;
    r.why = "its key scene is further from where the odometry puts the robot than refind_max_apart_m";
    refusals_.push_back(r);
  }
  if (!while_moving)
    status_.reason = "the next marker set found, refused: its key scene is too far from where the odometry puts the robot";
  // Its finds are not trusted: dropped, or the next search would take them
  // as tracked.
  for (auto& t : tracks_)
    if (contains(N.markers, t.id) && !contains(schedule_.legs[leg_].markers, t.id)) t.live = t.wanted = false;
  return false;
}

void Repeater::fail(const char* reason) {
  mode_ = Mode::Done;
  status_.state = RepeatState::Failed;
  status_.reason = reason;
}

const Repeater::TrailFrame& Repeater::judged_frame() const {
  // A frame placed by fewer views than the gate needs is not judged: its
  // first view was taken whole (review H6 S20 #4).
  return !frame_.by_view || frame_.turn_count >= config_.frame_gap_min_views ? frame_ : start_frame_;
}

void Repeater::carry_across(const Leg& join) {
  const auto& a = scene_at(join.from);
  const auto& b = scene_at(join.to);
  const TrailFrame& judged = judged_frame();
  if (judged.sequence != a.sequence) return;
  // The two key scenes are one view: a taught point of a's sequence lies
  // where b's pose puts it from a's, and taught headings differ by b's
  // turret minus a's.
  const double rot = b.pose.turret_rad - a.pose.turret_rad;
  TrailFrame c;
  c.sequence = b.sequence;
  c.odo = judged.odo;
  c.taught = placed({b.pose.x_m, b.pose.y_m}, {a.pose.x_m, a.pose.y_m}, rot, judged.taught);
  c.turn = wrap(judged.turn - rot);
  frame_ = start_frame_ = c;
}

void Repeater::begin_leg(std::size_t i, double t_s, bool while_moving) {
  // The joins a handoff jumped over (next_servo_leg passes them).
  for (std::size_t j = i == 0 ? 0 : leg_ + 1; j < i; ++j)
    if (schedule_.legs[j].kind == Leg::Join) carry_across(schedule_.legs[j]);
  // A join only says the two key scenes are one view: go on to the next leg,
  // whose markers are sought at their positions in the equivalent scene.
  while (i < schedule_.legs.size() && schedule_.legs[i].kind == Leg::Join) {
    handoff_after_ = Leg::Join;
    carry_across(schedule_.legs[i]);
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
  anchoring_ = false;
  const Leg& L = schedule_.legs[i];
  mode_since_s_ = t_s;
  law_.reset();
  if (L.kind == Leg::Gap) {
    // The robot stands at the gap's first key scene: blocked mode's
    // look-ahead (stuck in the gap) judges the next set by the odometry
    // from here (odometry_apart), not from where the last leg began.
    reached_odo_ = {odo_.x_m, odo_.y_m, odo_.turret_rad};
    target_ = L.to;
    begin_replay(config_.gap_max_m, reached_odo_, t_s, L.from);
    return;
  }
  // The view's offset from the key scene the new set starts at, while the
  // old set still says it (a handoff or a join: the same view).
  acquire_base_ = {};
  if (status_.target != 0 && handoff_after_ != Leg::Gap)
    if (const auto* k = map_.key_scene(status_.target)) acquire_base_ = offset_from(*k);
  acquire_base_.known = false;  // a guess for the window's centre only
  acquire_turret_ = odo_.turret_rad;
  reached_odo_ = {odo_.x_m, odo_.y_m, odo_.turret_rad};
  turning_ = false;
  for (auto& t : tracks_)
    if (!contains(L.markers, t.id)) t.live = t.wanted = false;
    else t.wanted = true;
  // Markers carried from the last leg are checked with the new set as found
  // ones are: no check may have run on them (verify_leg).
  verify_leg(L);
  status_.tracked = static_cast<int>(
      std::count_if(tracks_.begin(), tracks_.end(), [](const Track& t) { return t.live && t.wanted; }));
  target_ = L.to > L.from ? L.from + 1 : L.from;
  status_.target = scene_at(target_).id;
  handoff_while_moving_ = while_moving;
  handoff_started_s_ = t_s;  // a set servoable at once waited 0 s, not since the last search
  if (servoable(L.markers)) {
    if (i > 0) record_handoff(t_s, true, while_moving ? "acquired while moving" : "acquired", status_.tracked);
    mode_ = Mode::Servo;
    status_.reason = "servoing";
  } else {
    mode_ = Mode::Acquire;
    handoff_failed_logged_ = false;
    status_.reason = "searching for the next marker set";
  }
}

void Repeater::begin_replay(double budget_m, cv::Point3d anchor, double t_s, std::size_t from_step) {
  const Leg& L = schedule_.legs[leg_];
  const double turret_rad = anchor.z;
  const cv::Point2d anchored_at(anchor.x, anchor.y);
  from_step = std::clamp(from_step, L.from, L.to);
  const auto& a = scene_at(from_step);
  // The gaps that end the path are placed by the trail frame once a view
  // has placed it: the robot may stand beside the key scene (a set at one
  // depth let it drift there) and nothing after them corrects it. Earlier
  // gaps stay anchored where the robot stands: the next set is sought
  // from there, and on corridor seed 2 placing them by the frame lost
  // the set after the gap at key scene 77.
  bool framed = only_gaps_after(schedule_, leg_) && frame_.by_view && frame_.sequence == a.sequence;
  // Nothing checks a framed end after the robot sets off, so a frame placed
  // by too few views, or one that puts the end further from the anchored end
  // than the drift a one-depth set allows, is not trusted (review H6 #2: one
  // wrong view moved the blind target by up to the whole gap bound). On
  // corridor's end the two differ by 2-16 cm.
  bool distrusted = false;
  if (framed) {
    const auto& e = scene_at(L.to);
    const cv::Point2d end(e.pose.x_m, e.pose.y_m), from_a(a.pose.x_m, a.pose.y_m);
    const cv::Point2d by_frame = placed(frame_.odo, frame_.taught, frame_.turn, end);
    const cv::Point2d anchored = placed(anchored_at, from_a, turret_rad - a.pose.turret_rad, end);
    const double apart = cv::norm(by_frame - anchored);
    if (frame_.turn_count < config_.frame_gap_min_views || apart > config_.frame_gap_max_apart_m) {
      framed = false;
      distrusted = true;
      ++status_.gaps_anchored;
      std::snprintf(gap_reason_, sizeof gap_reason_,
                    "replaying a final gap from where the robot stands: the trail frame (%d views) put its end %.2f m away",
                    frame_.turn_count, apart);
    }
  }
  const double turn = framed ? frame_.turn : turret_rad - a.pose.turret_rad;
  const cv::Point2d from = framed ? frame_.taught : cv::Point2d(a.pose.x_m, a.pose.y_m);
  const cv::Point2d to = framed ? frame_.odo : anchored_at;
  // The taught trail of every step of the leg after from_step, each to its key scene.
  gap_path_.clear();
  taught_points(from_step, L.to, [&](double x, double y, double turret) {
    const cv::Point2d p = placed(to, from, turn, cv::Point2d(x, y));
    gap_path_.emplace_back(p.x, p.y, turret + turn);
  });
  const auto& b = scene_at(L.to);
  gap_next_ = 0;
  gap_start_s_ = t_s;
  gap_driven_m_ = 0.0;
  gap_budget_m_ = budget_m;
  gap_last_ = {odo_.x_m, odo_.y_m};
  for (auto& t : tracks_) t.live = t.wanted = false;
  mode_ = Mode::Gap;
  status_.target = b.id;
  status_.reason = distrusted ? gap_reason_ : "replaying the taught odometry across a gap";
  handoff_after_ = Leg::Gap;
}

VelocityCommand Repeater::replay(double t_s) {
  VelocityCommand cmd;
  const cv::Point2d here(odo_.x_m, odo_.y_m);
  gap_driven_m_ += cv::norm(here - gap_last_);
  gap_last_ = here;
  if (t_s - gap_start_s_ > config_.gap_max_s || gap_driven_m_ > gap_budget_m_) {
    // With a set still to servo, it says where the robot is; without one the
    // goal is missed however near the base stopped, and "arrived" would lie.
    if (only_gaps_after(schedule_, leg_)) {
      // How far short, along the rest of the replayed trail, so the operator
      // knows whether the goal is beside the robot or metres on.
      double short_m = cv::norm(cv::Point2d(gap_path_[gap_next_].x, gap_path_[gap_next_].y) - here);
      for (std::size_t j = gap_next_ + 1; j < gap_path_.size(); ++j)
        short_m += cv::norm(cv::Point2d(gap_path_[j].x - gap_path_[j - 1].x, gap_path_[j].y - gap_path_[j - 1].y));
      const bool by_time = t_s - gap_start_s_ > config_.gap_max_s;
      std::snprintf(gap_reason_, sizeof gap_reason_, "the gap replay reached its %s bound (%.2f %s) %.2f m before the goal",
                    by_time ? "time" : "distance", by_time ? config_.gap_max_s : gap_budget_m_, by_time ? "s" : "m",
                    short_m);
      fail(gap_reason_);
      return cmd;
    }
    status_.gap_m += gap_driven_m_;
    blind_m_ += gap_driven_m_;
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
  const bool goal = leg_ + 1 == schedule_.legs.size();
  const double tolerance = last && goal ? config_.gap_goal_tolerance_m : config_.gap_tolerance_m;
  const double turret_tolerance = last && goal ? config_.gap_goal_turret_rad : 0.01;
  if (last && dist < tolerance && std::abs(turret_err) < turret_tolerance) {
    status_.gap_m += gap_driven_m_;
    blind_m_ += gap_driven_m_;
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
  cmd.trans_mps = dist < tolerance ? 0.0 : v * std::max(0.0, (std::cos(delta) - cm) / (1.0 - cm));
  cmd.steer_radps = dist < tolerance ? 0.0 : std::clamp(3.0 * delta, -lim.max_steer_radps, lim.max_steer_radps);
  cmd.turret_radps = std::clamp(1.5 * turret_err, -lim.max_turret_radps, lim.max_turret_radps);
  return cmd;
}

void Repeater::place_frame(const ServoSolution& s, const mapstore::KeyScene& K, bool range_only) {
  // The solution's displacement from the target, undamped off a turn on the
  // spot (the caller's condition): camera = -gain x (sideways, forward, yaw).
  const double gain = config_.servo.gain;
  const double d = camera_.mount_forward_m;
  const double th = K.pose.turret_rad;
  const double tx = -s.camera.v_x / gain, tz = -s.camera.v_z / gain;
  const double now = th + s.camera.omega_y / gain;  // the camera's heading in the taught frame
  const cv::Point2d ahead(std::cos(th), std::sin(th)), right(std::sin(th), -std::cos(th));
  const cv::Point2d camera = cv::Point2d(K.pose.x_m, K.pose.y_m) + d * ahead + tx * right + tz * ahead;
  const cv::Point2d seen = camera - d * cv::Point2d(std::cos(now), std::sin(now));
  const cv::Point2d odo(odo_.x_m, odo_.y_m);
  if (frame_.sequence != K.sequence) {
    if (range_only) return;
    frame_ = {};
    frame_.sequence = K.sequence;
    frame_.turn = wrap(odo_.turret_rad - now);
  }
  cv::Point2d carried;
  const bool blend = frame_.by_view && taught_position(K.sequence, carried);
  if (range_only) {
    // An ill-conditioned set: its distance along the key scene's axis only
    // (frame_range_max_condition), and only into a frame many views placed.
    if (!blend || frame_.turn_count < config_.frame_gap_min_views) return;
    // Its heading disagreeing with the frame's turn is the sideways step
    // read as a turn, and then its distance is off too: at corridor's key
    // scene 78, seed 14, the robot 17 cm aside and 3.4 degrees turned, such
    // views (3.2-3.6 degrees from the frame) put it 1 cm short of the key
    // scene while it stood 2 cm past, and dragged a frame right within
    // 0.4 cm to 3.3 cm behind: the final gap ended 3.96 cm long (1.33 cm
    // refusing them).
    if (std::abs(wrap(odo_.turret_rad - now - frame_.turn)) > config_.frame_max_innovation_rad) {
      ++status_.frame_views_refused;
      return;
    }
    const double along = (seen - carried).dot(ahead);
    if (std::abs(along) > config_.frame_max_innovation_m) return;
    frame_.taught = carried + config_.frame_blend * along * ahead;
    frame_.odo = odo;
    ++status_.frame_views;
    return;
  }
  // A view far from where the frame's many views and the odometry put the
  // robot is more likely a tracker locked beside its marker (its corners
  // moved together pass the solution's outlier test: 20 px read as 0.2 m
  // and 4 degrees) than the robot: refused, unless views keep saying so,
  // when the frame rather than the view is wrong (review H6 S20 #1). On
  // corridor the natural innovation stays under 0.15 m, the turn 0.3 deg.
  if (blend && frame_.turn_count >= config_.frame_gap_min_views) {
    const double turn_off = std::abs(wrap(odo_.turret_rad - now - frame_.turn));
    if ((cv::norm(seen - carried) > config_.frame_max_innovation_m || turn_off > config_.frame_max_innovation_rad) &&
        frame_.refused_in_row < config_.frame_max_refused_in_row) {
      ++frame_.refused_in_row;
      ++status_.frame_views_refused;
      return;
    }
  }
  frame_.refused_in_row = 0;
  frame_.taught = blend ? carried + config_.frame_blend * (seen - carried) : seen;
  frame_.odo = odo;
  frame_.by_view = true;
  // The turn: the median of the recent views' (relative to the current
  // one, so a wrap at pi does not split them).
  auto& r = frame_.turns;
  r[static_cast<std::size_t>(frame_.turn_head)] = static_cast<float>(wrap(odo_.turret_rad - now - frame_.turn));
  frame_.turn_head = (frame_.turn_head + 1) % TrailFrame::kTurns;
  frame_.turn_count = std::min(frame_.turn_count + 1, TrailFrame::kTurns);
  std::array<float, TrailFrame::kTurns> sorted{};
  std::copy_n(r.begin(), frame_.turn_count, sorted.begin());
  const int n = frame_.turn_count;
  std::nth_element(sorted.begin(), sorted.begin() + n / 2, sorted.begin() + n);
  const double shift = sorted[static_cast<std::size_t>(n / 2)];
  frame_.turn = wrap(frame_.turn + shift);
  for (int i = 0; i < n; ++i) r[static_cast<std::size_t>(i)] = static_cast<float>(r[static_cast<std::size_t>(i)] - shift);
  ++status_.frame_views;
  status_.frame_turn_rad = frame_.turn;
}

bool Repeater::taught_position(uint32_t sequence, cv::Point2d& at) const { return taught_position(frame_, sequence, at); }

bool Repeater::taught_position(const TrailFrame& f, uint32_t sequence, cv::Point2d& at) const {
  if (f.sequence == 0 || f.sequence != sequence) return false;
  at = f.taught + rotated(cv::Point2d(odo_.x_m, odo_.y_m) - f.odo, -f.turn);
  return true;
}

double Repeater::off_trail(const TrailFrame& f, std::size_t from, std::size_t around) const {
  const std::size_t last = path_.steps.size() - 1;
  // The trail from `from` (or further back) to just past `around`, reaching
  // at least trail_back_m back along the path: counted in key scenes (3
  // back), a turn on the spot's dozen key scenes at one spot, or a slow
  // stretch's dense ones, left only that spot in the window, and the base
  // short of it along the trail counted as off it (l_corner's corner, 0.13 m
  // where the base stood on the approach; 0.24 m 3 m further on).
  std::size_t lo = std::min(from, around > 3 ? around - 3 : 0);
  while (lo > 0 && path_.steps[around].metres - path_.steps[lo].metres < config_.trail_back_m) --lo;
  const std::size_t hi = std::min(last, around + 1);
  cv::Point2d p;
  if (!taught_position(f, scene_at(std::min(around, last)).sequence, p)) return -1.0;
  double best = -1.0;
  auto near = [&](double d) { best = best < 0 ? d : std::min(best, d); };
  auto pose_of = [&](std::size_t i) { return cv::Point2d(scene_at(i).pose.x_m, scene_at(i).pose.y_m); };
  if (scene_at(lo).sequence == f.sequence) near(cv::norm(p - pose_of(lo)));
  for (std::size_t i = lo + 1; i <= hi; ++i) {
    const PathStep& st = path_.steps[i];
    if (st.join || scene_at(i).sequence != f.sequence || scene_at(i - 1).sequence != f.sequence) continue;
    // The taught trail between the two key scenes, then on to the second.
    cv::Point2d a = pose_of(i - 1);
    const auto* seq = map_.sequence(st.sequence);
    if (seq != nullptr && st.edge < seq->trails.size())
      for (const auto& q : seq->trails[st.edge]) {
        const cv::Point2d b(q.x_m, q.y_m);
        near(to_segment(p, a, b));
        a = b;
      }
    near(to_segment(p, a, pose_of(i)));
  }
  return best;
}

VelocityCommand Repeater::servo(double t_s) {
  const Leg& L = schedule_.legs[leg_];
  const auto& K = scene_at(target_);
  const std::size_t last_step = path_.steps.size() - 1;
  const std::size_t next = next_servo_leg(leg_);
  const bool goal = target_ == last_step;
  // In the goal's final phase every marker of the goal key scene joins the
  // set, found only where the predictor puts it: the leg's set is the one
  // that lasts the whole leg (mostly far markers, which barely show a
  // forward error), the near ones pin the last centimetres.
  const bool whole_goal = goal && config_.goal_all_markers && final_phase_since_s_ >= 0;
  const std::vector<uint32_t>& set = anchoring_ ? anchor_markers_ : whole_goal ? goal_markers_ : L.markers;
  points_.clear();
  int tracked = 0, unknown_depths = 0;
  for (const auto& t : tracks_) {
    if (!t.live || !contains(set, t.id)) continue;
    const auto* m = stored(K, t.id);
    if (m == nullptr) continue;
    ++tracked;
    const cv::Point2d now = camera_.level(cv::Point2d(t.pos));
    const cv::Point2d at_goal = camera_.level(cv::Point2d(centre_of(*m)));
    const bool known = m->depth.known && m->depth.depth_m > 0;
    const double z = known ? m->depth.depth_m : config_.default_depth_m;
    const double var = known ? m->depth.depth_var : config_.default_depth_var;
    unknown_depths += !known;
    points_.push_back({now.x, now.y, at_goal.x, at_goal.y, z, servo_weight(z, var, t.residual_px), t.id, known});
  }
  status_.tracked = tracked;
  if (!servoable(set) && anchoring_) {
    // Back to searching for the leg's set, the handoff still under way.
    anchoring_ = false;
    mode_ = Mode::Acquire;
    status_.reason = "searching for the next marker set";
    return {};
  }
  if (!servoable(set)) {
    mode_ = Mode::Blocked;
    mode_since_s_ = t_s;
    status_.reason = "markers lost: stopped, searching";
    return {};
  }
  const bool at_leg_end = !anchoring_ && target_ == L.to;
  const bool final_target = at_leg_end;  // a handoff while moving usually comes first
  const std::size_t from = target_ > 0 ? target_ - 1 : 0;
  // A handoff point needs the next set in view, not the goal's precision;
  // the goal gets the fine tolerance, loosened only after a long final phase
  // (markers disagreeing by more than the fine tolerance: said in reason).
  double tolerance = goal ? 0.0 : config_.handoff_tolerance_px;
  const bool settling = goal && final_phase_since_s_ >= 0 && t_s - final_phase_since_s_ > config_.goal_settle_s;
  if (settling) tolerance = config_.goal_loose_px;
  const bool on_the_spot =
      target_ > from && path_.steps[target_].metres - path_.steps[from].metres < config_.on_the_spot_m;
  // A place marked where the robot stopped is on the spot too (the mark's
  // key scene a centimetre after the last), its markers with their depths:
  // TaughtMotion::mark_at_goal, the whole law while the set is
  // well-conditioned and not cut to three (servo_law.cpp says why). Traced
  // against the truth at corridor's lab-door, the base did not coast past
  // the spot: it came upon the goal at 0.38 m/s 15 cm short and braked (the
  // driver's 0.76 m/s^2) to a 2 cm/s creep 3-5 cm short, where the guarded
  // law stopped it.
  const TaughtMotion motion = taught_motion(on_the_spot, goal && final_target, unknown_depths == 0);
  // At the goal of a turn on the spot whose markers lack depths the law
  // stops translating once the base moves away from the taught spot by the
  // odometry (the trail frame). Not with every depth known: at corridor's
  // kitchen, seed 2, the frame, 5 cm off along the corridor, put the base 2
  // cm past the spot while it was still 1.8 cm short.
  cv::Point2d at;
  const double spot_off = motion == TaughtMotion::turn_at_goal && taught_position(K.sequence, at)
                              ? cv::norm(at - cv::Point2d(K.pose.x_m, K.pose.y_m))
                              : -1.0;
  const ServoOutput out = law_.step(points_, {odo_.steer_rad, odo_.turret_rad}, final_target,
                                    speed_bound(from, target_), tolerance, motion, spot_off);
  if (goal && final_phase_since_s_ < 0 && out.solution.ok && out.solution.motion_px < config_.servo.final_phase_px)
    final_phase_since_s_ = t_s;
  status_.pixel_error = out.solution.rms_px;
  status_.condition = out.solution.condition;
  if (out.solution.ok && !on_the_spot && unknown_depths == 0 && out.solution.outliers == 0 &&
      out.solution.condition <= config_.frame_range_max_condition)
    place_frame(out.solution, K, out.solution.condition > config_.frame_max_condition);
  if (!out.solution.ok) {
    mode_ = Mode::Blocked;
    mode_since_s_ = t_s;
    status_.reason = out.solution.failure;
    return {};
  }
  // A target passed or reached: the view has corrected the robot, so the
  // open-loop budget starts again. Entering Servo alone does not (review H6
  // #15): a set servoable for one frame would chain blind replays.
  if (out.passed || out.reached) blind_m_ = 0.0;
  if (anchoring_ && out.passed) {
    // At the leg's first key scene: its set is sought again from there.
    anchoring_ = false;
    reached_odo_ = {odo_.x_m, odo_.y_m, odo_.turret_rad};
    target_ = L.to > L.from ? L.from + 1 : L.from;
    status_.target = scene_at(target_).id;
    law_.reset();
    mode_ = Mode::Acquire;
    status_.reason = "searching for the next marker set";
    return {};
  }
  if (!at_leg_end && out.passed) {
    status_.key_scene = K.id;
    reached_odo_ = {odo_.x_m, odo_.y_m, odo_.turret_rad};
    ++target_;
    status_.target = scene_at(target_).id;
    law_.reset();
    return out.command;
  }
  if (tracked < static_cast<int>(set.size()) && t_s - last_search_s_ >= config_.reacquire_period_s) {
    // Lost markers of the set, sought again where the others say they are.
    last_search_s_ = t_s;
    acquire(set, K, offset_from(K), whole_goal);
    verify(set, K);
  }
  if (at_leg_end && next < schedule_.legs.size() && out.solution.rms_px < config_.handoff_start_px) {
    // Acquire the next set while still moving.
    const Leg& N = schedule_.legs[next];
    const ViewShift p = offset_from(K);
    acquire(N.markers, scene_at(N.from), p);
    verify_leg(N);
    if (servoable(N.markers) && plausible(next, t_s, true)) {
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
      status_.heading_only = out.turned_only;
      status_.reason = out.turned_only ? "at the goal, turned to only: translating there moved the base off or the error up"
                       : settling      ? "at the goal, within the loose tolerance"
                                       : "at the goal";
      return {};
    }
    handoff_after_ = Leg::Servo;
    begin_leg(leg_ + 1, t_s, false);
    return {};
  }
  return out.command;
}

void Repeater::predictor_input(PredictorInput& in) const {
  in = PredictorInput{};
  if (mode_ == Mode::Idle || mode_ == Mode::Done) return;
  // The odometry on every frame, a gap's too: the predictor carries its last
  // fix by it to the key scene after the gap.
  in.frame_seq = frame_seq_;
  in.odometry_known = true;
  in.odo_x_m = odo_.x_m;
  in.odo_y_m = odo_.y_m;
  in.odo_turret_rad = odo_.turret_rad;
  if (mode_ == Mode::Gap) return;
  // While acquiring, the markers are sought in the leg's first key scene;
  // otherwise in the target (a handoff's next set starts there).
  const uint32_t id = mode_ == Mode::Acquire ? scene_at(schedule_.legs[leg_].from).id : scene_at(target_).id;
  const mapstore::KeyScene* k = map_.key_scene(id);
  if (k == nullptr) return;
  in.key_scene = k->id;
  in.key_sequence = k->sequence;
  in.key_x_m = k->pose.x_m;
  in.key_y_m = k->pose.y_m;
  in.key_turret_rad = k->pose.turret_rad;
  for (const mapstore::Marker& m : k->markers) {
    if (in.count == PredictorInput::kMax) break;
    const cv::Point2d key = camera_.level(cv::Point2d(centre_of(m)));
    const int i = in.count++;
    in.id[i] = m.id;
    in.key_u[i] = static_cast<float>(key.x);
    in.key_v[i] = static_cast<float>(key.y);
    in.depth_known[i] = m.depth.known;
    in.depth_m[i] = m.depth.depth_m;
    in.depth_var[i] = m.depth.depth_var;
    in.height_m[i] = m.depth.height_m;
    in.height_var[i] = m.depth.height_var;
    for (const auto& t : tracks_) {
      if (!t.live || t.id != m.id) continue;
      const cv::Point2d l = camera_.level(cv::Point2d(t.pos));
      if (!std::isfinite(l.x + l.y)) break;
      in.seen[i] = true;
      in.u[i] = static_cast<float>(l.x);
      in.v[i] = static_cast<float>(l.y);
      break;
    }
  }
}

RepeatOutput Repeater::step(const cv::Mat& grey, uint64_t frame_seq, const OdometrySample& odometry, double t_s,
                            const MarkerPredictions* predictions) {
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
  frame_seq_ = frame_seq;
  commanded_m_ += std::abs(last_trans_mps_) * dt;
  // A prediction is used while fresh and located; predicted_window() checks
  // it names the key scene searched. One carried by odometry alone (after a
  // gap) serves a handoff's acquisition only, until it has waited its
  // timeout: the robot stands still, so a window that missed would miss for
  // good; and while blocked the held windows know better.
  predictions_ = nullptr;
  if (predictions != nullptr && predictions->key_scene != 0 && predictions->failure == 0 &&
      predictions->based_on_frame_seq <= frame_seq &&
      frame_seq - predictions->based_on_frame_seq <= static_cast<uint64_t>(std::max(0, config_.predict_max_age_frames)) &&
      (!predictions->by_odometry || (mode_ == Mode::Acquire && t_s - handoff_started_s_ <= config_.handoff_timeout_s)))
    predictions_ = predictions;
  pyramid_.build(grey, config_.tracker.levels);
  float mx[64], my[64];
  int moved = 0;
  for (auto& t : tracks_) {
    if (!t.live) {
      t.prev_live = false;
      continue;
    }
    const SsdTrackResult r = t.tracker.track(pyramid_);
    if (!r.ok) {
      t.live = t.prev_live = false;
      continue;
    }
    t.prev_pos = t.pos;
    t.pos = r.centre;
    if (mode_ == Mode::Servo) {
      t.held = true;
      t.held_pos = t.pos;
      t.held_odo = {odo_.x_m, odo_.y_m, odo_.turret_rad};
    }
    if (t.prev_live && moved < 64) mx[moved] = t.pos.x - t.prev_pos.x, my[moved++] = t.pos.y - t.prev_pos.y;
    t.prev_live = true;
    t.residual_px = 0.2f + 10.0f * std::max(0.0f, 1.0f - r.ncc);
  }
  frame_motion_ = {0, 0};
  if (moved > 0) {
    std::nth_element(mx, mx + moved / 2, mx + moved);
    std::nth_element(my, my + moved / 2, my + moved);
    frame_motion_ = {mx[moved / 2], my[moved / 2]};
  }
  if (pending_handoff_) {
    pending_handoff_ = false;
    // Until a view places it: the robot where the traversal begins.
    const auto& k0 = scene_at(0);
    frame_ = {};
    frame_.sequence = k0.sequence;
    frame_.odo = {odo_.x_m, odo_.y_m};
    frame_.taught = {k0.pose.x_m, k0.pose.y_m};
    frame_.turn = wrap(odo_.turret_rad - k0.pose.turret_rad);
    start_frame_ = frame_;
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
      ViewShift p = offset_from(k);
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
      int n = acquire(L.markers, k, p);
      n -= verify_leg(L);
      status_.tracked = n;
      if (servoable(L.markers)) {
        if (leg_ > 0) record_handoff(t_s, true, "acquired after stopping", n);
        mode_ = Mode::Servo;
        status_.reason = "servoing";
        break;
      }
      if (config_.anchor_on_all_markers && n > 0) {
        // Part of the set found but not enough to servo on (the robot is off
        // the taught path, after a gap): converge on the leg's first key
        // scene by all of its markers, then seek the set again from there.
        anchor_markers_.clear();
        for (const auto& m : k.markers)
          if (m.kind == mapstore::MarkerKind::SsdPatch && m.patch.side > 0) anchor_markers_.push_back(m.id);
        std::sort(anchor_markers_.begin(), anchor_markers_.end());
        acquire(anchor_markers_, k, offset_from(k));
        verify(anchor_markers_, k);
        if (servoable(anchor_markers_)) {
          anchoring_ = true;
          ++status_.anchors;
          target_ = L.from;
          status_.target = k.id;
          law_.reset();
          mode_ = Mode::Servo;
          status_.reason = "converging on the leg's first key scene by all its markers";
          break;
        }
      }
      // Not found while stopped: the leg's taught odometry is replayed to its
      // last key scene, where the next set is sought, while the open-loop
      // driving since a view last corrected the robot (blind_m_) stays within
      // the gap bound. The first leg (the start is not known) and the goal's
      // are never replayed.
      const double leg_m = path_.steps[L.to].metres - path_.steps[L.from].metres;
      const bool replayable = leg_ > 0 && leg_ + 1 < schedule_.legs.size() && L.to > L.from &&
                              blind_m_ + leg_m <= config_.gap_max_m;
      if (waited > config_.handoff_timeout_s && !handoff_failed_logged_) {
        handoff_failed_logged_ = true;
        if (leg_ > 0)
          record_handoff(t_s, false, replayable ? "next marker set not found in time: its leg replayed by odometry"
                                                : "next marker set not found in time", n);
      }
      if (waited > config_.handoff_timeout_s && replayable) {
        // The turret as the leg began: the search may since have turned it
        // towards predictions its set never confirmed (review H6 #15).
        begin_replay(config_.gap_max_m - blind_m_, {odo_.x_m, odo_.y_m, acquire_turret_}, t_s, L.from);
        status_.reason = "next marker set not found: replaying its leg's taught odometry";
        break;
      }
      if (waited > config_.max_blocked_s) fail("no valid marker set found");
      break;
    }
    case Mode::Blocked: {
      // Off the taught trail: held until stopped, or failed.
      if (off_trail_hold_) {
        status_.reason = off_trail_reason_;
        if (t_s - mode_since_s_ > config_.max_blocked_s) fail("off the taught trail for too long");
        break;
      }
      // Stopped for being stuck: nothing may start the robot again before
      // the hold is over, not even the next leg's markers coming into view.
      if (t_s < stuck_until_s_) {
        status_.reason = "commanded to move but the odometry does not: stopped";
        break;
      }
      const Leg& L = schedule_.legs[leg_];
      const auto& k = scene_at(target_);
      if (t_s - last_search_s_ >= config_.reacquire_period_s) {
        last_search_s_ = t_s;
        ViewShift p = offset_from(k);
        if (t_s - mode_since_s_ > config_.handoff_timeout_s) p.known = false;
        status_.tracked = acquire(L.markers, k, p);
        // The next set may be in view where this one no longer is.
        const std::size_t next = next_servo_leg(leg_);
        if (!servoable(L.markers) && next < schedule_.legs.size()) {
          const Leg& N = schedule_.legs[next];
          const auto& kn = scene_at(N.from);
          ViewShift q = offset_from(kn);
          if (t_s - mode_since_s_ > config_.handoff_timeout_s) q.known = false;
          acquire(N.markers, kn, q);
          verify_leg(N);
          if (servoable(N.markers) && plausible(next, t_s, false)) {
            handoff_after_ = Leg::Servo;
            begin_leg(next, t_s, false);
            break;
          }
        }
      }
      // A set re-found with few markers is checked before moving on it.
      if (servoable(L.markers)) verify(L.markers, k);
      if (servoable(L.markers)) {
        mode_ = Mode::Servo;
        status_.reason = "servoing";
        law_.reset();
        break;
      }
      // Still lost after the handoff timeout (a marker of a small set left
      // the view or no longer matches: building_loop's leg 105 at key scene
      // 181 kept 3 of 4 in a line, stood 30 s and failed): the rest of the
      // leg is replayed by its taught odometry from the key scene last
      // reached, anchored where the robot stood there, within the open-loop
      // bound, as a leg whose set is not found is; never the goal's, nor a
      // gap stopped as stuck (it has no set to lose).
      const std::size_t last_reached = target_ > L.from ? std::min(target_, L.to) - 1 : L.from;
      const double rest_m = path_.steps[L.to].metres - path_.steps[last_reached].metres;
      if (t_s - mode_since_s_ > config_.handoff_timeout_s && L.kind == Leg::Servo && leg_ + 1 < schedule_.legs.size() &&
          L.to > last_reached && blind_m_ + rest_m <= config_.gap_max_m) {
        begin_replay(config_.gap_max_m - blind_m_, reached_odo_, t_s, last_reached);
        // The robot drove on from there before the set was lost: the replay
        // joins the trail towards the target where the robot stands (the
        // nearest point, or the one after it when the robot is past it)
        // instead of driving that stretch again (review #1).
        std::size_t first = 0;
        taught_points(last_reached, last_reached + 1, [&first](double, double, double) { ++first; });
        const cv::Point2d here(odo_.x_m, odo_.y_m);
        auto at = [&](std::size_t j) { return cv::Point2d(gap_path_[j].x, gap_path_[j].y); };
        std::size_t join = 0;
        for (std::size_t j = 1; j < first && j < gap_path_.size(); ++j)
          if (cv::norm(at(j) - here) < cv::norm(at(join) - here)) join = j;
        if (join + 1 < gap_path_.size() && (here - at(join)).dot(at(join + 1) - at(join)) > 0) ++join;
        gap_next_ = join;
        status_.reason = "markers lost: replaying the rest of the leg's taught odometry";
        ++status_.leg_replays;
        break;
      }
      if (t_s - mode_since_s_ > config_.max_blocked_s) fail("markers lost for too long");
      break;
    }
    case Mode::Idle:
    case Mode::Done: break;
  }
  // Driving: how far the odometry is from the taught trail.
  if (mode_ == Mode::Servo || mode_ == Mode::Gap) {
    const Leg& L = schedule_.legs[leg_];
    const TrailFrame& judged = judged_frame();
    const double off = mode_ == Mode::Gap ? off_trail(judged, L.from, L.to) : off_trail(judged, target_, target_);
    status_.off_trail_m = std::max(0.0, off);
    status_.max_off_trail_m = std::max(status_.max_off_trail_m, status_.off_trail_m);
    if (config_.max_off_trail_m > 0 && off >= 0 && off <= config_.max_off_trail_m) {
      // The braking margin: no faster than the base can stop from within
      // the room left to the bound, a frame's travel (dt) before the stop
      // comes included; the floor still lets it reach the hold. Unbraked,
      // the base coasted 0.14-0.18 m past where the hold fired, from about
      // 0.45 m/s (review H6 #7). Turret and translation are scaled together
      // so the camera keeps the direction the law asked.
      const double a = config_.servo.limits.max_trans_accel, room = config_.max_off_trail_m - off;
      const double v_stop =
          a > 0 ? std::max(config_.min_speed_mps, a * (std::sqrt(dt * dt + 2.0 * room / a) - dt)) : config_.min_speed_mps;
      if (std::abs(cmd.trans_mps) > v_stop) {
        const double k = v_stop / std::abs(cmd.trans_mps);
        cmd.trans_mps *= k;
        cmd.turret_radps *= k;
      }
    } else if (config_.max_off_trail_m > 0 && off > config_.max_off_trail_m) {
      off_trail_hold_ = true;
      mode_ = Mode::Blocked;
      mode_since_s_ = t_s;
      std::snprintf(off_trail_reason_, sizeof off_trail_reason_,
                    "off the taught trail: %.2f m by the odometry (over %.2f m): stopped", off, config_.max_off_trail_m);
      status_.reason = off_trail_reason_;
    }
  }
  // Open-loop replay across a gap drives too: a wall there is as real.
  if ((mode_ == Mode::Servo || mode_ == Mode::Gap) && stuck(cmd, t_s)) {
    ++status_.stuck;
    if (status_.stuck >= config_.stuck_max_times) {
      fail("commanded to move but the odometry does not");
    } else {
      mode_ = Mode::Blocked;
      mode_since_s_ = t_s;
      stuck_until_s_ = t_s + config_.stuck_hold_s;
      status_.reason = "commanded to move but the odometry does not: stopped";
    }
    motion_head_ = motion_count_ = 0;
  } else if (mode_ != Mode::Servo) {
    last_trans_mps_ = mode_ == Mode::Gap ? cmd.trans_mps : 0.0;
  }
  const bool stopped = mode_ == Mode::Blocked || (mode_ == Mode::Acquire && !turning_);
  if (stopped) status_.blocked_s += dt;
  if (status_.state == RepeatState::Repeating || status_.state == RepeatState::Blocked)
    status_.state = stopped ? RepeatState::Blocked : RepeatState::Repeating;
  if (mode_ == Mode::Done || stopped) cmd = {};
  cmd.frame_seq = frame_seq;
  out.command = cmd;
  grey_ = nullptr;
  predictions_ = nullptr;
  return out;
}

}  // namespace pipeline
