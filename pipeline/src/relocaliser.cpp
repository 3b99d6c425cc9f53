// Relocaliser: see pipeline/relocaliser.hpp.
#include "pipeline/relocaliser.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>

#include "pipeline/ssd_tracker.hpp"
#include "pipeline/teacher.hpp"
#include "relocaliser_offset.hpp"

namespace pipeline {
namespace {

constexpr int kRefinePx = 5;  // the fine search's reach around a candidate corner

// Sub-pixel offset of a peak from the parabola through it and its two
// neighbours, in [-0.5, 0.5].
float parabola(float left, float centre, float right) {
  const float den = left - 2.0f * centre + right;
  if (!(std::abs(den) > 1e-6f)) return 0.0f;
  return std::clamp(0.5f * (left - right) / den, -0.5f, 0.5f);
}

}  // namespace

Relocaliser::Relocaliser(const mapstore::Map& map, const CameraModel& camera, RelocaliserConfig config)
    : map_(map),
      camera_(camera),
      config_(std::move(config)),
      solver_(std::make_unique<OffsetSolver>(camera_.focal_px())),
      search_([&] {
        MarkerSearchConfig s = config_.search;
        s.max_patches = 0;  // SSD markers are searched for by their own templates
        return s;
      }()) {
  search_.set_calibration(camera_.K, camera_.dist, cv::Size(camera_.width, camera_.height));
  for (const auto& k : map_.key_scenes) {
    Scene s;
    s.frame_seq = k.frame.seq;
    for (const auto& m : k.markers) {
      s.markers.push_back(from_stored(m));
      if (m.kind != mapstore::MarkerKind::SsdPatch || m.patch.side == 0 ||
          m.patch.pixels.size() != static_cast<std::size_t>(m.patch.side) * m.patch.side)
        continue;
      const bool known = std::any_of(templates_.begin(), templates_.end(), [&](const Template& t) { return t.marker == m.id; });
      if (known) continue;
      Template t;
      t.marker = m.id;
      t.pixels = cv::Mat(m.patch.side, m.patch.side, CV_8UC1, const_cast<uint8_t*>(m.patch.pixels.data())).clone();
      cv::Mat f;
      t.pixels.convertTo(f, CV_32F);
      cv::Scalar mean, sd;
      cv::meanStdDev(f, mean, sd);
      if (!(sd[0] > 1e-3)) continue;  // a flat template finds nothing
      t.normalised = cv::Mat((f - mean[0]) / sd[0]).reshape(1, 1);
      templates_.push_back(std::move(t));
      if (std::none_of(candidates_.begin(), candidates_.end(), [&](const auto& c) { return c.first == m.patch.side; }))
        candidates_.emplace_back(m.patch.side, cv::Mat());
    }
    key_scenes_.push_back(std::move(s));
    const auto& t = k.thumbnail;
    thumbnails_.push_back(t.width > 0 && t.height > 0 && t.pixels.size() == static_cast<std::size_t>(t.width) * t.height
                              ? cv::Mat(t.height, t.width, CV_8UC1, const_cast<uint8_t*>(t.pixels.data())).clone()
                              : cv::Mat());
  }
}

float Relocaliser::thumbnail_similarity(std::size_t i, const cv::Mat& grey) {
  const cv::Mat& key = thumbnails_[i];
  const int m = config_.thumbnail_shift_px;
  if (key.empty()) return 1.0f;
  if (key.cols <= 2 * m + 4 || key.rows <= 2 * m + 4) return 1.0f;
  if (view_thumb_.size() != key.size()) cv::resize(grey, view_thumb_, key.size(), 0, 0, cv::INTER_AREA);
  // The key thumbnail's centre over every shift of up to m pixels.
  cv::matchTemplate(view_thumb_, key(cv::Rect(m, m, key.cols - 2 * m, key.rows - 2 * m)), thumb_ncc_,
                    cv::TM_CCOEFF_NORMED);
  double best = 0.0;
  cv::minMaxLoc(thumb_ncc_, nullptr, &best);
  return static_cast<float>(std::max(0.0, best));
}

void Relocaliser::find_candidates(const cv::Mat& grey) {
  corners_.clear();
  // Block size 7, as patch selection (ssd_tracker.cpp) picked the stored ones.
  cv::goodFeaturesToTrack(grey, corners_, config_.max_candidates, config_.candidate_quality,
                          config_.candidate_spacing_px, cv::noArray(), 7);
  for (auto& [side, rows] : candidates_) {
    rows.create(static_cast<int>(corners_.size()), side * side, CV_32F);
    for (std::size_t i = 0; i < corners_.size(); ++i) {
      const cv::Mat p = normalised_patch(grey, corners_[i], side);
      cv::Mat row = rows.row(static_cast<int>(i));
      if (p.empty())
        row.setTo(0.0f);  // off the image: correlates with nothing
      else
        p.reshape(1, 1).copyTo(row);
    }
  }
}

std::optional<cv::Point2f> Relocaliser::find_template(const cv::Mat& grey, const Template& t) {
  const int side = t.pixels.cols;
  const cv::Mat* rows = nullptr;
  for (const auto& [s, r] : candidates_)
    if (s == side) rows = &r;
  if (rows == nullptr || rows->rows == 0) return {};
  // Coarse: the template against every candidate corner (both normalised,
  // so the mean product is the NCC).
  cv::gemm(t.normalised, *rows, 1.0 / (side * side), cv::noArray(), 0.0, scores_, cv::GEMM_2_T);
  int best = -1, second = -1;
  for (int i = 0; i < scores_.cols; ++i) {
    const float v = scores_.at<float>(0, i);
    if (best < 0 || v > scores_.at<float>(0, best)) best = i;
  }
  if (best < 0 || !(scores_.at<float>(0, best) >= config_.min_coarse_ncc)) return {};
  for (int i = 0; i < scores_.cols; ++i)
    if (cv::norm(corners_[static_cast<std::size_t>(i)] - corners_[static_cast<std::size_t>(best)]) > side &&
        (second < 0 || scores_.at<float>(0, i) > scores_.at<float>(0, second)))
      second = i;
  // A repeated texture: another place correlates nearly as well. Dropped
  // rather than guessed.
  if (second >= 0 && scores_.at<float>(0, second) > scores_.at<float>(0, best) - config_.ambiguity_margin) return {};
  // Fine: every position near the corner at full resolution, sub-pixel.
  const cv::Point2f c = corners_[static_cast<std::size_t>(best)];
  const int x0 = cvRound(c.x) - side / 2 - kRefinePx, y0 = cvRound(c.y) - side / 2 - kRefinePx;
  const cv::Rect win = cv::Rect(x0, y0, side + 2 * kRefinePx, side + 2 * kRefinePx) & cv::Rect(0, 0, grey.cols, grey.rows);
  if (win.width < side || win.height < side) return {};
  cv::matchTemplate(grey(win), t.pixels, fine_, cv::TM_CCOEFF_NORMED);
  double v = 0.0;
  cv::Point at;
  cv::minMaxLoc(fine_, nullptr, &v, nullptr, &at);
  if (!(v >= config_.min_template_ncc)) return {};
  cv::Point2f sub(static_cast<float>(at.x), static_cast<float>(at.y));
  if (at.x > 0 && at.x + 1 < fine_.cols)
    sub.x += parabola(fine_.at<float>(at.y, at.x - 1), fine_.at<float>(at.y, at.x), fine_.at<float>(at.y, at.x + 1));
  if (at.y > 0 && at.y + 1 < fine_.rows)
    sub.y += parabola(fine_.at<float>(at.y - 1, at.x), fine_.at<float>(at.y, at.x), fine_.at<float>(at.y + 1, at.x));
  const float h = static_cast<float>(side - 1) / 2.0f;
  return sub + cv::Point2f(static_cast<float>(win.x) + h, static_cast<float>(win.y) + h);
}

Relocalisation Relocaliser::locate(const cv::Mat& grey, const cv::Mat& bgr) {
  Relocalisation out;
  if (grey.empty() || grey.type() != CV_8UC1) return out;
  // The view's markers: every stored SSD template where it correlates
  // best (when found, unambiguous), then the view's own rectangles and
  // colour patches.
  Scene view;
  std::vector<std::pair<uint32_t, int>> ssd_index;  // stored marker id -> index in view.markers
  find_candidates(grey);
  view_thumb_.release();
  for (const auto& t : templates_) {
    const auto found = find_template(grey, t);
    if (!found) continue;
    Marker m = describe_patch(grey, *found, t.pixels.cols, static_cast<uint32_t>(view.markers.size()));
    if (m.descriptor.patch.empty()) continue;
    ssd_index.emplace_back(t.marker, static_cast<int>(view.markers.size()));
    view.markers.push_back(std::move(m));
  }
  const std::size_t first_landmark = view.markers.size();
  for (auto& m : search_.search(grey, bgr)) {
    m.id = static_cast<uint32_t>(view.markers.size());
    view.markers.push_back(std::move(m));
  }
  // Each key scene against the view's finds of its own markers and the
  // view's landmarks.
  for (std::size_t i = 0; i < map_.key_scenes.size(); ++i) {
    const mapstore::KeyScene& k = map_.key_scenes[i];
    const Scene& key = key_scenes_[i];
    if (key.markers.empty()) continue;
    Scene sub;
    for (const auto& m : key.markers)
      for (const auto& [id, index] : ssd_index)
        if (id == m.id) sub.markers.push_back(view.markers[static_cast<std::size_t>(index)]);
    sub.markers.insert(sub.markers.end(), view.markers.begin() + static_cast<std::ptrdiff_t>(first_landmark),
                       view.markers.end());
    const Equivalence eq = equivalent(sub, key, config_.equivalence);
    if (eq.matches.empty()) continue;
    KeySceneMatch km;
    km.key_scene = k.id;
    km.markers = static_cast<int>(key.markers.size());
    km.matched = static_cast<int>(eq.matches.size());
    km.matches = eq.matches;
    double sim = 0.0;
    for (const auto& mm : eq.matches) sim += mm.similarity;
    const double fraction = static_cast<double>(km.matched) / km.markers;
    km.thumbnail_ncc = thumbnail_similarity(i, grey);
    km.score = static_cast<float>(fraction * sim / km.matched * km.thumbnail_ncc);
    km.equivalent = eq.equivalent && fraction >= config_.min_key_fraction && km.thumbnail_ncc >= config_.min_thumbnail_ncc;
    out.ranked.push_back(std::move(km));  // matches' `a` are view.markers ids: sub keeps them
  }
  std::stable_sort(out.ranked.begin(), out.ranked.end(), [](const KeySceneMatch& a, const KeySceneMatch& b) {
    if (a.equivalent != b.equivalent) return a.equivalent;
    return a.score > b.score;
  });
  if (out.ranked.empty() || !out.ranked.front().equivalent) return out;
  const KeySceneMatch& best = out.ranked.front();
  out.key_scene = best.key_scene;
  out.score = best.score;
  out.offset = offset(*map_.key_scene(best.key_scene), best, view);
  return out;
}

PlanarOffset Relocaliser::offset(const mapstore::KeyScene& k, const KeySceneMatch& m, const Scene& view) {
  solver_->reset();
  double bearing_sum = 0.0;
  int bearings = 0;
  for (const auto& mm : m.matches) {
    const Marker* v = view.find(mm.a);
    const mapstore::Marker* stored = nullptr;
    for (const auto& s : k.markers)
      if (s.id == mm.b) stored = &s;
    if (v == nullptr || stored == nullptr) continue;
    const Marker key = from_stored(*stored);
    const cv::Point2d lk = camera_.level(key.state.position), lv = camera_.level(v->state.position);
    if (!std::isfinite(lk.x + lk.y + lv.x + lv.y)) continue;
    bearing_sum += std::atan(lv.x) - std::atan(lk.x);
    ++bearings;
    // Point markers with a depth from the teach run's baseline (a
    // rectangle's stored depth is the mean of its corners', not a point's).
    if (stored->kind != mapstore::MarkerKind::Rectangle && stored->depth.known) solver_->add(lk, stored->depth, lv);
  }
  PlanarOffset o;
  if (solver_->solve(config_.min_offset_points, o)) return o;
  // No metric offset: a turn alone moves every bearing by the yaw.
  o.method = "bearing";
  o.points = bearings;
  o.yaw_rad = bearings > 0 ? bearing_sum / bearings : 0.0;
  return o;
}

Relocaliser::~Relocaliser() = default;

}  // namespace pipeline
