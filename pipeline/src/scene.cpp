// Scene functions: see pipeline/scene.hpp.
#include "pipeline/scene.hpp"

#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>

#include "pipeline/colour_tracker.hpp"

namespace pipeline {

const Marker* Scene::find(uint32_t id) const {
  for (const auto& m : markers)
    if (m.id == id) return &m;
  return nullptr;
}

bool supports_servoing(const Scene& s, const SceneConfig& c) {
  // Principal spreads of the point set from its 2x2 covariance in closed
  // form (what cv::PCA gives, without its allocations: this runs per frame).
  double n = 0, sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0;
  for (const auto& m : s.markers) {
    if (!m.state.tracked) continue;
    if (m.kind == MarkerKind::Rectangle) return true;
    const double x = m.state.position.x, y = m.state.position.y;
    n += 1, sx += x, sy += y, sxx += x * x, syy += y * y, sxy += x * y;
  }
  if (n < c.min_points) return false;
  const double mx = sx / n, my = sy / n;
  const double cxx = sxx / n - mx * mx, cyy = syy / n - my * my, cxy = sxy / n - mx * my;
  const double half_trace = 0.5 * (cxx + cyy);
  const double root = std::sqrt(std::max(0.0, 0.25 * (cxx - cyy) * (cxx - cyy) + cxy * cxy));
  const double major = std::sqrt(std::max(0.0, half_trace + root));
  const double minor = std::sqrt(std::max(0.0, half_trace - root));
  return major >= c.min_extent_px && minor >= c.min_spread_px;
}

std::vector<SceneEvent> scene_events(const Scene& before, const Scene& after) {
  std::vector<SceneEvent> ev;
  auto tracked_in = [](const Scene& s, uint32_t id) {
    const Marker* m = s.find(id);
    return m && m->state.tracked;
  };
  for (const auto& m : after.markers)
    if (m.state.tracked && !tracked_in(before, m.id)) ev.push_back({SceneEvent::Appeared, m.id});
  for (const auto& m : before.markers)
    if (m.state.tracked && !tracked_in(after, m.id)) ev.push_back({SceneEvent::Disappeared, m.id});
  return ev;
}

double descriptor_similarity(const Marker& a, const Marker& b) {
  if (a.kind != b.kind) return 0.0;
  const MarkerDescriptor& x = a.descriptor;
  const MarkerDescriptor& y = b.descriptor;
  switch (a.kind) {
    case MarkerKind::SsdPatch: {
      if (x.patch.empty() || x.patch.size() != y.patch.size()) return 0.0;
      // Both are zero-mean, unit-variance: the mean product is the NCC.
      const double ncc = x.patch.dot(y.patch) / static_cast<double>(x.patch.total());
      return std::max(0.0, ncc);
    }
    case MarkerKind::ColourPatch: {
      const double hist = histogram_similarity(x.hs_histogram, y.hs_histogram);
      const double size = x.area_px > 0 && y.area_px > 0 ? std::min(x.area_px, y.area_px) / std::max(x.area_px, y.area_px)
                                                          : 0.0;
      // Apparent size changes with distance; only gross differences count.
      return hist * std::min(1.0, 2.0 * std::sqrt(size));
    }
    case MarkerKind::Rectangle: {
      if (x.aspect <= 0 || y.aspect <= 0) return 0.0;
      const double aspect = std::min(x.aspect, y.aspect) / std::max(x.aspect, y.aspect);
      const double mean = 1.0 - std::min(1.0, std::abs(x.interior_mean - y.interior_mean) / 60.0);
      const double sd = 1.0 - std::min(1.0, std::abs(x.interior_stddev - y.interior_stddev) / 40.0);
      // Aspect ratio under perspective: within 25% is the same rectangle.
      const double a_score = std::clamp((aspect - 0.75) / 0.25, 0.0, 1.0);
      return a_score * (0.5 * mean + 0.5 * sd);
    }
  }
  return 0.0;
}

namespace {

// Least-squares 2-D similarity transform mapping p to q (Umeyama).
bool fit_similarity(const std::vector<cv::Point2d>& p, const std::vector<cv::Point2d>& q, cv::Matx23d& T) {
  const std::size_t n = p.size();
  if (n < 2) return false;
  cv::Point2d mp(0, 0), mq(0, 0);
  for (std::size_t i = 0; i < n; ++i) mp += p[i], mq += q[i];
  mp *= 1.0 / n;
  mq *= 1.0 / n;
  double sxx = 0, sxy = 0, var = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const cv::Point2d a = p[i] - mp, b = q[i] - mq;
    sxx += a.x * b.x + a.y * b.y;
    sxy += a.x * b.y - a.y * b.x;
    var += a.dot(a);
  }
  if (var < 1e-9) return false;
  const double c = sxx / var, s = sxy / var;  // scale * (cos, sin)
  T = cv::Matx23d(c, -s, mq.x - (c * mp.x - s * mp.y), s, c, mq.y - (s * mp.x + c * mp.y));
  return true;
}

cv::Point2d apply(const cv::Matx23d& T, cv::Point2d p) {
  return {T(0, 0) * p.x + T(0, 1) * p.y + T(0, 2), T(1, 0) * p.x + T(1, 1) * p.y + T(1, 2)};
}

// The points a marker contributes to the layout: a rectangle its corners,
// a point marker its position.
void layout_points(const Marker& m, std::vector<cv::Point2d>& out) {
  if (m.kind == MarkerKind::Rectangle)
    for (const auto& c : m.state.corners) out.emplace_back(c);
  else out.emplace_back(m.state.position);
}

}  // namespace

void EquivalenceScratch::reserve(std::size_t markers) {
  candidates.reserve(markers * markers);
  pairs.reserve(markers);
  inliers.reserve(markers);
  best.reserve(markers);
  p.reserve(4 * markers);
  q.reserve(4 * markers);
}

Equivalence equivalent(const Scene& s1, const Scene& s2, const EquivalenceConfig& c) {
  EquivalenceScratch scratch;
  Equivalence eq;
  equivalent(s1, s2, c, scratch, eq);
  return eq;
}

void equivalent(const Scene& s1, const Scene& s2, const EquivalenceConfig& c, EquivalenceScratch& w, Equivalence& eq) {
  eq.equivalent = false;
  eq.score = 0.0f;
  eq.matches.clear();
  eq.layout_residual_px = 0.0f;
  // Candidate pairs by descriptor, best first, one-to-one.
  std::vector<MarkerMatch>& cand = w.candidates;
  cand.clear();
  for (const auto& a : s1.markers)
    for (const auto& b : s2.markers) {
      const double sim = descriptor_similarity(a, b);
      if (sim >= c.min_similarity) cand.push_back({a.id, b.id, static_cast<float>(sim)});
    }
  std::sort(cand.begin(), cand.end(), [](const MarkerMatch& x, const MarkerMatch& y) { return x.similarity > y.similarity; });
  std::vector<MarkerMatch>& pairs = w.pairs;
  pairs.clear();
  for (const auto& m : cand) {
    bool used = false;
    for (const auto& p : pairs) used = used || p.a == m.a || p.b == m.b;
    if (!used) pairs.push_back(m);
  }
  if (pairs.empty()) return;
  // Layout: the similarity transform supported by the most pairs, from every
  // pair of pairs as a hypothesis (scenes hold tens of markers at most).
  std::vector<cv::Point2d>& p = w.p;
  std::vector<cv::Point2d>& q = w.q;
  auto points_of = [&](const MarkerMatch& m) {
    layout_points(*s1.find(m.a), p);
    layout_points(*s2.find(m.b), q);
  };
  std::vector<std::size_t>& in = w.inliers;
  std::vector<std::size_t>& best = w.best;
  auto inliers_for = [&](const cv::Matx23d& T) {
    in.clear();
    for (std::size_t k = 0; k < pairs.size(); ++k) {
      p.clear(), q.clear();
      points_of(pairs[k]);
      bool ok = p.size() == q.size();
      for (std::size_t i = 0; i < p.size() && ok; ++i) ok = cv::norm(apply(T, p[i]) - q[i]) <= c.layout_tolerance_px;
      if (ok) in.push_back(k);
    }
  };
  best.clear();
  for (std::size_t i = 0; i < pairs.size(); ++i)
    for (std::size_t j = i; j < pairs.size(); ++j) {
      p.clear(), q.clear();
      points_of(pairs[i]);
      if (j != i) points_of(pairs[j]);
      cv::Matx23d T;
      if (!fit_similarity(p, q, T)) continue;
      const double scale = std::hypot(T(0, 0), T(1, 0));
      if (scale > c.max_scale_change || scale < 1.0 / c.max_scale_change) continue;
      inliers_for(T);
      if (in.size() > best.size()) best.swap(in);
    }
  if (best.empty()) return;
  // Refit on every inlier and measure the residual.
  p.clear(), q.clear();
  for (std::size_t k : best) points_of(pairs[k]);
  cv::Matx23d T;
  if (!fit_similarity(p, q, T)) return;
  double ss = 0, sim = 0;
  for (std::size_t i = 0; i < p.size(); ++i) ss += std::pow(cv::norm(apply(T, p[i]) - q[i]), 2);
  for (std::size_t k : best) {
    eq.matches.push_back(pairs[k]);
    sim += pairs[k].similarity;
  }
  eq.layout_residual_px = static_cast<float>(std::sqrt(ss / static_cast<double>(p.size())));
  const std::size_t smaller = std::min(s1.markers.size(), s2.markers.size());
  const double fraction = static_cast<double>(best.size()) / static_cast<double>(std::max<std::size_t>(1, smaller));
  eq.score = static_cast<float>(std::min(1.0, fraction) * sim / static_cast<double>(best.size()));
  eq.equivalent = static_cast<int>(best.size()) >= c.min_matched_markers && fraction >= c.min_matched_fraction;
}

}  // namespace pipeline
