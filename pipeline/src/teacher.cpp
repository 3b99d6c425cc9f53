// Teaching: the scene-change rule with hysteresis, the Figure 1 map builder,
// and the conversion of markers to the stored form (see pipeline/teacher.hpp).
#include "pipeline/teacher.hpp"

#include "map_store/thumbnail.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cassert>
#include <cfloat>
#include <cmath>
#include <ctime>

namespace pipeline {

using mapstore::Reason;

// ---------------------------------------------------------------- selector

namespace {

// The mean of each output pixel's source box (cv::resize's INTER_AREA for
// whole ratios), without the buffers resize allocates per call.
void shrink(const cv::Mat& grey, cv::Mat& out) {
  CV_Assert(grey.type() == CV_8UC1 && out.type() == CV_8UC1);
  for (int y = 0; y < out.rows; ++y) {
    const int y0 = y * grey.rows / out.rows, y1 = std::max(y0 + 1, (y + 1) * grey.rows / out.rows);
    uchar* o = out.ptr<uchar>(y);
    for (int x = 0; x < out.cols; ++x) {
      const int x0 = x * grey.cols / out.cols, x1 = std::max(x0 + 1, (x + 1) * grey.cols / out.cols);
      unsigned sum = 0;
      for (int yy = y0; yy < y1; ++yy) {
        const uchar* p = grey.ptr<uchar>(yy);
        for (int xx = x0; xx < x1; ++xx) sum += p[xx];
      }
      const auto n = static_cast<unsigned>((y1 - y0) * (x1 - x0));
      o[x] = static_cast<uchar>((sum + n / 2) / n);
    }
  }
}

}  // namespace

KeySceneSelector::KeySceneSelector(const TeachConfig& config) : config_(config) {
  assert(config_.appear_frames >= 1 && config_.disappear_frames >= 1);
  follows_.reserve(config_.max_markers);
  history_.resize(static_cast<std::size_t>(config_.disappear_frames) + 1);
  for (auto& v : history_) {
    v.scene.markers.reserve(config_.max_markers);
    v.file.reserve(64);
    v.thumbnail.create(config_.thumbnail_height, config_.thumbnail_width, CV_8UC1);
  }
}

void KeySceneSelector::reset() {
  follows_.clear();
  for (auto& v : history_) {
    v.scene.markers.clear();
    v.frame_seq = 0;
  }
  frames_ = 0;
  last_emitted_frame_ = 0;
}

const ViewedScene& KeySceneSelector::back(int frames) const {
  const std::size_t n = history_.size();
  return history_[(head_ + n - static_cast<std::size_t>(frames) % n) % n];
}

const ViewedScene& KeySceneSelector::current() const { return back(0); }

std::span<const KeySceneSelector::Change> KeySceneSelector::step(const Scene& tracked, const TeachFrame& frame) {
  for (auto& f : follows_) f.seen = false;
  for (const auto& m : tracked.markers) {
    if (!m.state.tracked) continue;
    auto it = std::find_if(follows_.begin(), follows_.end(), [&m](const Follow& f) { return f.id == m.id; });
    if (it == follows_.end()) {
      if (follows_.size() == config_.max_markers) continue;
      follows_.push_back(Follow{m.id});
      it = follows_.end() - 1;
    }
    it->seen = true;
    ++it->run;
    it->lost = 0;
  }
  bool appeared = false, disappeared = false;
  for (std::size_t i = 0; i < follows_.size();) {
    Follow& f = follows_[i];
    if (!f.seen) {
      f.run = 0;
      ++f.lost;
      // An unconfirmed marker that drops out was flicker: forget it at once.
      if (!f.confirmed || f.lost >= config_.disappear_frames) {
        disappeared |= f.confirmed;
        f = follows_.back();
        follows_.pop_back();
        continue;
      }
    } else if (!f.confirmed && f.run >= config_.appear_frames) {
      f.confirmed = true;
      appeared = true;
    }
    ++i;
  }

  head_ = (head_ + 1) % history_.size();
  ++frames_;
  ViewedScene& v = history_[head_];
  v.scene.markers.clear();
  for (const auto& m : tracked.markers) {
    if (!m.state.tracked) continue;
    const auto it = std::find_if(follows_.begin(), follows_.end(), [&m](const Follow& f) { return f.id == m.id; });
    if (it != follows_.end() && it->confirmed) v.scene.markers.push_back(m);
  }
  v.scene.frame_seq = frame.seq;
  v.frame_seq = frame.seq;
  v.stamp_s = frame.stamp_s;
  v.file.assign(frame.file);
  v.pose = frame.pose;
  if (frame.grey != nullptr && !frame.grey->empty())
    shrink(*frame.grey, v.thumbnail);
  else
    v.thumbnail.setTo(0);

  // Frames are numbered from 1; a scene is recorded once, and never one
  // older than the last recorded (the sequence only moves forward).
  std::size_t n = 0;
  if (disappeared) {
    const uint64_t held = frames_ - static_cast<uint64_t>(config_.disappear_frames);
    if (held > last_emitted_frame_) {
      changes_[n++] = {Reason::Disappeared, &back(config_.disappear_frames)};
      last_emitted_frame_ = held;
    }
  }
  if (appeared && frames_ > last_emitted_frame_) {
    changes_[n++] = {Reason::Appeared, &v};
    last_emitted_frame_ = frames_;
  }
  return {changes_.data(), n};
}

// ---------------------------------------------------------------- builder

MapBuilder::MapBuilder(mapstore::Map& map, MapEditSink* sink, const TeachConfig& config, SceneMatcher matcher)
    : map_(map), sink_(sink), config_(config), matcher_(std::move(matcher)) {
  if (!matcher_) matcher_ = [](const Scene& a, const Scene& b) { return equivalent(a, b); };
  for (const auto& k : map_.key_scenes) {
    Scene s;
    s.frame_seq = k.frame.seq;
    for (const auto& m : k.markers) s.markers.push_back(from_stored(m));
    scenes_.push_back({k.id, std::move(s)});
    next_key_scene_ = std::max(next_key_scene_, k.id + 1);
  }
  for (const auto& s : map_.sequences) next_sequence_ = std::max(next_sequence_, s.id + 1);
  for (const auto& l : map_.locations) next_location_ = std::max(next_location_, l.id + 1);
  trail_.reserve(1024);
  reserve_storage();
  unmatched_.resize(kUnmatchedSlots);
  for (auto& [v, reason] : unmatched_) {
    v.scene.markers.reserve(config_.max_markers);
    v.file.reserve(64);
    v.thumbnail.create(config_.thumbnail_height, config_.thumbnail_width, CV_8UC1);
  }
  // A look-ahead meets a few key scenes per step; junctions add a few more.
  for (auto* list : {&candidates_, &step_, &next_, &successors_, &equivalents_}) list->reserve(64);
  through_.reserve(64);
  possible_.reserve(64);
}

namespace {

std::size_t per_key_scenes(double rate, std::size_t key_scenes) {
  return static_cast<std::size_t>(std::ceil(std::max(0.0, rate) * static_cast<double>(key_scenes)));
}

}  // namespace

void MapBuilder::reserve_storage() {
  const std::size_t n = config_.reserve_key_scenes;
  const std::size_t px = static_cast<std::size_t>(std::max(0, config_.thumbnail_width)) *
                         static_cast<std::size_t>(std::max(0, config_.thumbnail_height));
  const auto made = [](auto& pool, std::size_t count, std::size_t capacity) {
    pool.resize(count);
    for (auto& v : pool) v.reserve(capacity);
  };
  made(storage_.markers, n, config_.reserve_markers);
  made(storage_.scenes, n, config_.reserve_markers);
  made(storage_.thumbnails, n, px);
  // The codes at teaching's qualities are a fifth of the raw size or less
  // (439 B of 3,072 at 40 on the corridor, 789 at 75).
  made(storage_.coded, n, px / 2);
  made(storage_.trails, n, config_.reserve_trail_samples);
  const std::size_t templates = per_key_scenes(config_.reserve_new_patches, n);
  const std::size_t histograms = per_key_scenes(config_.reserve_new_colour_patches, n);
  storage_.templates.reserve(templates);
  for (std::size_t i = 0; i < templates; ++i)
    storage_.templates.push_back(mapstore::SharedBuffer<uint8_t>::reserved(config_.reserve_template_px));
  storage_.histograms.reserve(histograms);
  for (std::size_t i = 0; i < histograms; ++i)
    storage_.histograms.push_back(mapstore::SharedBuffer<float>::reserved(config_.reserve_histogram_bins));
}

namespace {

// One of the buffers made ahead, with room for `need` values; `spilled`
// when there was none left, or not room enough (it then allocates).
template <typename V>
V take(std::vector<V>& pool, std::size_t need, bool& spilled) {
  V v;
  if (!pool.empty()) {
    v = std::move(pool.back());
    pool.pop_back();
  }
  if (v.capacity() < need) spilled = true;
  return v;
}

}  // namespace

bool MapBuilder::has_marker(uint32_t marker) const {
  for (auto it = map_.key_scenes.rbegin(); it != map_.key_scenes.rend(); ++it)
    for (const auto& m : it->markers)
      if (m.id == marker) return true;
  return false;
}

const Scene* MapBuilder::scene_of(uint32_t key_scene) const {
  for (const auto& k : scenes_)
    if (k.id == key_scene) return &k.scene;
  return nullptr;
}

bool MapBuilder::recognisable(uint32_t key_scene) const {
  for (const auto& k : scenes_)
    if (k.id == key_scene) {
      if (k.recognisable < 0) k.recognisable = matcher_(k.scene, k.scene).equivalent ? 1 : 0;
      return k.recognisable == 1;
    }
  return false;
}

void MapBuilder::odometry(double t_s, const mapstore::Pose& pose) {
  if (!trail_.empty()) {
    const auto& b = trail_.back();
    if (std::hypot(pose.x_m - b.x_m, pose.y_m - b.y_m) < config_.odometry_step_m) return;
  }
  trail_.push_back({t_s, static_cast<float>(pose.x_m), static_cast<float>(pose.y_m),
                    static_cast<float>(pose.steer_rad), static_cast<float>(pose.turret_rad)});
}

void MapBuilder::reserve_room() {
  if (reserved_) return;
  reserved_ = true;
  const std::size_t n = config_.reserve_key_scenes;
  map_.key_scenes.reserve(map_.key_scenes.size() + n);
  scenes_.reserve(scenes_.size() + n);
  // Sequences, locations and places come from events far rarer than key scenes.
  map_.sequences.reserve(map_.sequences.size() + n / 16);
  map_.locations.reserve(map_.locations.size() + n / 16);
  map_.places.reserve(map_.places.size() + n / 16);
  recent_.reserve(static_cast<std::size_t>(std::max(config_.loop_min_gap, 0)) + 2 + n / 16);
}

void MapBuilder::reserve_sequence(uint32_t sequence) {
  for (auto& s : map_.sequences)
    if (s.id == sequence) {
      s.key_scenes.reserve(s.key_scenes.size() + config_.reserve_key_scenes);
      s.trails.reserve(s.trails.size() + config_.reserve_key_scenes);
    }
}

void MapBuilder::start_sequence() {
  s_new_ = next_sequence_++;
  s_new_started_ = true;
}

uint32_t MapBuilder::record(const ViewedScene& viewed, Reason reason) {
  reserve_room();
  bool spilled = ++recorded_ > config_.reserve_key_scenes;
  if (!s_new_started_) start_sequence();
  const auto* seq = map_.sequence(s_new_);
  const bool first = seq == nullptr || seq->key_scenes.empty();
  mapstore::KeyScene k;
  k.id = next_key_scene_++;
  k.sequence = s_new_;
  k.frame = {viewed.frame_seq, viewed.stamp_s, viewed.file};
  k.pose = viewed.pose;
  k.reason = first && reason != Reason::Mark ? Reason::Start : reason;
  k.servoable = supports_servoing(viewed.scene, config_.scene);
  const std::size_t n = viewed.scene.markers.size();
  k.markers = take(storage_.markers, n, spilled);
  for (const auto& m : viewed.scene.markers) {
    // A point marker keeps its descriptor while tracked: the file stores
    // it with the marker's first key scene only (Map::add_key_scene shares
    // it into the later ones).
    const bool stored_before = m.kind != MarkerKind::Rectangle && has_marker(m.id);
    mapstore::Marker& s = k.markers.emplace_back(to_stored(m, false));
    s.shared_descriptor = stored_before;
    if (!stored_before && m.kind == MarkerKind::SsdPatch)
      s.patch.pixels = take(storage_.templates, m.descriptor.patch.total(), spilled);
    else if (!stored_before && m.kind == MarkerKind::ColourPatch)
      s.colour.histogram = take(storage_.histograms, m.descriptor.hs_histogram.total(), spilled);
    if (!stored_before) store_descriptor(m, s);
    if (depth_) s.depth = depth_(m, viewed);
  }
  if (!viewed.thumbnail.empty() && viewed.thumbnail.isContinuous()) {
    k.thumbnail.width = static_cast<uint16_t>(viewed.thumbnail.cols);
    k.thumbnail.height = static_cast<uint16_t>(viewed.thumbnail.rows);
    k.thumbnail.pixels = take(storage_.thumbnails, viewed.thumbnail.total(), spilled);
    k.thumbnail.pixels.assign(viewed.thumbnail.datastart, viewed.thumbnail.dataend);
    k.thumbnail.coded = take(storage_.coded, 0, spilled);
    const std::size_t room = k.thumbnail.coded.capacity();
    mapstore::compress_thumbnail(k.thumbnail, config_.thumbnail_quality);
    spilled |= k.thumbnail.coded.capacity() != room;
  }
  // The odometry before a sequence's first key scene leads nowhere in it.
  const std::span<const mapstore::OdometrySample> trail =
      first ? std::span<const mapstore::OdometrySample>{} : std::span<const mapstore::OdometrySample>(trail_);
  mapstore::Trail room = first ? mapstore::Trail{} : take(storage_.trails, trail.size(), spilled);
  KeySceneMarkers copy;
  copy.scene.frame_seq = viewed.scene.frame_seq;
  copy.scene.markers = take(storage_.scenes, n, spilled);
  copy.scene.markers.assign(viewed.scene.markers.begin(), viewed.scene.markers.end());
  if (spilled) ++past_reserve_;
  // Moved into the map (not copied); the sink gets the map's own, which
  // encodes as k (shared descriptors stay flagged shared).
  const uint32_t id = k.id;
  const std::string err = map_.add_key_scene(std::move(k), true, trail, first ? nullptr : &room);
  assert(err.empty() && "the builder made an edit the map refuses");
  last_recorded_ = id;
  // Without assertions a refused edit must not reach the journal (or crash
  // navd): the map and the journal stay the same.
  if (sink_ != nullptr && err.empty()) sink_->key_scene(*map_.key_scene(id), true, trail);
  if (first) reserve_sequence(s_new_);
  copy.id = id;
  scenes_.push_back(std::move(copy));
  trail_.clear();
  return id;
}

void MapBuilder::successors(uint32_t key_scene, std::vector<uint32_t>& next) {
  std::vector<uint32_t>& equivalents = equivalents_;
  equivalents.assign(1, key_scene);
  for (const auto& l : map_.locations)
    if (std::find(l.key_scenes.begin(), l.key_scenes.end(), key_scene) != l.key_scenes.end())
      for (uint32_t k : l.key_scenes)
        if (std::find(equivalents.begin(), equivalents.end(), k) == equivalents.end()) equivalents.push_back(k);
  next.clear();
  for (const auto& s : map_.sequences)
    for (std::size_t i = 0; i + 1 < s.key_scenes.size(); ++i)
      if (std::find(equivalents.begin(), equivalents.end(), s.key_scenes[i]) != equivalents.end() &&
          std::find(next.begin(), next.end(), s.key_scenes[i + 1]) == next.end())
        next.push_back(s.key_scenes[i + 1]);
}

void MapBuilder::keep_unmatched(const ViewedScene& viewed, Reason reason) {
  if (unmatched_count_ == unmatched_.size()) unmatched_.emplace_back();  // past the slots: allocates
  auto& [v, r] = unmatched_[unmatched_count_++];
  v.scene.frame_seq = viewed.scene.frame_seq;
  v.scene.markers.assign(viewed.scene.markers.begin(), viewed.scene.markers.end());
  v.frame_seq = viewed.frame_seq;
  v.stamp_s = viewed.stamp_s;
  v.file.assign(viewed.file);
  v.pose = viewed.pose;
  if (viewed.thumbnail.empty())
    v.thumbnail.release();
  else
    viewed.thumbnail.copyTo(v.thumbnail);
  r = reason;
}

void MapBuilder::split_at(uint32_t key_scene) {
  for (const auto& s : map_.sequences) {
    const auto it = std::find(s.key_scenes.begin(), s.key_scenes.end(), key_scene);
    if (it == s.key_scenes.end() || it == s.key_scenes.begin() || it + 1 == s.key_scenes.end()) continue;
    const uint32_t seq = s.id, index = static_cast<uint32_t>(it - s.key_scenes.begin()), part = next_sequence_++;
    const std::string err = map_.split(seq, index, part);  // invalidates `s`
    assert(err.empty());
    // The journal takes only what the map took, here and below: replaying
    // an edit the map refused would refuse the journal.
    if (sink_ != nullptr && err.empty()) sink_->split(seq, index, part);
    return;
  }
}

void MapBuilder::add_to_location(uint32_t key_scene, std::optional<uint32_t> other, mapstore::LocationKind kind) {
  mapstore::Location l{0, kind, {key_scene}};
  for (const auto& existing : map_.locations)
    if (std::find(existing.key_scenes.begin(), existing.key_scenes.end(), key_scene) != existing.key_scenes.end()) {
      l = existing;
      if (l.kind != kind) l.kind = mapstore::LocationKind::Both;
      break;
    }
  if (l.id == 0) l.id = next_location_++;
  if (other && std::find(l.key_scenes.begin(), l.key_scenes.end(), *other) == l.key_scenes.end())
    l.key_scenes.push_back(*other);
  const std::string err = map_.put_location(l);
  assert(err.empty());
  if (sink_ != nullptr && err.empty()) sink_->location(l);
}

void MapBuilder::scene_change(const ViewedScene& viewed, Reason reason) {
  if (familiar_) {
    // Following: s_viewed = some s in P moves P on. A change that still
    // matches s_i (an event the taught run did not have) keeps following.
    std::optional<uint32_t> best;
    float best_score = -1.0f;
    // A second run makes its key scenes elsewhere than the first: look a
    // few scene-steps ahead. A key scene that no view can recognise (too
    // few markers to match, such as the short-lived patches of a turn on
    // the spot) is no step: the look goes on past it.
    std::vector<uint32_t>& candidates = candidates_;
    std::vector<uint32_t>& step = step_;
    std::vector<uint32_t>& next = next_;
    std::vector<std::pair<uint32_t, int>>& through = through_;  // a key scene, and the poor ones passed to reach it
    candidates.clear();
    step.assign(1, s_i_);
    for (int k = 0; k < std::max(1, config_.follow_lookahead); ++k) {
      next.clear();
      through.clear();
      for (uint32_t c : step) {
        successors(c, successors_);
        for (uint32_t n : successors_) through.emplace_back(n, 0);
      }
      while (!through.empty()) {
        const auto [n, poor] = through.back();
        through.pop_back();
        // A place marked since s_i is the robot's own view of now: matching
        // it would take the follow onto the spur, off the followed sequence.
        if (n == s_i_ || on_open_spur(n) || std::find(candidates.begin(), candidates.end(), n) != candidates.end())
          continue;
        candidates.push_back(n);
        if (recognisable(n)) {
          next.push_back(n);
        } else if (poor < config_.follow_poor_max) {
          successors(n, successors_);
          for (uint32_t m : successors_) through.emplace_back(m, poor + 1);
        }
      }
      if (k == 0) candidates.push_back(s_i_);
      step.swap(next);
    }
    for (uint32_t c : candidates) {
      const Scene* key = scene_of(c);
      if (key == nullptr) continue;
      Equivalence e = matcher_(viewed.scene, *key);
      if (finder_) {
        Equivalence f = finder_(c, *key);
        if (f.equivalent && (!e.equivalent || f.score > e.score)) e = std::move(f);
      }
      if (e.equivalent && e.score > best_score) {
        best = c;
        best_score = e.score;
      }
    }
    if (best) {
      if (*best != s_i_) {
        spur_ = 0;  // the robot has driven on from any place marked since s_i
        marked_ = 0;
        trail_.clear();
      }
      s_i_ = *best;
      successors(s_i_, possible_);
      unmatched_count_ = 0;
      unmatched_evidence_ = 0;
      return;
    }
    // Divergence once diverge_after scene changes in a row match nothing:
    // one unmatched view may only be a poor one of the known sequence.
    // A view too poor to recognise even itself (a turn on the spot) says
    // nothing either way: it is kept, but does not count.
    keep_unmatched(viewed, reason);
    unmatched_evidence_ += matcher_(viewed.scene, viewed.scene).equivalent ? 1 : 0;
    if (unmatched_evidence_ >= std::max(1, config_.diverge_after)) leave_followed();
    return;
  }
  const uint32_t id = record(viewed, reason);
  // Unfamiliar: propose the best equivalent key scene anywhere in the map,
  // except the viewed one and the most recent of the sequence being
  // recorded, by count and by the odometry travelled since (a loop needs to
  // have gone somewhere first; standing at a place is not coming back).
  std::vector<uint32_t>& recent = recent_;
  recent.clear();
  if (const auto* s = map_.sequence(s_new_)) {
    const std::size_t n = s->key_scenes.size(), gap = static_cast<std::size_t>(std::max(config_.loop_min_gap, 0)) + 1;
    std::size_t first = n - std::min(n, gap);
    double travel = 0.0;
    for (std::size_t i = n; i-- > 1 && first > 0;) {
      const auto* a = map_.key_scene(s->key_scenes[i - 1]);
      const auto* b = map_.key_scene(s->key_scenes[i]);
      double x = b->pose.x_m, y = b->pose.y_m;
      const mapstore::Trail& trail = s->trails[i - 1];
      for (auto it = trail.rbegin(); it != trail.rend(); ++it) {
        travel += std::hypot(x - it->x_m, y - it->y_m);
        x = it->x_m, y = it->y_m;
      }
      travel += std::hypot(x - a->pose.x_m, y - a->pose.y_m);
      if (travel >= config_.loop_min_travel_m) break;
      first = std::min(first, i - 1);
    }
    recent.assign(s->key_scenes.begin() + static_cast<std::ptrdiff_t>(first), s->key_scenes.end());
  }
  proposal_.reset();
  for (const auto& key : scenes_) {
    if (std::find(recent.begin(), recent.end(), key.id) != recent.end()) continue;
    const Equivalence e = matcher_(viewed.scene, key.scene);
    if (e.equivalent && e.score >= config_.propose_score && (!proposal_ || e.score > proposal_->score))
      proposal_ = Proposal{id, key.id, e.score};
  }
  if (proposal_ && config_.auto_confirm_score && proposal_->score >= *config_.auto_confirm_score) confirm();
}

void MapBuilder::confirm() {
  if (!proposal_) return;
  const Proposal p = *proposal_;
  proposal_.reset();
  converge(p.viewed, p.candidate);
}

void MapBuilder::reject() { proposal_.reset(); }

void MapBuilder::converge(uint32_t viewed, uint32_t s_i) {
  // S_new ends at the viewed scene, now one location with s_i; the matched
  // sequence (S_new itself on a loop) splits there so that s_i is an end.
  split_at(s_i);
  add_to_location(s_i, viewed, mapstore::LocationKind::Convergence);
  familiar_ = true;
  s_new_started_ = false;
  s_i_ = s_i;
  marked_ = 0;
  successors(s_i, possible_);
  trail_.clear();
}

void MapBuilder::diverge(const ViewedScene& viewed, Reason reason) {
  if (spur_ != 0) {
    // Left after a place marked past s_i: the robot drove on from the
    // place, so S_new is the spur, (s_i, place, ..., s_viewed).
    spur_ = 0;
    familiar_ = false;
    possible_.clear();
    reserve_room();
    reserve_sequence(s_new_);
    record(viewed, reason);
    return;
  }
  // We left the followed sequence after s_i: s_i becomes a choice point and
  // S_new = (s_i, s_viewed) starts there.
  branch_at_s_i();
  familiar_ = false;
  possible_.clear();
  record(viewed, reason);
}

void MapBuilder::branch_at_s_i() {
  split_at(s_i_);
  add_to_location(s_i_, std::nullopt, mapstore::LocationKind::Divergence);
  start_sequence();
  const std::string err = map_.append(s_new_, s_i_, {});
  assert(err.empty());
  if (sink_ != nullptr && err.empty()) sink_->append(s_new_, s_i_, {});
  reserve_room();
  reserve_sequence(s_new_);
}

void MapBuilder::mark(const std::string& name, const ViewedScene& viewed) {
  uint32_t key = 0;
  if (familiar_ && unmatched_count_ > 0) {
    // Following, but past s_i through views too poor to match (a turn): this
    // view first moves the follow on to a key scene it matches, or is
    // recorded where the run leaves the sequence; the place is never on the
    // key scene before the turn.
    scene_change(viewed, Reason::Mark);
    if (familiar_ && unmatched_count_ > 0) leave_followed();
    if (!familiar_) key = last_recorded_;
  } else if (!familiar_) {
    key = record(viewed, Reason::Mark);
  }
  if (familiar_) key = mark_on_spur(viewed);
  const mapstore::Place p{name, key};
  const std::string err = map_.put_place(p);
  assert(err.empty());
  if (sink_ != nullptr && err.empty()) sink_->place(p);
}

uint32_t MapBuilder::mark_on_spur(const ViewedScene& viewed) {
  // Following, s_i is the key scene the last scene change matched, and the
  // robot may stand half a metre from it: the view has not changed enough
  // since to match another (the demo's home: 14-44 cm), and the look-ahead
  // may have matched one ahead. The place is where MARK was pressed, so the
  // view becomes a key scene on a sequence of its own from s_i with the
  // odometry since, (s_i, place): the planner reaches the place from s_i by
  // that odometry (a gap), then by the place's own markers. A second
  // sequence, (place, s_i), leads back (no odometry: the straight line), so
  // that repeats can start at the place; a repeat passing s_i never detours
  // through it (twice its length). s_i is split there and located as a
  // choice point, as when a run leaves a sequence. The follow goes on from
  // s_i; another MARK before it moves on extends the spur, and a run that
  // leaves the followed sequence first leaves from the place (diverge).
  if (spur_ == 0) {
    branch_at_s_i();
    spur_ = s_new_;
  }
  const uint32_t place = record(viewed, Reason::Mark);
  marked_ = place;
  const uint32_t back = next_sequence_++;
  for (const uint32_t k : {place, s_i_}) {
    const std::string err = map_.append(back, k, {});
    assert(err.empty());
    if (sink_ != nullptr && err.empty()) sink_->append(back, k, {});
  }
  add_to_location(s_i_, std::nullopt, mapstore::LocationKind::Convergence);
  return place;
}

bool MapBuilder::on_open_spur(uint32_t key_scene) const {
  if (spur_ == 0) return false;
  const auto* s = map_.sequence(spur_);
  return s != nullptr && std::find(s->key_scenes.begin() + 1, s->key_scenes.end(), key_scene) != s->key_scenes.end();
}

void MapBuilder::leave_followed() {
  // The slots stay as they are until the next view is kept: recording reads them.
  const std::size_t n = unmatched_count_;
  unmatched_count_ = 0;
  unmatched_evidence_ = 0;
  diverge(unmatched_[0].first, unmatched_[0].second);
  for (std::size_t i = 1; i < n; ++i) record(unmatched_[i].first, unmatched_[i].second);
}

void MapBuilder::stop(const ViewedScene& viewed) {
  if (familiar_ && unmatched_count_ > 0) leave_followed();  // it had left the sequence
  if (!familiar_) record(viewed, Reason::End);
  spur_ = 0;  // a place marked since s_i ends its spur
  proposal_.reset();
}

// ---------------------------------------------------------------- depth

FloorCamera floor_camera(const mapstore::Pose& odometry, double mount_forward_m) {
  const double h = odometry.turret_rad;
  return {odometry.x_m + mount_forward_m * std::cos(h), odometry.y_m + mount_forward_m * std::sin(h), h};
}

namespace {

struct RayMeet {
  bool ok = false;
  double depth = 0.0, height = 0.0;  // along b's axis; above the cameras (up positive)
  double parallax = 0.0;             // angle between the rays, radians
};

// The level ray (u, v) of camera c on the floor: forward plus u times right.
cv::Vec2d floor_ray(const FloorCamera& c, double u) {
  const double ch = std::cos(c.heading_rad), sh = std::sin(c.heading_rad);
  return {ch + u * sh, sh - u * ch};
}

double cross(const cv::Vec2d& p, const cv::Vec2d& q) { return p[0] * q[1] - p[1] * q[0]; }

RayMeet meet(const FloorCamera& ca, cv::Point2d a, const FloorCamera& cb, cv::Point2d b) {
  RayMeet r;
  const cv::Vec2d da = floor_ray(ca, a.x), db = floor_ray(cb, b.x);
  const cv::Vec2d ab(cb.x_m - ca.x_m, cb.y_m - ca.y_m);
  const double den = cross(da, db);
  r.parallax = std::abs(std::atan2(den, da.dot(db)));
  if (std::abs(den) < 1e-12) return r;
  // ca + s da = cb + t db; each ray's forward component is 1, so s and t
  // are the depths along the two optical axes.
  const double s = cross(ab, db) / den, t = cross(ab, da) / den;
  if (!(s > 0.0) || !(t > 0.0)) return r;
  r.ok = true;
  r.depth = t;
  r.height = -0.5 * (a.y * s + b.y * t);  // level y is down
  return r;
}

}  // namespace

mapstore::DepthEstimate triangulate(const FloorCamera& ca, cv::Point2d a, const FloorCamera& cb, cv::Point2d b,
                                    double focal_px, const DepthConfig& config) {
  mapstore::DepthEstimate d;
  if (!std::isfinite(a.x + a.y + b.x + b.y) || !(focal_px > 0.0)) return d;
  if (std::hypot(cb.x_m - ca.x_m, cb.y_m - ca.y_m) < config.min_baseline_m) return d;
  const RayMeet m = meet(ca, a, cb, b);
  if (!m.ok || m.parallax < config.min_parallax_deg * CV_PI / 180.0) return d;
  // First-order propagation of independent pixel noise on the four level
  // coordinates, by central differences.
  const double sigma = config.pixel_sigma_px / focal_px, e = sigma;
  double var_depth = 0.0, var_height = 0.0;
  for (int k = 0; k < 4; ++k) {
    cv::Point2d ap = a, am = a, bp = b, bm = b;
    double* plus[] = {&ap.x, &ap.y, &bp.x, &bp.y};
    double* minus[] = {&am.x, &am.y, &bm.x, &bm.y};
    *plus[k] += e;
    *minus[k] -= e;
    const RayMeet p = meet(ca, ap, cb, bp), q = meet(ca, am, cb, bm);
    if (!p.ok || !q.ok) return d;  // within noise of meeting behind a camera
    const double jd = (p.depth - q.depth) / (2 * e), jh = (p.height - q.height) / (2 * e);
    var_depth += jd * jd * sigma * sigma;
    var_height += jh * jh * sigma * sigma;
  }
  if (std::sqrt(var_depth) > config.max_relative_sd * m.depth) return d;
  d.known = true;
  d.depth_m = static_cast<float>(m.depth);
  d.depth_var = static_cast<float>(var_depth);
  d.height_m = static_cast<float>(m.height);
  d.height_var = static_cast<float>(var_height);
  return d;
}

// ---------------------------------------------------------------- teacher

namespace {

double thread_cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

MarkerSearchConfig patch_search_config(const TeacherConfig& c) {
  MarkerSearchConfig s = c.search;
  s.max_rectangles = 0;
  s.max_colour_patches = 0;
  s.max_patches = c.patches_per_cell;
  s.patch = c.ssd.patch;
  s.patch_spacing_px = c.min_separation_px;
  return s;
}

MarkerSearchConfig landmark_search_config(const TeacherConfig& c) {
  MarkerSearchConfig s = c.search;
  s.max_patches = 0;
  s.max_colour_patches = 0;
  return s;
}

MarkerSearchConfig colour_search_config(const TeacherConfig& c) {
  MarkerSearchConfig s = c.search;
  s.max_patches = 0;
  s.max_rectangles = 0;
  s.colour = c.colour;
  return s;
}

// The stored descriptors' sizes the builder makes room for: the trackers' own.
TeacherConfig with_descriptor_sizes(TeacherConfig c) {
  c.teach.reserve_template_px = static_cast<std::size_t>(c.ssd.patch) * static_cast<std::size_t>(c.ssd.patch);
  c.teach.reserve_histogram_bins =
      static_cast<std::size_t>(c.colour.hue_bins) * static_cast<std::size_t>(c.colour.saturation_bins);
  return c;
}

RectangleFinderConfig finder_config(const TeacherConfig& c, const CameraModel& cam) {
  RectangleFinderConfig f = c.search.rectangles;
  f.camera_tilt_deg = cam.tilt_rad * 180.0 / CV_PI;
  return f;
}

FoundRectangle found_of(const Marker& m) {
  FoundRectangle f;
  f.corners = m.state.corners;
  f.confidence = m.state.confidence;
  f.contrast = m.descriptor.edge_contrast;
  f.colour_edges = m.descriptor.colour_edges;
  return f;
}

bool inside_quad(const std::array<cv::Point2f, 4>& q, cv::Point2f p) {
  int sign = 0;
  for (int i = 0; i < 4; ++i) {
    const cv::Point2f e = q[(i + 1) % 4] - q[i], d = p - q[i];
    const int s = e.x * d.y - e.y * d.x >= 0 ? 1 : -1;
    if (sign != 0 && s != sign) return false;
    sign = s;
  }
  return true;
}

cv::Rect box_of(const std::array<cv::Point2f, 4>& q) {
  float x0 = q[0].x, x1 = q[0].x, y0 = q[0].y, y1 = q[0].y;
  for (const auto& p : q) {
    x0 = std::min(x0, p.x), x1 = std::max(x1, p.x);
    y0 = std::min(y0, p.y), y1 = std::max(y1, p.y);
  }
  return {cvFloor(x0), cvFloor(y0), cvCeil(x1) - cvFloor(x0) + 1, cvCeil(y1) - cvFloor(y0) + 1};
}

}  // namespace

Teacher::Teacher(mapstore::Map& map, MapEditSink* sink, const CameraModel& camera, const TeacherConfig& config,
                 SceneMatcher matcher)
    : config_(with_descriptor_sizes(config)),
      camera_(camera),
      builder_(map, sink, config_.teach,
               matcher ? std::move(matcher) : SceneMatcher([this](const Scene& a, const Scene& b) { return match(a, b); })),
      selector_(config_.teach),
      finder_(finder_config(config_, camera)),
      patch_search_(patch_search_config(config_)),
      landmark_search_(landmark_search_config(config_)),
      colour_search_(colour_search_config(config_)) {
  const cv::Size size(camera_.width, camera_.height);
  finder_.set_calibration(camera_.K, camera_.dist, size);
  landmark_search_.set_calibration(camera_.K, camera_.dist, size);
  colour_search_.set_calibration(camera_.K, camera_.dist, size);
  for (const auto& k : map.key_scenes)
    for (const auto& m : k.markers) next_marker_id_ = std::max(next_marker_id_, m.id + 1);
  patches_.reserve(static_cast<std::size_t>(config_.max_patches));
  for (int i = 0; i < config_.max_patches; ++i) patches_.push_back(PatchSlot{false, {}, SsdPatchTracker(config_.ssd), {}});
  rectangles_.reserve(static_cast<std::size_t>(config_.max_rectangles));
  for (int i = 0; i < config_.max_rectangles; ++i) rectangles_.emplace_back(finder_, config_.rectangle);
  colours_.reserve(static_cast<std::size_t>(config_.max_colour_patches));
  for (int i = 0; i < config_.max_colour_patches; ++i)
    colours_.push_back(ColourSlot{false, {}, ColourPatchTracker(config_.colour), {}});
  retired_.resize(static_cast<std::size_t>(2 * (config_.max_patches + config_.max_rectangles + config_.max_colour_patches)));
  cell_wait_.assign(static_cast<std::size_t>(config_.grid_cols * config_.grid_rows), 0);
  scene_.markers.reserve(patches_.size() + rectangles_.size() + colours_.size());
  recorded_.reserve(16);
  builder_.set_depth_source([this](const Marker& m, const ViewedScene& v) { return depth_of(m, v); });
  if (config_.refind)
    builder_.set_finder([this](uint32_t key_scene, const Scene& key) { return refind(key_scene, key); });
  refound_.reserve(config_.teach.max_markers);
  found_scene_.markers.reserve(config_.teach.max_markers);
  match_scratch_.reserve(config_.teach.max_markers);
  // refind's largest template (95 px a side) and window (its radius each side of it).
  refind_template_.create(95, 95, CV_8UC1);
  {
    const int radius = std::max(4, static_cast<int>(std::lround(config_.refind_radius * camera_.width)));
    const int side = 2 * radius + 95 + 1;
    refind_scratch_.reserve(side, side);
  }
  matched_.matches.reserve(config_.teach.max_markers);
  const std::size_t n = config_.teach.reserve_key_scenes;
  templates_.mats.resize(per_key_scenes(config_.teach.reserve_new_patches, n));
  for (auto& m : templates_.mats) m.create(config_.ssd.patch, config_.ssd.patch, CV_32F);
  histograms_.mats.resize(per_key_scenes(config_.teach.reserve_new_colour_patches, n));
  for (auto& m : histograms_.mats) m.create(config_.colour.hue_bins, config_.colour.saturation_bins, CV_32F);
}

cv::Mat Teacher::pooled(DescriptorPool& pool, const cv::Mat& values) {
  const std::size_t n = pool.mats.size();
  for (std::size_t i = 0; i < n; ++i) {
    cv::Mat& m = pool.mats[(pool.next + i) % n];
    if (m.u == nullptr || m.u->refcount != 1 || m.size != values.size || m.type() != values.type()) continue;
    pool.next = (pool.next + i + 1) % n;
    values.copyTo(m);
    return m;
  }
  ++spilled_;
  return values.clone();
}

void Teacher::lap(TeachStageTimes::Stage stage) {
  if (!config_.time_stages) return;
  const double now = thread_cpu_ms();
  out_.times.ms[stage] += static_cast<float>(now - lap_ms_);
  lap_ms_ = now;
}

Equivalence Teacher::refind(uint32_t key_scene, const Scene& key) {
  const mapstore::KeyScene* stored = builder_.map().key_scene(key_scene);
  if (stored == nullptr || last_grey_.empty()) return {};
  // Its time counts in Build too (the builder asks for it).
  const double began = config_.time_stages ? thread_cpu_ms() : 0.0;
  struct Counted {
    Teacher& t;
    double began;
    ~Counted() {
      if (t.config_.time_stages) t.out_.times.ms[TeachStageTimes::Refind] += static_cast<float>(thread_cpu_ms() - began);
    }
  } counted{*this, began};
  if (refound_frame_ != frames_) {
    refound_.clear();
    refound_frame_ = frames_;
  }
  const cv::Mat& grey = last_grey_;
  const int radius = std::max(4, static_cast<int>(std::lround(config_.refind_radius * grey.cols)));
  found_scene_.markers.clear();
  std::size_t searched = 0;
  for (const auto& sm : stored->markers) {
    if (sm.kind != mapstore::MarkerKind::SsdPatch || sm.patch.side == 0) continue;
    const Marker* km = key.find(sm.id);
    if (km == nullptr) continue;
    ++searched;
    auto it = std::find_if(refound_.begin(), refound_.end(), [&sm](const Refound& r) { return r.id == sm.id; });
    if (it == refound_.end()) {
      if (refound_.size() == refound_.capacity()) continue;
      Refound r;
      r.id = sm.id;
      // The stored template (its grey levels are an affine map of the
      // normalised patch; NCC does not mind) at the scale it had in the key
      // scene and one step either side.
      const cv::Mat tmpl(sm.patch.side, sm.patch.side, CV_8UC1, const_cast<uint8_t*>(sm.patch.pixels.data()));
      const double key_scale = km->state.size / static_cast<double>(sm.patch.side);
      double best = config_.refind_min_ncc;
      for (const double f : {1.0 / config_.refind_scale_step, 1.0, config_.refind_scale_step}) {
        int side = static_cast<int>(std::lround(sm.patch.side * key_scale * f)) | 1;
        side = std::clamp(side, 9, 95);
        const cv::Point c(cvRound(km->state.position.x), cvRound(km->state.position.y));
        const cv::Rect window = cv::Rect(c.x - radius - side / 2, c.y - radius - side / 2, 2 * radius + side,
                                         2 * radius + side) &
                                cv::Rect(0, 0, grey.cols, grey.rows);
        if (window.width <= side || window.height <= side) continue;
        // Into a view of the largest template's buffer: no size is new to it.
        cv::Mat resized = refind_template_(cv::Rect(0, 0, side, side));
        resample(tmpl, resized);
        double ncc = 0.0;
        cv::Point at;
        best_ncc(grey(window), resized, refind_scratch_, ncc, at);
        if (ncc > best) {
          best = ncc;
          r.found = true;
          r.position = {static_cast<float>(window.x + at.x) + 0.5f * static_cast<float>(side - 1),
                        static_cast<float>(window.y + at.y) + 0.5f * static_cast<float>(side - 1)};
          r.side = static_cast<float>(side);
        }
      }
      refound_.push_back(r);
      it = refound_.end() - 1;
    }
    if (!it->found) continue;
    Marker m = *km;  // the taught descriptor, where it is now
    m.state.position = it->position;
    m.state.size = it->side;
    m.state.tracked = true;
    found_scene_.markers.push_back(std::move(m));
  }
  if (found_scene_.markers.empty()) return {};
  equivalent(found_scene_, key, config_.equivalence, match_scratch_, matched_);
  // Scored by the share of the key scene's searched markers that were found
  // where the layout agrees (equivalent() scores by the smaller scene).
  return {matched_.equivalent,
          static_cast<float>(matched_.matches.size()) / static_cast<float>(std::max<std::size_t>(1, searched)),
          {},
          matched_.layout_residual_px};
}

Equivalence Teacher::match(const Scene& viewed, const Scene& key) {
  equivalent(viewed, key, config_.equivalence, match_scratch_, matched_);
  return {matched_.equivalent, matched_.score, {}, matched_.layout_residual_px};
}

Teacher::Sighting Teacher::sighting(uint32_t id, const FloorCamera& cam, const MarkerState& st) const {
  Sighting s;
  s.id = id;
  s.camera = cam;
  s.point = camera_.level(st.position);
  for (std::size_t i = 0; i < 4; ++i) s.corners[i] = camera_.level(st.corners[i]);
  return s;
}

void Teacher::retire(const Sighting& s) {
  retired_[retired_head_] = s;
  retired_head_ = (retired_head_ + 1) % retired_.size();
}

const Teacher::Sighting* Teacher::first_sighting(uint32_t id) const {
  for (const auto& p : patches_)
    if (p.active && p.marker.id == id) return &p.first;
  for (const auto& r : rectangles_)
    if (r.active && r.marker.id == id) return &r.first;
  for (const auto& c : colours_)
    if (c.active && c.marker.id == id) return &c.first;
  for (const auto& s : retired_)
    if (s.id == id) return &s;
  return nullptr;
}

mapstore::DepthEstimate Teacher::depth_of(const Marker& m, const ViewedScene& viewed) const {
  const Sighting* first = first_sighting(m.id);
  if (first == nullptr) return {};
  const FloorCamera cam = floor_camera(viewed.pose, camera_.mount_forward_m);
  const double f = camera_.focal_px();
  if (m.kind != MarkerKind::Rectangle)
    return triangulate(first->camera, first->point, cam, camera_.level(m.state.position), f, config_.depth);
  // A rectangle: its corners are points; it stores the mean of those that
  // are observable (the variance of a mean of independent estimates).
  mapstore::DepthEstimate sum;
  int n = 0;
  for (std::size_t i = 0; i < 4; ++i) {
    const auto d = triangulate(first->camera, first->corners[i], cam, camera_.level(m.state.corners[i]), f, config_.depth);
    if (!d.known) continue;
    sum.depth_m += d.depth_m, sum.depth_var += d.depth_var, sum.height_m += d.height_m, sum.height_var += d.height_var;
    ++n;
  }
  if (n < 2) return {};
  const float k = 1.0f / static_cast<float>(n);
  return {true, sum.depth_m * k, sum.depth_var * k * k, sum.height_m * k, sum.height_var * k * k};
}

bool Teacher::near_point_marker(cv::Point2f p) const {
  const double r2 = config_.min_separation_px * config_.min_separation_px;
  for (const auto& s : patches_) {
    if (!s.active) continue;
    const cv::Point2f d = s.marker.state.position - p;
    if (d.dot(d) < r2) return true;
  }
  return false;
}

void Teacher::track(const cv::Mat& grey, const cv::Mat& bgr) {
  for (auto& s : patches_) {
    if (!s.active) continue;
    const SsdTrackResult r = s.tracker.track(pyramid_);
    if (!r.ok) {
      s.active = false;
      retire(s.first);
      ++out_.lost;
      continue;
    }
    auto& st = s.marker.state;
    st.position = r.centre;
    st.size = static_cast<float>(config_.ssd.patch) * r.scale;
    st.angle = r.angle;
    st.confidence = r.ncc;
  }
  // Every disappearance makes a key scene: when one point marker is lost,
  // those about to leave the image go with it, in the same key scene.
  if (out_.lost > 0 && config_.exit_margin_px > 0)
    for (auto& s : patches_) {
      if (!s.active) continue;
      const cv::Point2f p = s.marker.state.position;
      const float m = s.marker.state.size / 2 + static_cast<float>(config_.exit_margin_px);
      if (p.x < m || p.y < m || p.x > static_cast<float>(grey.cols) - m || p.y > static_cast<float>(grey.rows) - m) {
        s.active = false;
        retire(s.first);
        ++out_.lost;
      }
    }
  // Two patches that slid onto one spot are one: the younger goes.
  const double r2 = 0.25 * config_.min_separation_px * config_.min_separation_px;
  for (auto& a : patches_)
    for (auto& b : patches_) {
      if (!a.active || !b.active || a.marker.id >= b.marker.id) continue;
      const cv::Point2f d = a.marker.state.position - b.marker.state.position;
      if (d.dot(d) < r2) {
        b.active = false;
        retire(b.first);
        ++out_.lost;
      }
    }
  lap(TeachStageTimes::TrackPatches);
  for (auto& s : rectangles_) {
    if (!s.active) continue;
    const RectangleTrackResult r = s.tracker.track(grey, bgr);
    if (r.ok) {
      const uint32_t id = s.marker.id;
      s.marker = s.tracker.marker();
      s.marker.id = id;
      s.marker.descriptor.colour_edges = s.tracker.colour_edges();
      s.marker.state.tracked = true;
      s.lost = 0;
    } else if (++s.lost > config_.teach.disappear_frames) {
      s.active = false;
      retire(s.first);
      ++out_.lost;
    } else {
      s.marker.state.tracked = false;
    }
  }
  lap(TeachStageTimes::TrackRectangles);
  for (auto& s : colours_) {
    if (!s.active) continue;
    if (bgr.empty()) {
      s.active = false;
      retire(s.first);
      ++out_.lost;
      continue;
    }
    const ColourTrackResult r = s.tracker.track(bgr);
    if (!r.ok) {
      s.active = false;
      retire(s.first);
      ++out_.lost;
      continue;
    }
    auto& st = s.marker.state;
    st.position = r.box.center;
    st.size = std::sqrt(std::max(0.0f, r.box.size.area()));
    const cv::Rect w = s.tracker.window();
    st.corners = {{{static_cast<float>(w.x), static_cast<float>(w.y)},
                   {static_cast<float>(w.x + w.width), static_cast<float>(w.y)},
                   {static_cast<float>(w.x + w.width), static_cast<float>(w.y + w.height)},
                   {static_cast<float>(w.x), static_cast<float>(w.y + w.height)}}};
    st.confidence = r.support;
  }
  lap(TeachStageTimes::TrackColour);
}

void Teacher::gather() {
  scene_.markers.clear();
  auto& pts = out_.points;
  pts.count = 0;
  const auto add_point = [&pts](cv::Point2f p) {
    if (pts.count == TrackedPoints::kMax) return;
    pts.x[pts.count] = p.x;
    pts.y[pts.count] = p.y;
    ++pts.count;
  };
  out_.patches = out_.rectangles = out_.colour_patches = 0;
  for (const auto& s : patches_)
    if (s.active) {
      scene_.markers.push_back(s.marker);
      add_point(s.marker.state.position);
      ++out_.patches;
    }
  for (const auto& s : colours_)
    if (s.active) {
      scene_.markers.push_back(s.marker);
      add_point(s.marker.state.position);
      ++out_.colour_patches;
    }
  for (const auto& s : rectangles_)
    if (s.active && s.marker.state.tracked) {
      scene_.markers.push_back(s.marker);
      for (const auto& c : s.marker.state.corners) add_point(c);
      ++out_.rectangles;
    }
  out_.servoable = supports_servoing(scene_, config_.teach.scene);
}

void Teacher::acquire(const cv::Mat& grey, const cv::Mat& bgr, const FloorCamera& cam) {
  const bool starved = !out_.servoable;
  // Point markers, in the cells that hold none.
  if (starved || out_.patches < config_.refill_below) acquire_points(grey, cam, starved);
  lap(TeachStageTimes::AcquirePoints);
  acquire_landmarks(grey, bgr, cam, starved);
  lap(TeachStageTimes::AcquireLandmarks);
}

void Teacher::acquire_points(const cv::Mat& grey, const FloorCamera& cam, bool starved) {
  const int cols = config_.grid_cols, rows = config_.grid_rows;
  for (int cy = 0; cy < rows; ++cy)
    for (int cx = 0; cx < cols; ++cx) {
      const std::size_t cell = static_cast<std::size_t>(cy * cols + cx);
      const cv::Rect box(cx * grey.cols / cols, cy * grey.rows / rows, (cx + 1) * grey.cols / cols - cx * grey.cols / cols,
                         (cy + 1) * grey.rows / rows - cy * grey.rows / rows);
      bool held = false;
      for (const auto& s : patches_) held |= s.active && box.contains(s.marker.state.position);
      if (held) continue;
      if (frames_ < cell_wait_[cell] && !starved) continue;
      int taken = 0;
      out_.searched = true;
      for (const cv::Point2f centre : patch_search_.patch_centres(grey, box)) {
        if (near_point_marker(centre)) continue;
        auto slot = std::find_if(patches_.begin(), patches_.end(), [](const PatchSlot& s) { return !s.active; });
        if (slot == patches_.end()) break;
        // The lost marker's descriptor: unless a key scene (or the last few
        // frames' views) still holds it, the tracker reuses its buffer.
        slot->marker.descriptor.patch.release();
        if (!slot->tracker.init(pyramid_, centre)) continue;
        slot->active = true;
        slot->marker.id = next_marker_id_++;
        slot->marker.kind = MarkerKind::SsdPatch;
        // A copy of the tracker's own: the tracker's buffer stays its own
        // (reused at its next init), key scenes hold the pool's.
        slot->marker.descriptor.patch = pooled(templates_, slot->tracker.descriptor());
        auto& st = slot->marker.state;
        st.position = centre;
        st.size = static_cast<float>(config_.ssd.patch);
        st.angle = 0.0f;
        st.confidence = 1.0f;
        st.tracked = true;
        slot->first = sighting(slot->marker.id, cam, st);
        ++taken;
        ++out_.acquired;
      }
      cell_wait_[cell] = taken == 0 ? frames_ + static_cast<uint64_t>(config_.cell_retry_frames) : 0;
    }
}

void Teacher::acquire_landmarks(const cv::Mat& grey, const cv::Mat& bgr, const FloorCamera& cam, bool starved) {
  // Rectangles and colour patches: one part of the search (TeacherConfig).
  if (!starved && config_.landmark_period > 1 && frames_ % static_cast<uint64_t>(config_.landmark_period) == 0) return;
  const bool rect_free = std::any_of(rectangles_.begin(), rectangles_.end(), [](const auto& s) { return !s.active; });
  const bool colour_free =
      !bgr.empty() && std::any_of(colours_.begin(), colours_.end(), [](const auto& s) { return !s.active; });
  const int bands = std::max(1, config_.landmark_bands), parts = bands + 1;
  int part = -1;
  for (int i = 0; i < parts && part < 0; ++i) {
    const int p = (landmark_part_ + i) % parts;
    if (p == bands ? colour_free : rect_free) part = p;
  }
  if (part < 0) return;
  landmark_part_ = (part + 1) % parts;
  out_.searched = true;
  std::span<const Marker> finds;
  cv::Rect band(0, 0, grey.cols, grey.rows);
  if (part == bands) {
    finds = colour_search_.find(grey, bgr);
  } else {
    if (bands > 1) {
      const int width = std::clamp(static_cast<int>(std::lround(config_.landmark_band_width * grey.cols)), 1, grey.cols);
      band.x = part * (grey.cols - width) / (bands - 1);
      band.width = width;
    }
    // Rectangles on colour edges (search.colour_rectangles) need the colour.
    finds = landmark_search_.find(grey, config_.search.colour_rectangles ? bgr : cv::Mat(), band);
  }
  const auto margin = static_cast<float>(config_.landmark_band_margin_px);
  const auto clear_of_band_edges = [&](const Marker& m) {
    const cv::Rect box = box_of(m.state.corners);
    return (band.x == 0 || static_cast<float>(box.x) >= static_cast<float>(band.x) + margin) &&
           (band.x + band.width == grey.cols ||
            static_cast<float>(box.x + box.width) <= static_cast<float>(band.x + band.width) - margin);
  };
  for (const Marker& found : finds) {
    if (found.kind == MarkerKind::Rectangle) {
      const bool known = std::any_of(rectangles_.begin(), rectangles_.end(), [&](const RectangleSlot& s) {
        return s.active && inside_quad(s.marker.state.corners, found.state.position);
      });
      auto slot = std::find_if(rectangles_.begin(), rectangles_.end(), [](const auto& s) { return !s.active; });
      if (known || slot == rectangles_.end() || !clear_of_band_edges(found)) continue;
      // A rectangle found on colour edges is tracked on them (bgr).
      slot->tracker.init(grey, bgr, found_of(found));
      slot->active = true;
      slot->lost = 0;
      slot->marker = slot->tracker.marker();
      slot->marker.descriptor.colour_edges = slot->tracker.colour_edges();
      slot->marker.id = next_marker_id_++;
      slot->marker.state.tracked = true;
      slot->first = sighting(slot->marker.id, cam, slot->marker.state);
      ++out_.acquired;
    } else if (found.kind == MarkerKind::ColourPatch) {
      const bool known = std::any_of(colours_.begin(), colours_.end(), [&](const ColourSlot& s) {
        return s.active && box_of(s.marker.state.corners).contains(found.state.position);
      });
      auto slot = std::find_if(colours_.begin(), colours_.end(), [](const auto& s) { return !s.active; });
      if (known || slot == colours_.end()) continue;
      const cv::Rect box = box_of(found.state.corners);
      if (!slot->tracker.init(bgr, box)) continue;
      slot->active = true;
      slot->marker = found;
      // The search overwrites its markers next time; key scenes keep this one.
      slot->marker.descriptor.hs_histogram = pooled(histograms_, found.descriptor.hs_histogram);
      slot->marker.id = next_marker_id_++;
      slot->first = sighting(slot->marker.id, cam, slot->marker.state);
      ++out_.acquired;
    }
  }
}

void Teacher::begin_step() {
  out_.times = {};
  recorded_.clear();
  out_.recorded = {};
}

void Teacher::note_recorded(std::size_t before) {
  const auto& keys = builder_.map().key_scenes;
  for (std::size_t i = before; i < keys.size(); ++i) recorded_.push_back(keys[i].id);
}

void Teacher::finish_step() {
  const std::size_t past = builder_.past_reserve() + spilled_;
  out_.past_reserve_began = out_.past_reserve == 0 && past > 0;
  out_.past_reserve = past;
  out_.proposal = builder_.proposal();
  out_.recorded = {recorded_.data(), recorded_.size()};
  out_.scene = &scene_;
}

const TeachStep& Teacher::step(const cv::Mat& grey, const cv::Mat& bgr, TeachFrame frame) {
  CV_Assert(grey.type() == CV_8UC1);
  if (config_.time_stages) lap_ms_ = thread_cpu_ms();
  begin_step();
  ++frames_;
  out_.acquired = out_.lost = 0;
  out_.searched = false;
  const FloorCamera cam = floor_camera(frame.pose, camera_.mount_forward_m);
  last_grey_ = grey;
  // The colour trackers' working buffers belong to the calling thread (the
  // tracking loop's, not the one that built this Teacher): sized at the
  // first frame, before any colour patch, so that one costs nothing later.
  if (!bgr.empty() && !colours_.empty()) colours_.front().tracker.reserve(bgr.size());
  pyramid_.build(grey, config_.ssd.levels);
  lap(TeachStageTimes::Pyramid);
  track(grey, bgr);
  gather();
  lap(TeachStageTimes::Gather);
  acquire(grey, bgr, cam);
  if (out_.acquired > 0) gather();
  lap(TeachStageTimes::Gather);
  out_.points.frame_seq = frame.seq;
  scene_.frame_seq = frame.seq;

  const std::size_t before = builder_.map().key_scenes.size();
  builder_.odometry(frame.stamp_s, frame.pose);
  frame.grey = &grey;
  const auto changes = selector_.step(scene_, frame);
  lap(TeachStageTimes::Select);
  for (const auto& change : changes) builder_.scene_change(*change.viewed, change.reason);
  note_recorded(before);
  finish_step();
  lap(TeachStageTimes::Build);
  return out_;
}

// The appearance hysteresis keeps flicker from making key scenes; an
// operator's MARK is no flicker. Marked just after markers were taken (a
// patch lost and replaced, or the run's start), the confirmed ones alone can
// leave the place's key scene unservoable, so the mark records every marker
// tracked in the frame.
const ViewedScene& Teacher::marked_view() {
  const ViewedScene& current = selector_.current();
  ViewedScene& v = mark_view_;
  v.scene.markers.clear();
  for (const auto& m : scene_.markers)
    if (m.state.tracked) v.scene.markers.push_back(m);
  v.scene.frame_seq = current.scene.frame_seq;
  v.frame_seq = current.frame_seq;
  v.stamp_s = current.stamp_s;
  v.file.assign(current.file);
  v.pose = current.pose;
  v.thumbnail = current.thumbnail;
  return v;
}

const TeachStep& Teacher::mark(const std::string& name) {
  begin_step();
  const std::size_t before = builder_.map().key_scenes.size();
  builder_.mark(name, marked_view());
  note_recorded(before);
  finish_step();
  return out_;
}

const TeachStep& Teacher::junction() {
  begin_step();
  const std::size_t before = builder_.map().key_scenes.size();
  builder_.scene_change(selector_.current(), Reason::Junction);
  note_recorded(before);
  finish_step();
  return out_;
}

const TeachStep& Teacher::stop() {
  begin_step();
  const std::size_t before = builder_.map().key_scenes.size();
  builder_.stop(selector_.current());
  note_recorded(before);
  finish_step();
  return out_;
}

const TeachStep& Teacher::confirm() {
  begin_step();
  builder_.confirm();
  finish_step();
  return out_;
}

const TeachStep& Teacher::reject() {
  begin_step();
  builder_.reject();
  finish_step();
  return out_;
}

// ---------------------------------------------------------------- markers

namespace {

// SSD templates are stored as grey levels: the normalised patch (zero mean,
// unit variance) at 32 levels per standard deviation around 128, which keeps
// +-4 sigma, far more than NCC needs.
constexpr float kPatchLevelsPerSigma = 32.0f;

}  // namespace

mapstore::Marker to_stored(const Marker& m, bool with_descriptor) {
  mapstore::Marker s;
  s.id = m.id;
  s.kind = static_cast<mapstore::MarkerKind>(m.kind);
  const auto& st = m.state;
  if (m.kind == MarkerKind::Rectangle) {
    for (int i = 0; i < 4; ++i) s.corners[i] = {st.corners[i].x, st.corners[i].y};
  } else {
    const float h = st.size / 2.0f;
    s.corners = {{{st.position.x - h, st.position.y - h}, {st.position.x + h, st.position.y - h},
                  {st.position.x + h, st.position.y + h}, {st.position.x - h, st.position.y + h}}};
  }
  if (with_descriptor || m.kind == MarkerKind::Rectangle) store_descriptor(m, s);
  return s;
}

void store_descriptor(const Marker& m, mapstore::Marker& s) {
  const auto& d = m.descriptor;
  switch (m.kind) {
    case MarkerKind::SsdPatch:
      if (!d.patch.empty() && d.patch.type() == CV_32F && d.patch.rows == d.patch.cols) {
        s.patch.side = static_cast<uint16_t>(d.patch.rows);
        std::vector<uint8_t>& px = s.patch.pixels.edit();
        px.resize(d.patch.total());
        for (int r = 0; r < d.patch.rows; ++r)
          for (int c = 0; c < d.patch.cols; ++c)
            px[static_cast<std::size_t>(r * d.patch.cols + c)] =
                cv::saturate_cast<uint8_t>(128.0f + kPatchLevelsPerSigma * d.patch.at<float>(r, c));
      }
      break;
    case MarkerKind::ColourPatch:
      if (!d.hs_histogram.empty() && d.hs_histogram.type() == CV_32F) {
        s.colour.hue_bins = static_cast<uint16_t>(d.hs_histogram.rows);
        s.colour.saturation_bins = static_cast<uint16_t>(d.hs_histogram.cols);
        std::vector<float>& h = s.colour.histogram.edit();
        h.resize(d.hs_histogram.total());
        for (int r = 0; r < d.hs_histogram.rows; ++r) {
          const float* row = d.hs_histogram.ptr<float>(r);
          std::copy(row, row + d.hs_histogram.cols, h.begin() + static_cast<std::ptrdiff_t>(r) * d.hs_histogram.cols);
        }
      }
      s.colour.area_px = d.area_px;
      break;
    case MarkerKind::Rectangle:
      s.rectangle = {d.aspect, d.interior_mean, d.interior_stddev, d.edge_contrast, d.colour_edges};
      break;
  }
}

Marker from_stored(const mapstore::Marker& s) {
  Marker m;
  m.id = s.id;
  m.kind = static_cast<MarkerKind>(s.kind);
  cv::Point2f centre(0, 0);
  for (int i = 0; i < 4; ++i) {
    m.state.corners[i] = {s.corners[i].x, s.corners[i].y};
    centre += m.state.corners[i] * 0.25f;
  }
  m.state.position = centre;
  m.state.size = static_cast<float>(cv::norm(m.state.corners[1] - m.state.corners[0]));
  m.state.tracked = true;
  m.state.confidence = 1.0f;
  auto& d = m.descriptor;
  switch (s.kind) {
    case mapstore::MarkerKind::SsdPatch:
      if (s.patch.side > 0) {
        cv::Mat grey(s.patch.side, s.patch.side, CV_8U, const_cast<uint8_t*>(s.patch.pixels.data()));
        grey.convertTo(d.patch, CV_32F, 1.0 / kPatchLevelsPerSigma, -128.0 / kPatchLevelsPerSigma);
        // Quantisation moved the mean and scale a little: normalise again.
        cv::Scalar mean, sd;
        cv::meanStdDev(d.patch, mean, sd);
        d.patch = (d.patch - mean[0]) / std::max(1e-3, sd[0]);
      }
      break;
    case mapstore::MarkerKind::ColourPatch:
      if (!s.colour.histogram.empty())
        d.hs_histogram = cv::Mat(s.colour.hue_bins, s.colour.saturation_bins, CV_32F,
                                 const_cast<float*>(s.colour.histogram.data()))
                             .clone();
      d.area_px = s.colour.area_px;
      break;
    case mapstore::MarkerKind::Rectangle:
      d.aspect = s.rectangle.aspect;
      d.interior_mean = s.rectangle.interior_mean;
      d.interior_stddev = s.rectangle.interior_stddev;
      d.edge_contrast = s.rectangle.edge_contrast;
      d.colour_edges = s.rectangle.colour_edges;
      break;
  }
  return m;
}

}  // namespace pipeline
