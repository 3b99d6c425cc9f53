// Teaching: the scene-change rule with hysteresis, the Figure 1 map builder,
// and the conversion of markers to the stored form (see pipeline/teacher.hpp).
#include "pipeline/teacher.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cassert>
#include <cmath>

namespace pipeline {

using mapstore::Reason;

// ---------------------------------------------------------------- selector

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
    cv::resize(*frame.grey, v.thumbnail, v.thumbnail.size(), 0, 0, cv::INTER_AREA);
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
    scenes_.emplace_back(k.id, std::move(s));
    next_key_scene_ = std::max(next_key_scene_, k.id + 1);
  }
  for (const auto& s : map_.sequences) next_sequence_ = std::max(next_sequence_, s.id + 1);
  for (const auto& l : map_.locations) next_location_ = std::max(next_location_, l.id + 1);
  trail_.reserve(1024);
}

const Scene* MapBuilder::scene_of(uint32_t key_scene) const {
  for (const auto& [id, s] : scenes_)
    if (id == key_scene) return &s;
  return nullptr;
}

void MapBuilder::odometry(double t_s, const mapstore::Pose& pose) {
  if (!trail_.empty()) {
    const auto& b = trail_.back();
    if (std::hypot(pose.x_m - b.x_m, pose.y_m - b.y_m) < config_.odometry_step_m) return;
  }
  trail_.push_back({t_s, static_cast<float>(pose.x_m), static_cast<float>(pose.y_m),
                    static_cast<float>(pose.steer_rad), static_cast<float>(pose.turret_rad)});
}

void MapBuilder::start_sequence() {
  s_new_ = next_sequence_++;
  s_new_started_ = true;
}

uint32_t MapBuilder::record(const ViewedScene& viewed, Reason reason) {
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
  for (const auto& m : viewed.scene.markers) k.markers.push_back(to_stored(m));
  if (!viewed.thumbnail.empty() && viewed.thumbnail.isContinuous()) {
    k.thumbnail.width = static_cast<uint16_t>(viewed.thumbnail.cols);
    k.thumbnail.height = static_cast<uint16_t>(viewed.thumbnail.rows);
    k.thumbnail.pixels.assign(viewed.thumbnail.datastart, viewed.thumbnail.dataend);
  }
  // The odometry before a sequence's first key scene leads nowhere in it.
  const std::span<const mapstore::OdometrySample> trail =
      first ? std::span<const mapstore::OdometrySample>{} : std::span<const mapstore::OdometrySample>(trail_);
  const std::string err = map_.add_key_scene(k, true, trail);
  assert(err.empty() && "the builder made an edit the map refuses");
  (void)err;
  if (sink_ != nullptr) sink_->key_scene(k, true, trail);
  scenes_.emplace_back(k.id, viewed.scene);
  trail_.clear();
  return k.id;
}

std::vector<uint32_t> MapBuilder::successors(uint32_t key_scene) const {
  std::vector<uint32_t> equivalents{key_scene};
  for (const auto& l : map_.locations)
    if (std::find(l.key_scenes.begin(), l.key_scenes.end(), key_scene) != l.key_scenes.end())
      for (uint32_t k : l.key_scenes)
        if (std::find(equivalents.begin(), equivalents.end(), k) == equivalents.end()) equivalents.push_back(k);
  std::vector<uint32_t> next;
  for (const auto& s : map_.sequences)
    for (std::size_t i = 0; i + 1 < s.key_scenes.size(); ++i)
      if (std::find(equivalents.begin(), equivalents.end(), s.key_scenes[i]) != equivalents.end() &&
          std::find(next.begin(), next.end(), s.key_scenes[i + 1]) == next.end())
        next.push_back(s.key_scenes[i + 1]);
  return next;
}

void MapBuilder::split_at(uint32_t key_scene) {
  for (const auto& s : map_.sequences) {
    const auto it = std::find(s.key_scenes.begin(), s.key_scenes.end(), key_scene);
    if (it == s.key_scenes.end() || it == s.key_scenes.begin() || it + 1 == s.key_scenes.end()) continue;
    const uint32_t seq = s.id, index = static_cast<uint32_t>(it - s.key_scenes.begin()), part = next_sequence_++;
    const std::string err = map_.split(seq, index, part);  // invalidates `s`
    assert(err.empty());
    (void)err;
    if (sink_ != nullptr) sink_->split(seq, index, part);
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
  (void)err;
  if (sink_ != nullptr) sink_->location(l);
}

void MapBuilder::scene_change(const ViewedScene& viewed, Reason reason) {
  if (familiar_) {
    // Following: s_viewed = some s in P moves P on. A change that still
    // matches s_i (an event the taught run did not have) keeps following.
    std::optional<uint32_t> best;
    float best_score = -1.0f;
    std::vector<uint32_t> candidates = possible_;
    candidates.push_back(s_i_);
    for (uint32_t c : candidates) {
      const Scene* key = scene_of(c);
      if (key == nullptr) continue;
      const Equivalence e = matcher_(viewed.scene, *key);
      if (e.equivalent && e.score > best_score) {
        best = c;
        best_score = e.score;
      }
    }
    if (best) {
      if (*best != s_i_) trail_.clear();
      s_i_ = *best;
      possible_ = successors(s_i_);
      return;
    }
    diverge(viewed, reason);
    return;
  }
  const uint32_t id = record(viewed, reason);
  // Unfamiliar: propose the best equivalent key scene anywhere in the map,
  // except the viewed one and the most recent of the sequence being
  // recorded (a loop needs to have gone somewhere first).
  std::vector<uint32_t> recent;
  if (const auto* s = map_.sequence(s_new_)) {
    const std::size_t n = s->key_scenes.size(), gap = static_cast<std::size_t>(std::max(config_.loop_min_gap, 0)) + 1;
    recent.assign(s->key_scenes.begin() + static_cast<std::ptrdiff_t>(n - std::min(n, gap)), s->key_scenes.end());
  }
  proposal_.reset();
  for (const auto& [k, scene] : scenes_) {
    if (std::find(recent.begin(), recent.end(), k) != recent.end()) continue;
    const Equivalence e = matcher_(viewed.scene, scene);
    if (e.equivalent && e.score >= config_.propose_score && (!proposal_ || e.score > proposal_->score))
      proposal_ = Proposal{id, k, e.score};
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
  possible_ = successors(s_i);
  trail_.clear();
}

void MapBuilder::diverge(const ViewedScene& viewed, Reason reason) {
  // We left the followed sequence after s_i: s_i becomes a choice point and
  // S_new = (s_i, s_viewed) starts there.
  split_at(s_i_);
  add_to_location(s_i_, std::nullopt, mapstore::LocationKind::Divergence);
  familiar_ = false;
  possible_.clear();
  start_sequence();
  const std::string err = map_.append(s_new_, s_i_, {});
  assert(err.empty());
  (void)err;
  if (sink_ != nullptr) sink_->append(s_new_, s_i_, {});
  record(viewed, reason);
}

void MapBuilder::mark(const std::string& name, const ViewedScene& viewed) {
  const uint32_t key = familiar_ ? s_i_ : record(viewed, Reason::Mark);
  const mapstore::Place p{name, key};
  const std::string err = map_.put_place(p);
  assert(err.empty());
  (void)err;
  if (sink_ != nullptr) sink_->place(p);
}

void MapBuilder::stop(const ViewedScene& viewed) {
  if (!familiar_) record(viewed, Reason::End);
  proposal_.reset();
}

// ---------------------------------------------------------------- markers

namespace {

// SSD templates are stored as grey levels: the normalised patch (zero mean,
// unit variance) at 32 levels per standard deviation around 128, which keeps
// +-4 sigma, far more than NCC needs.
constexpr float kPatchLevelsPerSigma = 32.0f;

}  // namespace

mapstore::Marker to_stored(const Marker& m) {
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
  const auto& d = m.descriptor;
  switch (m.kind) {
    case MarkerKind::SsdPatch:
      if (!d.patch.empty() && d.patch.type() == CV_32F && d.patch.rows == d.patch.cols) {
        s.patch.side = static_cast<uint16_t>(d.patch.rows);
        s.patch.pixels.resize(d.patch.total());
        for (int r = 0; r < d.patch.rows; ++r)
          for (int c = 0; c < d.patch.cols; ++c)
            s.patch.pixels[static_cast<std::size_t>(r * d.patch.cols + c)] =
                cv::saturate_cast<uint8_t>(128.0f + kPatchLevelsPerSigma * d.patch.at<float>(r, c));
      }
      break;
    case MarkerKind::ColourPatch:
      if (!d.hs_histogram.empty() && d.hs_histogram.type() == CV_32F) {
        s.colour.hue_bins = static_cast<uint16_t>(d.hs_histogram.rows);
        s.colour.saturation_bins = static_cast<uint16_t>(d.hs_histogram.cols);
        const cv::Mat h = d.hs_histogram.isContinuous() ? d.hs_histogram : d.hs_histogram.clone();
        s.colour.histogram.assign(h.ptr<float>(), h.ptr<float>() + h.total());
      }
      s.colour.area_px = d.area_px;
      break;
    case MarkerKind::Rectangle:
      s.rectangle = {d.aspect, d.interior_mean, d.interior_stddev, d.edge_contrast};
      break;
  }
  return s;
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
      break;
  }
  return m;
}

}  // namespace pipeline
