// RectangleFinder: see pipeline/rectangle_finder.hpp.
#include "pipeline/rectangle_finder.hpp"

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <numbers>

namespace pipeline {

namespace {

constexpr double kMaxRms = 0.9;  // px: a chain further from its line is not a straight edge
// The per-pixel direction test is this much looser than the fitted line's
// (along a slanted edge the per-pixel gradient direction scatters by ±12°),
// up to a limit: looser still admits texture that costs time and finds
// nothing (measured in navbench rect).
constexpr double kPixelSlackDeg = 10.0;
constexpr double kPixelMaxDeg = 65.0;
// The undistortion map's node spacing, px: bilinear between nodes is within
// 0.01 px of the exact undistortion for the turret's lens and one with twice
// its distortion (tested), and the grid (150 KB at 640x480) stays in cache.
constexpr int kUndistortStep = 4;
// Corners of one kind a segment takes part in: the labelled set's frames
// need up to 42 (navbench rect).
constexpr std::size_t kMaxJunctions = 64;
// Straight pieces each way before merging (a 40x30 grid of lines makes
// about 2,500, broken at every crossing) and sides after it (the labelled
// set's frames make at most a few hundred): fixed, so that no image grows
// the lists in the tracking loop.
constexpr std::size_t kMaxPieces = 4096;
constexpr std::size_t kMaxSides = 1024;
// px along the axis: a piece this short, cut off near a corner, is merged by
// the longer piece's line (merge); a poster's left side was cut 25 px under
// its corner.
constexpr double kShortPiecePx = 30.0;

double deg2rad(double d) { return d * std::numbers::pi / 180.0; }

}  // namespace

bool RectangleFinder::Segment::fit() {
  const double det = n * stt - st * st;
  if (n < 3 || std::abs(det) < 1e-9) return false;
  a = (n * sts - st * ss) / det;
  b = (ss - a * st) / n;
  // Residual sum of squares of s - (a t + b).
  const double rss = sss - 2 * a * sts - 2 * b * ss + a * a * stt + 2 * a * b * st + n * b * b;
  strength = sg / n;
  grey_strength = sgg / n;
  // Distance across the line, not along the s axis: a steep line's points
  // lie further from it in s than they are from it.
  return rss / n / (1 + a * a) <= kMaxRms * kMaxRms;
}

float FoundRectangle::aspect() const {
  const double w = 0.5 * (cv::norm(corners[1] - corners[0]) + cv::norm(corners[2] - corners[3]));
  const double h = 0.5 * (cv::norm(corners[3] - corners[0]) + cv::norm(corners[2] - corners[1]));
  return h > 0 ? static_cast<float>(w / h) : 0.0f;
}

cv::Point2f FoundRectangle::centre() const { return (corners[0] + corners[1] + corners[2] + corners[3]) * 0.25f; }

RectangleFinder::RectangleFinder(RectangleFinderConfig config) : config_(config) {}

void RectangleFinder::set_calibration(const cv::Matx33d& K, const cv::Vec<double, 5>& dist, cv::Size size) {
  K_ = K;
  dist_ = dist;
  calibrated_size_ = size;
  // A node every kUndistortStep px, up to the first at or past the last pixel.
  const int nx = (size.width - 1 + kUndistortStep - 1) / kUndistortStep + 1;
  const int ny = (size.height - 1 + kUndistortStep - 1) / kUndistortStep + 1;
  std::vector<cv::Point2f> raw;
  raw.reserve(static_cast<std::size_t>(nx * ny));
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) raw.emplace_back(static_cast<float>(i * kUndistortStep), static_cast<float>(j * kUndistortStep));
  std::vector<cv::Point2f> und;
  cv::undistortPoints(raw, und, cv::Mat(K), cv::Mat(dist), cv::noArray(), cv::Mat(K));
  undistort_grid_ = cv::Mat(und, true).reshape(2, ny);
  calibrated_ = true;
  // The images' size is known now, off the tracking loop (navd: the
  // Teacher is made at teach start on the navigator's worker): the first
  // find() then allocates nothing.
  if (size != sized_for_) size_scratch(size);
}

cv::Point2f RectangleFinder::undistort(float x, float y) const {
  if (!calibrated_) return {x, y};
  const float gx = x * (1.0f / kUndistortStep), gy = y * (1.0f / kUndistortStep);
  const int i = std::clamp(static_cast<int>(gx), 0, undistort_grid_.cols - 2);
  const int j = std::clamp(static_cast<int>(gy), 0, undistort_grid_.rows - 2);
  const float fx = gx - static_cast<float>(i), fy = gy - static_cast<float>(j);
  const cv::Vec2f* r0 = undistort_grid_.ptr<cv::Vec2f>(j) + i;
  const cv::Vec2f* r1 = undistort_grid_.ptr<cv::Vec2f>(j + 1) + i;
  const cv::Vec2f top = r0[0] + fx * (r0[1] - r0[0]), bottom = r1[0] + fx * (r1[1] - r1[0]);
  const cv::Vec2f u = top + fy * (bottom - top);
  return {u[0], u[1]};
}

cv::Point2f RectangleFinder::distort(const cv::Point2d& u) const {
  if (!calibrated_) return cv::Point2f(u);
  const double x = (u.x - K_(0, 2)) / K_(0, 0), y = (u.y - K_(1, 2)) / K_(1, 1);
  const double r2 = x * x + y * y;
  const double radial = 1 + dist_[0] * r2 + dist_[1] * r2 * r2 + dist_[4] * r2 * r2 * r2;
  const double xd = x * radial + 2 * dist_[2] * x * y + dist_[3] * (r2 + 2 * x * x);
  const double yd = y * radial + dist_[2] * (r2 + 2 * y * y) + 2 * dist_[3] * x * y;
  return cv::Point2f(static_cast<float>(K_(0, 0) * xd + K_(0, 2)), static_cast<float>(K_(1, 1) * yd + K_(1, 2)));
}

// Every buffer the whole image can need, once per image size: edge points
// and chains at a generous density (a frame of texture may still grow them,
// once), segment and junction lists at their usual counts.
void RectangleFinder::size_scratch(cv::Size size) {
  sized_for_ = size;
  gx_.create(size, CV_16SC1);
  gy_.create(size, CV_16SC1);
  gxt_.create(size.width, size.height, CV_16SC1);
  gyt_.create(size.width, size.height, CV_16SC1);
  greyt_.create(size.width, size.height, CV_8UC1);
  ggx_.create(size, CV_16SC1);
  ggy_.create(size, CV_16SC1);
  ggyt_.create(size.width, size.height, CV_16SC1);
  const auto side = static_cast<std::size_t>(std::max(size.width, size.height));
  colour_rows_.reserve(4 * 3 * static_cast<std::size_t>(size.width + 2));
  const auto area = static_cast<std::size_t>(size.area());
  prev_.reserve(side), prev2_.reserve(side), cur_.reserve(side), candidate_.reserve(3 * (side + 16));
  points_.reserve(area / 4), sorted_.reserve(area / 4);
  chains_.reserve(area / 16), chain_start_.reserve(area / 16 + 1), fill_.reserve(area / 16);
  vertical_.reserve(kMaxPieces), horizontal_.reserve(kMaxPieces), dead_.reserve(kMaxPieces);
  br_mark_.reserve(kMaxSides), top_cost_.reserve(kMaxSides), top_order_.reserve(kMaxSides);
  // Markers and as many quads with T corners (assemble).
  const auto results = static_cast<std::size_t>(2 * std::max(0, config_.max_results));
  results_.reserve(results), t_result_.reserve(results), content_.reserve(results);
  candidates_.reserve(static_cast<std::size_t>(std::max(0, config_.max_candidates)));
  for (auto* lists : {&tl_of_h_, &tr_of_h_, &bl_of_v_, &br_of_v_}) {
    lists->resize(kMaxSides);
    for (auto& l : *lists) l.reserve(kMaxJunctions);
  }
}

const std::vector<FoundRectangle>& RectangleFinder::find(const cv::Mat& grey) {
  return find(grey, cv::Rect(0, 0, grey.cols, grey.rows));
}

// Edge chains across rows: a pixel is an edge point when its gradient along
// the row (primary) is strong, dominates the other component within a loose
// tolerance, and is a local maximum along the row. Points link to the chain ending one row up (or
// two, bridging a one-row gap) whose course, continued, passes nearest them,
// so chains follow steep edges. Only the fitted line must meet `tan_tol`.
// `transposed` says the rows are image columns (the horizontal-edge pass);
// points are stored in absolute, undistorted image coordinates.
void RectangleFinder::extract(const cv::Mat& primary, const cv::Mat& secondary, const cv::Mat& grey_primary,
                              double tan_tol, bool transposed, cv::Point origin, std::vector<Segment>& out) {
  const int rows = primary.rows, cols = primary.cols;
  const int threshold = config_.edge_threshold;
  // The direction test in integers, scaled by 1024: |other| * 1024 <= |primary| * tan.
  const double pixel_deg = std::min(kPixelMaxDeg, std::atan(tan_tol) * 180.0 / std::numbers::pi + kPixelSlackDeg);
  const int tan_q = static_cast<int>(std::lround(std::tan(deg2rad(pixel_deg)) * 1024.0));
  // A steep side's course (px across per row, past the strict horizontal
  // tolerance) is followed with more room: the sub-pixel positions of a
  // steep edge's staircase jump by more than a pixel from row to row, and
  // its course, estimated from the blur of its corner at first, lags (a 57
  // degree door frame's top broke every four or five rows, into pieces too
  // short to keep). Only for a chain of five points or more: a younger one's
  // course is a corner's blur (two or three points stepping off a flat
  // edge), and with more room it took the edge on past its corner as a bend
  // (a facing poster's top was lost, split there). Chains of the
  // vertical-edge pass keep the fixed room.
  const float steep_course =
      transposed ? static_cast<float>(std::tan(deg2rad(config_.horizontal_tolerance_deg))) : 1e9f;
  chains_.clear();
  points_.clear();
  // Chain ids by column for this row and the two before; an entry is read
  // only where that row's candidate mask is set, so stale ones need no reset.
  prev_.resize(static_cast<std::size_t>(cols));
  prev2_.resize(static_cast<std::size_t>(cols));
  cur_.resize(static_cast<std::size_t>(cols));
  // Three rows of candidate masks, each with 8 clear bytes either side so
  // that words read around any column stay in the buffer and see no
  // candidate outside the row.
  const std::size_t stride = static_cast<std::size_t>(cols) + 16;
  candidate_.assign(3 * stride, 0);
  unsigned char* cand = candidate_.data() + 8;
  unsigned char* cand_prev = cand + stride;
  unsigned char* cand_prev2 = cand_prev + stride;
  static_assert(std::endian::native == std::endian::little, "a mask word's first byte is its lowest");
  for (int y = 0; y < rows; ++y) {
    const short* p = primary.ptr<short>(y);
    const short* s = secondary.ptr<short>(y);
    const short* g = grey_primary.empty() ? p : grey_primary.ptr<short>(y);
    // The tests that make a pixel an edge point, for the whole row at once
    // in a loop without branches (the compiler vectorises it): most pixels
    // of a textured wall pass the threshold, and testing them one by one
    // mispredicts.
    for (int x = 1; x < cols - 1; ++x) {
      const int v = p[x], pl = p[x - 1], pr = p[x + 1];
      const int mag = v < 0 ? -v : v;
      const int other = s[x] < 0 ? -s[x] : s[x];
      // Only a neighbour of the same sign can suppress: the two edges of a
      // thin dark border have opposite signs and both must survive.
      const int l = (pl > 0) == (v > 0) ? (pl < 0 ? -pl : pl) : 0;
      const int r = (pr > 0) == (v > 0) ? (pr < 0 ? -pr : pr) : 0;
      cand[x] = static_cast<unsigned char>((mag >= threshold) & (other * 1024 <= mag * tan_q) & (mag > l) & (mag >= r));
    }
    cand[0] = cand[cols - 1] = 0;
    // Eight pixels' bytes at a time, each set one in turn.
    for (int x0 = 0; x0 < cols; x0 += 8) {
      std::uint64_t word;
      std::memcpy(&word, cand + x0, sizeof word);
      for (; word != 0; word &= word - 1) {
        const int x = x0 + std::countr_zero(word) / 8;
        const int v = p[x];
        const int mag = v < 0 ? -v : v;
        const int l = (p[x - 1] > 0) == (v > 0) ? std::abs(p[x - 1]) : 0;
        const int r = (p[x + 1] > 0) == (v > 0) ? std::abs(p[x + 1]) : 0;
        const double denom = l - 2.0 * mag + r;
        const double sub = denom < 0 ? 0.5 * (l - r) / denom : 0.0;
        const int sign = v > 0 ? 1 : -1;
        const float here = static_cast<float>(x + sub);
        // The chain ending one row up, else two, whose course passes
        // nearest, within 0.5 + back/2 px (more on a steep course). A young chain has no course yet: it
        // may take a step of up to 2.5 px (an edge at 68° from the row
        // direction). Nearer columns first, so ties go to the leftmost.
        int id = -1;
        float best = 0;
        auto consider = [&](const std::vector<int>& ids, int xx, int back) {
          const int c = ids[static_cast<std::size_t>(xx)];
          const Chain& ch = chains_[static_cast<std::size_t>(c)];
          if (ch.sign != sign || ch.last_row != y - back) return;
          const float miss = std::abs(here - (ch.last_s + ch.slope * static_cast<float>(back)));
          const float steep = ch.count >= 5 ? std::max(0.0f, std::abs(ch.slope) - steep_course) : 0.0f;
          const float allowed =
              ch.count >= 3 ? 1.0f + 1.2f * steep + 0.5f * static_cast<float>(back - 1) : 2.5f * static_cast<float>(back);
          if (miss <= allowed && (id < 0 || miss < best)) {
            id = c;
            best = miss;
          }
        };
        std::uint64_t near;
        std::memcpy(&near, cand_prev + x - 3, sizeof near);
        for (near &= 0x00FFFFFFFFFFFFFFull; near != 0; near &= near - 1)
          consider(prev_, x - 3 + std::countr_zero(near) / 8, 1);
        if (id < 0) {
          std::memcpy(&near, cand_prev2 + x - 4, sizeof near);
          for (; near != 0; near &= near - 1) consider(prev2_, x - 4 + std::countr_zero(near) / 8, 2);
          if (cand_prev2[x + 4]) consider(prev2_, x + 4, 2);
        }
        if (id < 0) {
          id = static_cast<int>(chains_.size());
          chains_.emplace_back();
          chains_.back().sign = sign;
        } else {
          Chain& ch = chains_[static_cast<std::size_t>(id)];
          const float step = (here - ch.last_s) / static_cast<float>(y - ch.last_row);
          ch.slope = ch.count == 1 ? step : 0.6f * ch.slope + 0.4f * step;
        }
        // Raw, in the window; undistorted below, once the chain is known to
        // be long enough (most points are texture's, on chains too short).
        Chain& ch = chains_[static_cast<std::size_t>(id)];
        ch.last_row = y;
        ch.last_s = here;
        ++ch.count;
        points_.push_back({id, static_cast<std::int16_t>(y), static_cast<std::int16_t>(x), static_cast<float>(sub),
                           static_cast<std::int16_t>(mag), static_cast<std::int16_t>(std::abs(g[x]))});
        cur_[static_cast<std::size_t>(x)] = id;
      }
    }
    std::swap(prev2_, prev_);
    std::swap(prev_, cur_);
    std::swap(cand_prev2, cand_prev);
    std::swap(cand_prev, cand);
  }
  // Group the points by chain (counting sort; each chain stays in row order).
  chain_start_.assign(chains_.size() + 1, 0);
  for (std::size_t c = 0; c < chains_.size(); ++c) chain_start_[c + 1] = chain_start_[c] + chains_[c].count;
  sorted_.resize(points_.size());
  std::vector<int>& fill = fill_;
  fill.assign(chain_start_.begin(), chain_start_.end() - 1);
  // Undistorted through the calibration's grid, which stays in cache (a
  // map of every pixel did not, and its reads cost a fifth of the pass).
  const int row0 = transposed ? origin.x : origin.y, col0 = transposed ? origin.y : origin.x;
  for (const EdgePoint& p : points_) {
    if (chains_[static_cast<std::size_t>(p.chain)].count < 5) continue;
    float along = static_cast<float>(row0 + p.row), across = static_cast<float>(col0 + p.col) + p.sub;
    if (calibrated_) {
      const cv::Point2f u = transposed ? undistort(along, across) : undistort(across, along);
      along = transposed ? u.x : u.y;
      across = transposed ? u.y : u.x;
    }
    sorted_[static_cast<std::size_t>(fill[static_cast<std::size_t>(p.chain)]++)] = {along, across, static_cast<float>(p.mag),
                                                                                  static_cast<float>(p.grey_mag)};
  }
  out.clear();
  for (std::size_t c = 0; c < chains_.size(); ++c) {
    const int n = chains_[c].count;
    if (n < 5) continue;  // shorter is noise; short pieces wait for merging
    split(sorted_.data() + chain_start_[c], n, chains_[c].sign, tan_tol, out);
  }
}

// A chain that bends (an edge running into a neighbouring structure) is cut
// where it strays furthest from the chord between its ends, until every piece
// is straight.
void RectangleFinder::split(const ChainPoint* p, int n, int sign, double tan_tol, std::vector<Segment>& out) {
  if (n < 5) return;
  const ChainPoint& a = p[0];
  const ChainPoint& b = p[n - 1];
  const double dt = b.t - a.t;
  int worst = -1;
  // Across the chord, not along s.
  double worst_dev = std::abs(dt) > 1e-6 ? 1.2 * std::hypot(1.0, (b.s - a.s) / dt) : 1.2;
  if (std::abs(dt) > 1e-6) {
    for (int i = 1; i < n - 1; ++i) {
      const double chord = a.s + (p[i].t - a.t) / dt * (b.s - a.s);
      const double dev = std::abs(p[i].s - chord);
      if (dev > worst_dev) {
        worst_dev = dev;
        worst = i;
      }
    }
  }
  if (worst > 0) {
    split(p, worst, sign, tan_tol, out);
    split(p + worst, n - worst, sign, tan_tol, out);
    return;
  }
  Segment g;
  g.sign = sign;
  double lo = 1e18, hi = -1e18;
  for (int i = 0; i < n; ++i) {
    const double t = p[i].t, sv = p[i].s;
    g.n += 1;
    g.st += t;
    g.ss += sv;
    g.stt += t * t;
    g.sts += t * sv;
    g.sss += sv * sv;
    g.sg += p[i].mag;
    g.sgg += p[i].grey_mag;
    lo = std::min(lo, t);
    hi = std::max(hi, t);
  }
  if (!g.fit() || std::abs(g.a) > tan_tol) return;
  g.lo = lo - 0.5;
  g.hi = hi + 0.5;
  if (out.size() < kMaxPieces)
    out.push_back(g);
  else
    ++stats_.segments_dropped;
}

// Past kMaxSides, the longest sides, kept in merge's order (by lo).
void RectangleFinder::keep_longest(std::vector<Segment>& segs) {
  if (segs.size() <= kMaxSides) return;
  stats_.segments_dropped += static_cast<int>(segs.size() - kMaxSides);
  std::nth_element(segs.begin(), segs.begin() + static_cast<std::ptrdiff_t>(kMaxSides) - 1, segs.end(),
                   [](const Segment& a, const Segment& b) { return a.length() > b.length(); });
  segs.resize(kMaxSides);
  std::sort(segs.begin(), segs.end(), [](const Segment& a, const Segment& b) { return a.lo < b.lo; });
}

// Joins collinear pieces of one edge broken by noise or a texture detail:
// in order along the axis, each segment absorbs the pieces that start just
// after it ends and continue its line.
void RectangleFinder::merge(std::vector<Segment>& segs) {
  const double max_gap = std::max(8.0, config_.min_side_px * 0.5);
  const double steep = std::tan(deg2rad(config_.horizontal_tolerance_deg));
  std::sort(segs.begin(), segs.end(), [](const Segment& a, const Segment& b) { return a.lo < b.lo; });
  std::vector<char>& dead = dead_;
  dead.assign(segs.size(), 0);
  for (std::size_t i = 0; i < segs.size(); ++i) {
    if (dead[i]) continue;
    Segment& a = segs[i];
    for (bool grown = true; grown;) {
      grown = false;
      // Candidates start within [a.hi - 3, a.hi + max_gap].
      auto first = std::lower_bound(segs.begin() + static_cast<std::ptrdiff_t>(i) + 1, segs.end(), a.hi - 3.0,
                                    [](const Segment& s, double v) { return s.lo < v; });
      for (auto it = first; it != segs.end() && it->lo <= a.hi + max_gap; ++it) {
        const std::size_t j = static_cast<std::size_t>(it - segs.begin());
        const Segment& b = *it;
        if (dead[j] || a.sign != b.sign || b.hi <= a.hi) continue;
        const double mid = 0.5 * (a.hi + b.lo);
        // Collinear: they meet, and the earlier one's line passes the later
        // one's far end, or the later one's, when it is the longer, passes
        // the earlier one's far end. A short piece's own slope says little
        // (the blur of a corner bends its end), and carried along a long
        // piece it kept a side split where a chain was cut near its corner.
        // The second test only for steep pieces and for earlier ones of at
        // most kShortPiecePx: for every pair, the finder's other changes
        // changed l_corner's taught route so that its repeat lost the far
        // end (navbench repeat, 2026-12-18).
        const bool far_ok = std::abs(a.at(b.hi) - b.at(b.hi)) <= 2.0 ||
                            ((std::min(std::abs(a.a), std::abs(b.a)) > steep || a.length() <= kShortPiecePx) &&
                             b.length() > a.length() && std::abs(a.at(a.lo) - b.at(a.lo)) <= 2.0);
        if (std::abs(a.at(mid) - b.at(mid)) > 1.5 || !far_ok) continue;
        Segment m = a;
        m.n += b.n, m.st += b.st, m.ss += b.ss, m.stt += b.stt, m.sts += b.sts, m.sss += b.sss, m.sg += b.sg;
        m.sgg += b.sgg;
        if (!m.fit()) continue;
        m.lo = a.lo;
        m.hi = b.hi;
        a = m;
        dead[j] = 1;
        grown = true;
        break;
      }
    }
  }
  std::size_t k = 0;
  for (std::size_t i = 0; i < segs.size(); ++i)
    if (!dead[i]) segs[k++] = segs[i];
  segs.resize(k);
}

// Each segment's parallel neighbours a frame's thickness away on either side,
// whatever their sign, overlapping at least half the shorter of the two.
void RectangleFinder::find_partners(std::vector<Segment>& segs) const {
  for (auto& g : segs) g.partner_lo = g.partner_hi = g.outline_lo = g.outline_hi = 0.0;
  auto nearer = [](double& held, double d) { held = held > 0 ? std::min(held, d) : d; };
  // segs is sorted by lo (merge): a partner starts before this one ends.
  for (std::size_t i = 0; i < segs.size(); ++i) {
    Segment& a = segs[i];
    for (std::size_t j = i + 1; j < segs.size() && segs[j].lo < a.hi; ++j) {
      Segment& b = segs[j];
      const double lo = std::max(a.lo, b.lo), hi = std::min(a.hi, b.hi);
      if (hi - lo < 0.5 * std::min(a.length(), b.length()) || std::abs(a.a - b.a) > 0.1) continue;
      const double mid = 0.5 * (lo + hi);
      const double d = (b.at(mid) - a.at(mid)) / std::sqrt(1.0 + a.a * a.a);
      if (std::abs(d) < 1.5) continue;
      if (std::abs(d) > config_.frame_px) {
        nearer(d > 0 ? a.outline_hi : a.outline_lo, std::abs(d));
        nearer(d > 0 ? b.outline_lo : b.outline_hi, std::abs(d));
        continue;
      }
      if (d > 0) {
        a.partner_hi = std::max(a.partner_hi, b.strength);
        b.partner_lo = std::max(b.partner_lo, a.strength);
      } else {
        a.partner_lo = std::max(a.partner_lo, b.strength);
        b.partner_hi = std::max(b.partner_hi, a.strength);
      }
    }
  }
}

// Steep horizontal sides of one rectangle on a vertical wall, seen by a level
// camera, meet at a vanishing point on the horizon, beyond the shorter
// vertical side (the one further away). Quads inside photographs and chance
// alignments of texture rarely do.
bool RectangleFinder::on_wall_plane(const Segment& top, const Segment& bottom, const cv::Point2d (&q)[4]) const {
  const double da = top.a - bottom.a;
  if (std::abs(da) < 1e-6) return false;  // parallel: the vanishing point is not on the horizon
  const double x = (bottom.b - top.b) / da, y = top.a * x + top.b;
  const double left_h = q[3].y - q[0].y, right_h = q[2].y - q[1].y;
  const bool beyond = right_h < left_h ? x > std::max(q[1].x, q[2].x) : x < std::min(q[0].x, q[3].x);
  const double centre_x = 0.25 * (q[0].x + q[1].x + q[2].x + q[3].x);
  const double allowed = config_.horizon_tolerance_px + config_.horizon_tolerance_fraction * std::abs(x - centre_x);
  return beyond && std::abs(y - horizon_y_) <= allowed;
}

// The horizon crosses both vertical sides of a rectangle on a vertical wall
// at the same fraction of their heights (for a level camera a vertical
// line's points share one depth, so its image is affine in height). The
// fraction's error grows with a corner's error times the horizon's distance
// from the side's ends over its height squared, and with the horizon's own
// error as far as the sides' heights differ; facing quads on the horizon are
// the best conditioned.
bool RectangleFinder::horizon_consistent(const cv::Point2d (&q)[4]) const {
  const double h = horizon_y_;
  const double hl = q[3].y - q[0].y, hr = q[2].y - q[1].y;
  if (hl <= 0 || hr <= 0) return false;
  const double fl = (h - q[0].y) / hl, fr = (h - q[1].y) / hr;
  const double spread_l = (std::abs(h - q[0].y) + std::abs(h - q[3].y)) / (hl * hl);
  const double spread_r = (std::abs(h - q[1].y) + std::abs(h - q[2].y)) / (hr * hr);
  const double allowed = config_.wall_plane_corner_px * (spread_l + spread_r) +
                         config_.horizon_tolerance_px * std::abs(1.0 / hl - 1.0 / hr);
  return std::abs(fl - fr) <= allowed;
}

// A frame wider than frame_px has an outer and an inner outline, and quads
// mixing them (the outer top with the inner bottom...) meet at corners as
// well as the two outlines do. Such a quad lies inside another found quad
// each of whose sides is its own or runs just outside it (within
// mixed_outline_fraction of its size across that side), and is not the
// inner outline, every side of which has an edge outside it (within
// frame_px, or within twice that fraction: the outer outline is measured
// from the inner one's smaller size).
void RectangleFinder::drop_mixed_outlines() {
  const double frac = config_.mixed_outline_fraction;
  const std::size_t n = candidates_.size();
  // Each side's middle across its axis, signed so that outwards is larger.
  auto out_of = [](const std::array<cv::Point2d, 4>& p, int side) {
    switch (side) {
      case 0: return -0.5 * (p[0].x + p[3].x);
      case 1: return 0.5 * (p[1].x + p[2].x);
      case 2: return -0.5 * (p[0].y + p[1].y);
      default: return 0.5 * (p[3].y + p[2].y);
    }
  };
  for (std::size_t i = 0; i < n; ++i) {
    Candidate& c = candidates_[i];
    const auto& q = c.q;
    const double width = 0.5 * (q[1].x - q[0].x + q[2].x - q[3].x), height = 0.5 * (q[3].y - q[0].y + q[2].y - q[1].y);
    double reach[4], own[4];
    for (int k = 0; k < 4; ++k) {
      reach[k] = frac * (k < 2 ? width : height);
      own[k] = out_of(q, k);
    }
    bool enclosed = false;
    for (std::size_t j = 0; j < n && !enclosed; ++j) {
      if (j == i) continue;
      // By position, not by segment: one line may be found as two chains.
      bool around = true, moved = false;
      for (int k = 0; k < 4 && around; ++k) {
        const double d = out_of(candidates_[j].q, k) - own[k];
        around = d >= -1.5 && d <= reach[k];
        moved = moved || d > 1.5;
      }
      enclosed = around && moved;
    }
    if (!enclosed) continue;
    bool inner_outline = true;
    for (std::size_t k = 0; k < 4; ++k) {
      const Segment& g = k < 2 ? vertical_[static_cast<std::size_t>(c.side[k])] : horizontal_[static_cast<std::size_t>(c.side[k])];
      // Outside is lower s for the left and top sides, higher for the others.
      const double d = k % 2 == 0 ? g.outline_lo : g.outline_hi;
      const double partner = k % 2 == 0 ? g.partner_lo : g.partner_hi;
      inner_outline = inner_outline && (partner > 0 || (d > 0 && d <= 2.0 * reach[k]));
    }
    c.mixed = !inner_outline;
  }
}

// Found quads (results_, distorted corners) wholly inside another found one
// that are not its inner outline, and cells of a pattern. The container need not be a marker
// itself: a quad that encloses others is rarely one that should not be
// reported instead of them. Quads with T corners (t_result_) count as
// containers and cells, and go too.
void RectangleFinder::drop_contents() {
  const std::size_t n = results_.size();
  content_.assign(n, 0);
  auto inside = [](const FoundRectangle& c, cv::Point2f p) {
    for (int i = 0; i < 4; ++i) {
      const cv::Point2f a = c.corners[static_cast<std::size_t>(i)], b = c.corners[static_cast<std::size_t>((i + 1) % 4)];
      // Clockwise in image coordinates (y down): inside is to the right of each side.
      if ((b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x) < 0.5f * cv::norm(b - a)) return false;
    }
    return true;
  };
  const double frac = config_.mixed_outline_fraction;
  for (std::size_t i = 0; i < n && config_.drop_contents; ++i) {
    const FoundRectangle& r = results_[i];
    for (std::size_t j = 0; j < n && !content_[i]; ++j) {
      if (j == i) continue;
      const FoundRectangle& c = results_[j];
      if (!(inside(c, r.corners[0]) && inside(c, r.corners[1]) && inside(c, r.corners[2]) && inside(c, r.corners[3])))
        continue;
      // Its inner outline: each corner near the container's, as far as a
      // border is wide.
      const double dx = frac * 0.5 * (c.corners[1].x - c.corners[0].x + c.corners[2].x - c.corners[3].x);
      const double dy = frac * 0.5 * (c.corners[3].y - c.corners[0].y + c.corners[2].y - c.corners[1].y);
      bool outline = true;
      for (std::size_t k = 0; k < 4; ++k)
        outline = outline && std::abs(r.corners[k].x - c.corners[k].x) <= dx && std::abs(r.corners[k].y - c.corners[k].y) <= dy;
      content_[i] = !outline;
    }
  }
  // Cells of a pattern: two quads sharing a whole side (one's right side is
  // the other's left, or one's bottom the other's top) tile a facade, a
  // striped or tiled wall; separate objects do not share an outline.
  auto near = [](cv::Point2f a, cv::Point2f b) { return std::abs(a.x - b.x) <= 2.0f && std::abs(a.y - b.y) <= 2.0f; };
  for (std::size_t i = 0; i < n && config_.drop_cells; ++i)
    for (std::size_t j = 0; j < n; ++j) {
      const auto& a = results_[i].corners;
      const auto& b = results_[j].corners;
      if ((near(a[1], b[0]) && near(a[2], b[3])) || (near(a[3], b[0]) && near(a[2], b[1]))) content_[i] = content_[j] = 1;
    }
  std::size_t k = 0;
  for (std::size_t i = 0; i < n; ++i)
    if (!content_[i] && !t_result_[i]) results_[k++] = results_[i];
  results_.resize(k);
}

// While there is room, every candidate, in the order found; then each new
// one in place of the least worth keeping, if it is worth more: a quad
// without T corners (a marker) before one with them (a grid's, which only
// ever serves the outline tests), then the more confident. Past the cap the
// list is a heap with the least worth first, so a grid's thousands of quads
// cost a logarithm each, not a scan of the list.
void RectangleFinder::keep_candidate(const Candidate& c) {
  if (candidates_.size() < static_cast<std::size_t>(config_.max_candidates)) {
    candidates_.push_back(c);
    return;
  }
  ++stats_.candidates_displaced;
  if (candidates_.empty()) return;
  auto worth_more = [](const Candidate& a, const Candidate& b) {
    return a.t_junctions != b.t_junctions ? !a.t_junctions : a.found.confidence > b.found.confidence;
  };
  if (!candidate_heap_) {
    std::make_heap(candidates_.begin(), candidates_.end(), worth_more);
    candidate_heap_ = true;
  }
  if (!worth_more(c, candidates_.front())) return;
  std::pop_heap(candidates_.begin(), candidates_.end(), worth_more);
  candidates_.back() = c;
  std::push_heap(candidates_.begin(), candidates_.end(), worth_more);
}

void RectangleFinder::assemble() {
  results_.clear();
  t_result_.clear();
  candidates_.clear();
  candidate_heap_ = false;
  const double gap = config_.corner_gap_px;
  // Corner of vertical v (x = av y + bv) and horizontal h (y = ah x + bh).
  auto corner = [](const Segment& v, const Segment& h) {
    const double x = (v.a * h.b + v.b) / (1.0 - v.a * h.a);
    return cv::Point2d(x, h.a * x + h.b);
  };
  // An end of a segment meets a corner at coordinate c along its axis when it
  // stops at most `gap` short of it. It may run on past the corner: edges of
  // real rectangles continue into frames, neighbouring panels and the blur
  // around the corner; the coverage test below keeps such sides honest.
  auto meets_lo = [gap](const Segment& s, double c) { return s.lo <= c + gap && s.hi > c + gap; };
  auto meets_hi = [gap](const Segment& s, double c) { return s.hi >= c - gap && s.lo < c - gap; };
  auto coverage = [](const Segment& s, double c0, double c1) {
    const double overlap = std::min(s.hi, c1) - std::max(s.lo, c0);
    return c1 > c0 ? std::max(0.0, overlap) / (c1 - c0) : 0.0;
  };
  // A little under the nominal minimum: corners are estimates, and a side
  // measured at 19.9 px is a 20 px side.
  const double min_side = config_.min_side_px - 0.5;
  const double strict_tan = std::tan(deg2rad(config_.horizontal_tolerance_deg));
  const std::size_t nv = vertical_.size(), nh = horizontal_.size();
  // Every L-junction once: which corner of a rectangle each (vertical,
  // horizontal) pair can be. Crossing lines can be all four.
  enum : uint8_t { kTL = 1, kTR = 2, kBL = 4, kBR = 8 };
  // Cleared, not reassigned: the inner lists keep their capacity between
  // frames, so the tracking loop does not allocate here once warmed up.
  auto reset = [](std::vector<std::vector<int>>& lists, std::size_t n) {
    if (lists.size() < n) lists.resize(n);
    for (std::size_t i = 0; i < n; ++i) lists[i].clear();
  };
  // A segment meets at most kMaxJunctions others at one kind of corner; on
  // a grid of lines (every line meets every crossing one) the rest are not
  // considered, so the lists keep their reservation and the search over
  // their products stays bounded.
  auto add_junction = [this](std::vector<int>& list, int other) {
    if (list.size() < kMaxJunctions)
      list.push_back(other);
    else
      ++stats_.junctions_dropped;
  };
  reset(tl_of_h_, nh);
  reset(tr_of_h_, nh);
  reset(bl_of_v_, nv);
  reset(br_of_v_, nv);
  for (std::size_t v = 0; v < nv; ++v)
    for (std::size_t h = 0; h < nh; ++h) {
      const Segment& V = vertical_[v];
      const Segment& H = horizontal_[h];
      const cv::Point2d c = corner(V, H);
      const bool top = meets_lo(V, c.y), bottom = meets_hi(V, c.y);
      const bool left = meets_lo(H, c.x), right = meets_hi(H, c.x);
      if (top && left) add_junction(tl_of_h_[h], static_cast<int>(v));
      if (top && right) add_junction(tr_of_h_[h], static_cast<int>(v));
      if (bottom && left) add_junction(bl_of_v_[v], static_cast<int>(h));
      if (bottom && right) add_junction(br_of_v_[v], static_cast<int>(h));
    }
  // The search below, pairing by pairing, at most: per top, each left, each
  // (left, right), and for each such pair the left's bottoms and the right's.
  // Within the budget the tops go in order; past it, cheapest first, so the
  // cut falls on the tops that meet most corners (a grid's), not on the
  // image's right-hand side.
  const std::int64_t budget = config_.max_pairings;
  top_cost_.resize(nh);
  top_order_.resize(nh);
  std::int64_t whole_search = 0;
  for (std::size_t t = 0; t < nh; ++t) {
    const auto& lefts = tl_of_h_[t];
    const auto& rights = tr_of_h_[t];
    std::int64_t bottoms_of_lefts = 0, bottoms_of_rights = 0;
    for (int l : lefts) bottoms_of_lefts += static_cast<std::int64_t>(bl_of_v_[static_cast<std::size_t>(l)].size());
    for (int r : rights) bottoms_of_rights += static_cast<std::int64_t>(br_of_v_[static_cast<std::size_t>(r)].size());
    const auto nl = static_cast<std::int64_t>(lefts.size()), nr = static_cast<std::int64_t>(rights.size());
    top_cost_[t] = nl + nl * nr + nr * bottoms_of_lefts + nl * bottoms_of_rights;
    whole_search += top_cost_[t];
    top_order_[t] = static_cast<int>(t);
  }
  if (whole_search > budget)
    std::sort(top_order_.begin(), top_order_.end(), [this](int a, int b) {
      const auto ca = top_cost_[static_cast<std::size_t>(a)], cb = top_cost_[static_cast<std::size_t>(b)];
      return ca != cb ? ca < cb : a < b;
    });
  // Which horizontals are bottom corners of the right side tried: marked
  // with the work count when the (left, right) pair was, which no earlier
  // pair shares.
  br_mark_.assign(nh, -1);
  std::int64_t& work = stats_.pairings;
  for (std::size_t i = 0; i < nh && !stats_.pairings_cut; ++i) {
    const auto t = static_cast<std::size_t>(top_order_[i]);
    const Segment& T = horizontal_[t];
    for (int l : tl_of_h_[t]) {
      if (work >= budget) {
        stats_.pairings_cut = true;
        break;
      }
      ++work;
      const Segment& L = vertical_[static_cast<std::size_t>(l)];
      const cv::Point2d tl = corner(L, T);
      for (int r : tr_of_h_[t]) {
        if (work >= budget) {
          stats_.pairings_cut = true;
          break;
        }
        ++work;
        if (r == l) continue;
        const Segment& R = vertical_[static_cast<std::size_t>(r)];
        const cv::Point2d tr = corner(R, T);
        if (tr.x - tl.x < min_side * 0.5 || cv::norm(tr - tl) < min_side) continue;
        const auto& bls = bl_of_v_[static_cast<std::size_t>(l)];
        const auto& brs = br_of_v_[static_cast<std::size_t>(r)];
        const auto lookups = static_cast<std::int64_t>(bls.size() + brs.size());
        if (work + lookups > budget) {
          stats_.pairings_cut = true;
          break;
        }
        work += lookups;
        for (int b : brs) br_mark_[static_cast<std::size_t>(b)] = work;
        for (int b : bls) {
          if (b == static_cast<int>(t) || br_mark_[static_cast<std::size_t>(b)] != work) continue;
          const Segment& B = horizontal_[static_cast<std::size_t>(b)];
          const cv::Point2d bl = corner(L, B), br = corner(R, B);
          if (cv::norm(bl - tl) < min_side || cv::norm(br - tr) < min_side || cv::norm(br - bl) < min_side) continue;
          if (bl.y <= tl.y || br.y <= tr.y || br.x <= bl.x) continue;
          const double cov = std::min({coverage(L, tl.y, bl.y), coverage(R, tr.y, br.y), coverage(T, tl.x, tr.x),
                                       coverage(B, bl.x, br.x)});
          if (cov < config_.min_coverage) continue;
          // One side per frame: not an inner outline (an edge as strong
          // runs just outside it), not a shadow (a much stronger edge runs
          // just inside it).
          auto own_outline = [](const Segment& g, double outside, double inside) {
            return outside < 0.5 * g.strength && inside <= 4.0 * g.strength;
          };
          if (!own_outline(L, L.partner_lo, L.partner_hi) || !own_outline(R, R.partner_hi, R.partner_lo) ||
              !own_outline(T, T.partner_lo, T.partner_hi) || !own_outline(B, B.partner_hi, B.partner_lo))
            continue;
          // A band cut out of two long lines (a stripe between the ceiling's
          // and the floor's edges): both opposite sides run on far past both
          // their corners. A marker's sides end near its corners.
          const double run_on = config_.max_run_on_fraction;
          auto runs_on = [run_on](const Segment& g, double c0, double c1) {
            const double far = run_on * (c1 - c0);
            return g.lo < c0 - far && g.hi > c1 + far;
          };
          if ((runs_on(T, tl.x, tr.x) && runs_on(B, bl.x, br.x)) || (runs_on(L, tl.y, bl.y) && runs_on(R, tr.y, br.y)))
            continue;
          // A marker's corner is an L: both its sides end there. A side
          // running on far past a corner meets the other in a T, the mark
          // of an edge of some longer structure (a stripe's edge ending on
          // a poster's top, the ceiling's edge passing over a stripe, a
          // poster's edges running on into the image border).
          int t_ends = 0;
          if (config_.max_t_ends > 0) {
            const double frac = config_.t_run_on_fraction;
            auto ends = [frac](const Segment& g, double c0, double c1) {
              const double far = frac * (c1 - c0);
              return (g.lo < c0 - far ? 1 : 0) + (g.hi > c1 + far ? 1 : 0);
            };
            t_ends = ends(T, tl.x, tr.x) + ends(B, bl.x, br.x) + ends(L, tl.y, bl.y) + ends(R, tr.y, br.y);
          }
          const cv::Point2d q[4] = {tl, tr, br, bl};
          if (std::max(std::abs(T.a), std::abs(B.a)) > strict_tan && !on_wall_plane(T, B, q)) continue;
          if (calibrated_ && !horizon_consistent(q)) continue;
          // Polarity by majority: a rectangle on a mottled wall can be darker
          // than the wall on one side and lighter on another, but not on two.
          const int dark_votes = (L.sign < 0) + (R.sign > 0) + (T.sign < 0) + (B.sign > 0);
          if (dark_votes == 2) continue;
          Candidate cand;
          cand.side = {l, r, static_cast<int>(t), b};
          cand.q = {tl, tr, br, bl};
          cand.t_junctions = config_.max_t_ends > 0 && t_ends >= config_.max_t_ends;
          FoundRectangle& f = cand.found;
          f.corners = {distort(tl), distort(tr), distort(br), distort(bl)};
          f.dark_inside = dark_votes > 2;
          f.contrast = static_cast<float>((L.strength + R.strength + T.strength + B.strength) / 16.0);
          f.colour_edges = std::min({L.grey_strength, R.grey_strength, T.grey_strength, B.grey_strength}) <
                           config_.edge_threshold;
          f.confidence = static_cast<float>(std::min(1.0, cov) * std::min(1.0, f.contrast / 30.0));
          keep_candidate(cand);
        }
      }
      if (stats_.pairings_cut) break;
    }
    if (stats_.pairings_cut) stats_.tops_untried = static_cast<int>(nh - i);
  }
  stats_.candidates = static_cast<int>(candidates_.size());
  // Quads with T corners still count as the outlines that show another
  // quad to be a mix of two, or a detail inside them; only then are they
  // dropped.
  drop_mixed_outlines();
  // The same rectangle through slightly different chains: keep the best.
  std::sort(candidates_.begin(), candidates_.end(),
            [](const Candidate& a, const Candidate& b) { return a.found.confidence > b.found.confidence; });
  int markers = 0, t_quads = 0;
  for (const auto& c : candidates_) {
    if (c.mixed || (c.t_junctions && t_quads >= config_.max_results)) continue;
    // A quad with T corners never stands in for one without.
    bool dup = false;
    for (std::size_t k = 0; k < results_.size() && !dup; ++k) {
      if (t_result_[k] && !c.t_junctions) continue;
      double worst = 0;
      for (int i = 0; i < 4; ++i) worst = std::max(worst, cv::norm(c.found.corners[i] - results_[k].corners[i]));
      dup = worst < 3.0;
    }
    if (dup) continue;
    results_.push_back(c.found);
    t_result_.push_back(c.t_junctions);
    markers += !c.t_junctions;
    t_quads += c.t_junctions;
    if (markers >= config_.max_results) break;
  }
  stats_.t_quads = t_quads;
  drop_contents();
}

const std::vector<FoundRectangle>& RectangleFinder::find(const cv::Mat& grey, cv::Rect window) {
  return find(grey, cv::Mat(), window);
}

// Sobel 3x3 of each channel (neighbours outside the window are read from the
// image, clamped at its border); at each pixel the channel whose |gx| + |gy|
// is largest gives both components.
void RectangleFinder::colour_gradient(const cv::Mat& bgr, cv::Rect w, cv::Mat& gx, cv::Mat& gy) {
  const int last_row = bgr.rows - 1, last_col = bgr.cols - 1;
  // Separable, over a row's bytes as one array (channels interleaved), so
  // that the compiler vectorises both passes: down the three rows, for each
  // of the window's columns and one either side (clamped at the image's
  // border), the smoothed sum and the difference; then along the row.
  const int n = 3 * (w.width + 2);
  colour_rows_.resize(static_cast<std::size_t>(4 * n));
  short* smooth = colour_rows_.data();
  short* diff = smooth + n;
  short* dx = diff + n;
  short* dy = dx + n;
  const int c0 = std::max(0, w.x - 1), c1 = std::min(last_col, w.x + w.width);  // columns read
  const int skip = c0 - (w.x - 1);  // 1 when the column left of the window is outside the image
  for (int y = 0; y < w.height; ++y) {
    const int iy = w.y + y;
    const uchar* up = bgr.ptr<uchar>(std::max(0, iy - 1)) + 3 * c0;
    const uchar* mid = bgr.ptr<uchar>(iy) + 3 * c0;
    const uchar* down = bgr.ptr<uchar>(std::min(last_row, iy + 1)) + 3 * c0;
    const int m = 3 * (c1 - c0 + 1);
    short* sm = smooth + 3 * skip;
    short* df = diff + 3 * skip;
    for (int i = 0; i < m; ++i) {
      sm[i] = static_cast<short>(up[i] + 2 * mid[i] + down[i]);
      df[i] = static_cast<short>(down[i] - up[i]);
    }
    // Outside the image, the border column again.
    if (skip)
      for (int k = 0; k < 3; ++k) smooth[k] = smooth[3 + k], diff[k] = diff[3 + k];
    if (w.x + w.width > last_col)
      for (int k = 0; k < 3; ++k) smooth[n - 3 + k] = smooth[n - 6 + k], diff[n - 3 + k] = diff[n - 6 + k];
    for (int i = 3; i < n - 3; ++i) {
      dx[i] = static_cast<short>(smooth[i + 3] - smooth[i - 3]);
      dy[i] = static_cast<short>(diff[i - 3] + 2 * diff[i] + diff[i + 3]);
    }
    short* ox = gx.ptr<short>(y);
    short* oy = gy.ptr<short>(y);
    for (int x = 0; x < w.width; ++x) {
      const short* px = dx + 3 * (x + 1);
      const short* py = dy + 3 * (x + 1);
      int bx = px[0], by = py[0], best = std::abs(bx) + std::abs(by);
      for (int k = 1; k < 3; ++k) {
        const int mag = std::abs(px[k]) + std::abs(py[k]);
        // The first channel of the largest step.
        const bool more = mag > best;
        best = more ? mag : best;
        bx = more ? px[k] : bx;
        by = more ? py[k] : by;
      }
      ox[x] = static_cast<short>(bx);
      oy[x] = static_cast<short>(by);
    }
  }
}

const std::vector<FoundRectangle>& RectangleFinder::find(const cv::Mat& grey, const cv::Mat& bgr, cv::Rect window) {
  CV_Assert(grey.type() == CV_8UC1);
  CV_Assert(grey.cols <= INT16_MAX && grey.rows <= INT16_MAX);  // edge points hold 16-bit positions
  CV_Assert(bgr.empty() || (bgr.type() == CV_8UC3 && bgr.size() == grey.size()));
  window &= cv::Rect(0, 0, grey.cols, grey.rows);
  results_.clear();
  vertical_.clear();
  horizontal_.clear();
  stats_ = {};
  if (window.width < config_.min_side_px || window.height < config_.min_side_px) return results_;
  CV_Assert(!calibrated_ || calibrated_size_ == grey.size());
  // Undistorted, the horizon of a camera tilted down by t is f tan(t) above
  // the principal point; without a calibration, the image centre's row.
  horizon_y_ = calibrated_ ? K_(1, 2) - K_(1, 1) * std::tan(deg2rad(config_.camera_tilt_deg)) : 0.5 * (grey.rows - 1);
  if (grey.size() != sized_for_) size_scratch(grey.size());
  // Views of the image-sized buffers: OpenCV writes into a view of the
  // right size and type in place, so a window of a new size allocates nothing.
  const cv::Rect rows(0, 0, window.width, window.height), cols(0, 0, window.height, window.width);
  cv::Mat gx = gx_(rows), gy = gy_(rows), gxt = gxt_(cols), gyt = gyt_(cols);
  cv::Mat grey_gx, grey_gyt;  // on colour edges only
  if (bgr.empty()) {
    cv::spatialGradient(grey(window), gx, gy);
    // The horizontal-edge pass reads the gradient along image columns: the
    // gradient of the transposed image is the transposed gradient, and
    // transposing the grey bytes costs a quarter of transposing both
    // gradients.
    cv::Mat greyt = greyt_(cols);
    cv::transpose(grey(window), greyt);
    cv::spatialGradient(greyt, gyt, gxt);
  } else {
    grey_gx = ggx_(rows);
    cv::Mat grey_gy = ggy_(rows);
    cv::spatialGradient(grey(window), grey_gx, grey_gy);
    grey_gyt = ggyt_(cols);
    cv::transpose(grey_gy, grey_gyt);
    colour_gradient(bgr, window, gx, gy);
  }
  extract(gx, gy, grey_gx, std::tan(deg2rad(config_.vertical_tolerance_deg)), false, window.tl(), vertical_);
  if (!bgr.empty()) {
    cv::transpose(gx, gxt);
    cv::transpose(gy, gyt);
  }
  const double horizontal_deg = std::max(config_.horizontal_tolerance_deg, config_.oblique_horizontal_deg);
  extract(gyt, gxt, grey_gyt, std::tan(deg2rad(horizontal_deg)), true, window.tl(), horizontal_);
  merge(vertical_);
  merge(horizontal_);
  const double min_len = config_.min_side_px * config_.min_coverage;
  auto too_short = [min_len](const Segment& g) { return g.length() < min_len; };
  vertical_.erase(std::remove_if(vertical_.begin(), vertical_.end(), too_short), vertical_.end());
  horizontal_.erase(std::remove_if(horizontal_.begin(), horizontal_.end(), too_short), horizontal_.end());
  keep_longest(vertical_);
  keep_longest(horizontal_);
  stats_.vertical_segments = static_cast<int>(vertical_.size());
  stats_.horizontal_segments = static_cast<int>(horizontal_.size());
  find_partners(vertical_);
  find_partners(horizontal_);
  assemble();
  return results_;
}

}  // namespace pipeline
