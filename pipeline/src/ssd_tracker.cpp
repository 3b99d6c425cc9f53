// SsdPatchTracker and select_patches: see pipeline/ssd_tracker.hpp.
#include "pipeline/ssd_tracker.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <utility>

namespace pipeline {
namespace {

// The accumulation loops run over blocks of this many template pixels, one
// partial sum per lane, which the compiler turns into SIMD without
// reassociating floating-point sums.
constexpr std::size_t kLanes = 8;

std::size_t padded(std::size_t n) { return (n + kLanes - 1) / kLanes * kLanes; }

// Bilinear grey value at (u, v), or a negative number off the image.
inline float sample_checked(const cv::Mat& img, float u, float v) {
  if (u < 0.0f || v < 0.0f || u > static_cast<float>(img.cols - 1) || v > static_cast<float>(img.rows - 1)) return -1.0f;
  const int x0 = std::min(static_cast<int>(u), img.cols - 2), y0 = std::min(static_cast<int>(v), img.rows - 2);
  const float wx = u - static_cast<float>(x0), wy = v - static_cast<float>(y0);
  const uchar* r0 = img.ptr<uchar>(y0) + x0;
  const uchar* r1 = r0 + img.step[0];
  const float top = r0[0] + wx * (r0[1] - r0[0]);
  const float bot = r1[0] + wx * (r1[1] - r1[0]);
  return top + wy * (bot - top);
}

// Cholesky solve of the m x m system H[idx][idx] d = b[idx]; d is zero
// outside idx. False when H is not positive definite there.
bool solve_spd(const double H[6][6], const double b[6], const int* idx, int m, double d[6]) {
  double L[6][6] = {}, y[6] = {};
  for (int r = 0; r < m; ++r) {
    for (int c = 0; c <= r; ++c) {
      double v = H[idx[r]][idx[c]];
      for (int k = 0; k < c; ++k) v -= L[r][k] * L[c][k];
      if (r == c) {
        if (!(v > 1e-12)) return false;
        L[r][r] = std::sqrt(v);
      } else {
        L[r][c] = v / L[c][c];
      }
    }
  }
  for (int r = 0; r < m; ++r) {
    double v = b[idx[r]];
    for (int k = 0; k < r; ++k) v -= L[r][k] * y[k];
    y[r] = v / L[r][r];
  }
  for (int k = 0; k < 6; ++k) d[k] = 0.0;
  for (int r = m - 1; r >= 0; --r) {
    double v = y[r];
    for (int k = r + 1; k < m; ++k) v -= L[k][r] * d[idx[k]];
    d[idx[r]] = v / L[r][r];
  }
  return true;
}

// The median of |r| over n residuals of which `zeros` are placeholders
// (exactly 0) to leave out, to a quarter of a grey level, which is all a
// Huber scale needs: counted in a histogram, a few times cheaper than
// selection. Capped at 64 grey levels.
float median_abs(const float* r, std::size_t n, std::size_t zeros) {
  constexpr int kBins = 256;
  constexpr float kPerLevel = 4.0f;
  std::array<std::uint16_t, kBins> hist{};
  for (std::size_t i = 0; i < n; ++i) ++hist[static_cast<std::size_t>(std::min(static_cast<int>(std::abs(r[i]) * kPerLevel), kBins - 1))];
  hist[0] = static_cast<std::uint16_t>(hist[0] - zeros);
  const std::size_t half = (n - zeros) / 2;  // the middle one's rank, as nth_element's
  std::size_t below = 0;
  for (int b = 0; b < kBins; ++b) {
    if (below + hist[static_cast<std::size_t>(b)] > half)
      return (static_cast<float>(b) + (static_cast<float>(half - below) + 0.5f) / hist[static_cast<std::size_t>(b)]) /
             kPerLevel;
    below += hist[static_cast<std::size_t>(b)];
  }
  return 0.0f;  // n == zeros
}

}  // namespace

namespace {

// Index i of a line of n samples, mirrored at the ends without repeating
// the edge sample (OpenCV's BORDER_REFLECT_101).
inline int reflect_101(int i, int n) {
  if (n == 1) return 0;
  while (i < 0 || i >= n) i = i < 0 ? -i : 2 * n - 2 - i;
  return i;
}

// cv::pyrDown to the default size, byte for byte: the 5-tap binomial
// [1 4 6 4 1] / 16 across and down with reflect-101 borders, summed in
// integers and rounded as OpenCV rounds. OpenCV's own allocates per call
// (row buffers beyond its stack room, and a parallel job per call), and
// this runs per frame in the tracking loop: here `rows` (one row of
// horizontal sums per source row) and `dst` are reused once sized.
void pyr_down(const cv::Mat& src, cv::Mat& dst, std::vector<int>& rows) {
  const int sw = src.cols, sh = src.rows, dw = (sw + 1) / 2, dh = (sh + 1) / 2;
  dst.create(dh, dw, CV_8UC1);
  rows.resize(static_cast<std::size_t>(sh) * static_cast<std::size_t>(dw));
  // Destination columns whose five taps all fall inside the row.
  const int inner_end = std::max(1, std::min(dw, (sw - 3) / 2 + 1));
  for (int y = 0; y < sh; ++y) {
    const uchar* s = src.ptr<uchar>(y);
    int* r = rows.data() + static_cast<std::ptrdiff_t>(y) * dw;
    const auto edge = [&](int x) {
      const int c = 2 * x;
      return s[reflect_101(c - 2, sw)] + 4 * (s[reflect_101(c - 1, sw)] + s[reflect_101(c + 1, sw)]) + 6 * s[c] +
             s[reflect_101(c + 2, sw)];
    };
    r[0] = edge(0);
    for (int x = 1; x < inner_end; ++x) {
      const uchar* c = s + 2 * x;
      r[x] = c[-2] + 4 * (c[-1] + c[1]) + 6 * c[0] + c[2];
    }
    for (int x = inner_end; x < dw; ++x) r[x] = edge(x);
  }
  for (int y = 0; y < dh; ++y) {
    const int c = 2 * y;
    const int* r0 = rows.data() + static_cast<std::ptrdiff_t>(reflect_101(c - 2, sh)) * dw;
    const int* r1 = rows.data() + static_cast<std::ptrdiff_t>(reflect_101(c - 1, sh)) * dw;
    const int* r2 = rows.data() + static_cast<std::ptrdiff_t>(c) * dw;
    const int* r3 = rows.data() + static_cast<std::ptrdiff_t>(reflect_101(c + 1, sh)) * dw;
    const int* r4 = rows.data() + static_cast<std::ptrdiff_t>(reflect_101(c + 2, sh)) * dw;
    uchar* d = dst.ptr<uchar>(y);
    for (int x = 0; x < dw; ++x) d[x] = static_cast<uchar>((r0[x] + r4[x] + 4 * (r1[x] + r3[x]) + 6 * r2[x] + 128) >> 8);
  }
}

}  // namespace

void ImagePyramid::build(const cv::Mat& grey, int levels) {
  CV_Assert(grey.type() == CV_8UC1);
  levels_.resize(static_cast<std::size_t>(std::max(1, levels)));
  grey.copyTo(levels_[0]);
  for (std::size_t l = 1; l < levels_.size(); ++l) pyr_down(levels_[l - 1], levels_[l], rows_);
}

SsdPatchTracker::SsdPatchTracker(SsdTrackerConfig config) : config_(config) {
  if (config_.patch % 2 == 0) ++config_.patch;
  // Every buffer at its working size now, so that acquiring and tracking in
  // the tracking loop never allocates (a pyramid with fewer levels than the
  // configuration only uses fewer of them).
  const int n = config_.patch;
  const std::size_t np = padded(static_cast<std::size_t>(n * n));
  const auto reserve = [np](Level& L) {
    for (auto* v : {&L.t, &L.gx, &L.gy, &L.js, &L.jr}) v->reserve(np);
  };
  levels_.resize(static_cast<std::size_t>(std::max(1, config_.levels)));
  retaken_.resize(levels_.size());
  for (Level& L : levels_) reserve(L);
  for (Level& L : retaken_) reserve(L);
  reserve(first_);
  reserve(drift_);
  samples_.reserve(np);
  residual_.reserve(np);
  outside_.reserve(np);
  window_.reserve(static_cast<std::size_t>((n + 2) * (n + 2)));
  descriptor_.create(n, n, CV_32F);
}

namespace {

// The steepest-descent images that depend on the coordinates, and the
// constant Hessian, from a level's values and gradients.
template <class Level>
void prepare(Level& L) {
  const int n = L.side, half = n / 2;
  for (std::size_t k = 0; k < L.count; ++k) {
    const float x = static_cast<float>(static_cast<int>(k) % n - half) * L.spacing;
    const float y = static_cast<float>(static_cast<int>(k) / n - half) * L.spacing;
    L.js[k] = L.gx[k] * x + L.gy[k] * y;
    L.jr[k] = L.gy[k] * x - L.gx[k] * y;
  }
  for (auto& row : L.hessian)
    for (double& h : row) h = 0.0;
  L.sum_t = L.sum_tt = 0.0;
  for (std::size_t k = 0; k < L.count; ++k) {
    const double J[6] = {L.gx[k], L.gy[k], L.js[k], L.jr[k], L.t[k], 1.0};
    for (int r = 0; r < 6; ++r)
      for (int c = r; c < 6; ++c) L.hessian[r][c] += J[r] * J[c];
    L.sum_t += L.t[k];
    L.sum_tt += static_cast<double>(L.t[k]) * L.t[k];
  }
  for (int r = 0; r < 6; ++r)
    for (int c = 0; c < r; ++c) L.hessian[r][c] = L.hessian[c][r];
}

}  // namespace

bool SsdPatchTracker::take_template(const ImagePyramid& pyr, cv::Point2f centre, int levels, std::vector<Level>& out) {
  const int n = config_.patch, half = n / 2, side = n + 2;
  const auto nn = static_cast<std::size_t>(n * n), np = padded(nn);
  if (out.size() < static_cast<std::size_t>(levels)) out.resize(static_cast<std::size_t>(levels));
  window_.resize(static_cast<std::size_t>(side * side));
  for (int l = 0; l < levels; ++l) {
    const cv::Mat& img = pyr.level(l);
    const float s = 1.0f / static_cast<float>(1 << l);
    const cv::Point2f c(centre.x * s, centre.y * s);
    if (c.x - half - 2 < 0 || c.y - half - 2 < 0 || c.x + half + 2 > img.cols - 1 || c.y + half + 2 > img.rows - 1)
      return false;
    // (n + 2)^2 samples: the template and a one-pixel rim for its gradients.
    for (int y = 0; y < side; ++y)
      for (int x = 0; x < side; ++x)
        window_[static_cast<std::size_t>(y * side + x)] =
            sample_checked(img, c.x + static_cast<float>(x - 1 - half), c.y + static_cast<float>(y - 1 - half));
    const auto at = [&](int x, int y) { return window_[static_cast<std::size_t>(y * side + x)]; };
    Level& L = out[static_cast<std::size_t>(l)];
    L.side = n;
    L.spacing = 1.0f;
    L.count = nn;
    for (auto* v : {&L.t, &L.gx, &L.gy, &L.js, &L.jr}) v->assign(np, 0.0f);
    std::size_t i = 0;
    for (int y = 1; y <= n; ++y)
      for (int x = 1; x <= n; ++x, ++i) {
        L.t[i] = at(x, y);
        L.gx[i] = 0.5f * (at(x + 1, y) - at(x - 1, y));
        L.gy[i] = 0.5f * (at(x, y + 1) - at(x, y - 1));
      }
    prepare(L);
    if (l == 0) {
      // Texture: the smaller eigenvalue of the structure tensor, per pixel.
      const double sxx = L.hessian[0][0], sxy = L.hessian[0][1], syy = L.hessian[1][1];
      const double tr = (sxx + syy) / 2, det = sxx * syy - sxy * sxy;
      const double min_eig = (tr - std::sqrt(std::max(0.0, tr * tr - det))) / static_cast<double>(nn);
      if (min_eig < 4.0) return false;  // about a 2-grey-level gradient in every direction
    }
  }
  return true;
}

bool SsdPatchTracker::init(const ImagePyramid& pyr, cv::Point2f centre) {
  levels_used_ = 0;
  const int levels = std::min(config_.levels, pyr.levels());
  if (!take_template(pyr, centre, levels, levels_)) return false;
  levels_used_ = levels;
  // A descriptor a caller still holds (a marker's) is left to it.
  if (descriptor_.u && descriptor_.u->refcount > 1) descriptor_.release();
  normalised_patch(pyr.level(0), centre, config_.patch, descriptor_);
  first_ = drift_ = levels_[0];
  for (std::size_t l = 0; l < levels_.size(); ++l) retaken_[l] = levels_[l];
  origin_ = centre;
  w_ = {centre.x, centre.y, 0, 0, 0, 0};
  base_a_ = base_b_ = 0.0;
  last_scale_ = 1.0;
  motion_x_ = motion_y_ = 0.0;
  const std::size_t np = first_.t.size();
  samples_.assign(np, 0.0f);
  residual_.assign(np, 0.0f);
  outside_.assign(np, 0);
  return true;
}

cv::Point2f SsdPatchTracker::centre() const { return {static_cast<float>(w_.c_x), static_cast<float>(w_.c_y)}; }

std::size_t SsdPatchTracker::sample(const Level& L, const cv::Mat& img, double s, const Warp& w) {
  const int n = L.side, half = n / 2;
  const float a00 = static_cast<float>(1 + w.a) * L.spacing, a10 = static_cast<float>(w.b) * L.spacing;
  const float cx = static_cast<float>(w.c_x * s), cy = static_cast<float>(w.c_y * s);
  // Template pixel (x, y) lands on (cx + a00 x - a10 y, cy + a10 x + a00 y).
  const float h = static_cast<float>(half);
  const float ru = (std::abs(a00) + std::abs(a10)) * h, rv = ru;  // the warped square's bounding box
  float* out = samples_.data();
  outside_count_ = 0;
  if (cx - ru >= 0.0f && cy - rv >= 0.0f && cx + ru < static_cast<float>(img.cols - 1) - 1e-3f &&
      cy + rv < static_cast<float>(img.rows - 1) - 1e-3f) {
    // Wholly on the image: no test per pixel.
    const uchar* base = img.ptr<uchar>(0);
    const std::size_t step = img.step[0];
    for (int y = 0; y < n; ++y) {
      const float fy = static_cast<float>(y - half);
      const float u0 = cx - a00 * h - a10 * fy, v0 = cy - a10 * h + a00 * fy;
      float* row = out + static_cast<std::ptrdiff_t>(y) * n;
      for (int x = 0; x < n; ++x) {
        const float u = u0 + a00 * static_cast<float>(x), v = v0 + a10 * static_cast<float>(x);
        const int xi = static_cast<int>(u), yi = static_cast<int>(v);
        const float wx = u - static_cast<float>(xi), wy = v - static_cast<float>(yi);
        const uchar* p = base + static_cast<std::size_t>(yi) * step + static_cast<std::size_t>(xi);
        const float top = p[0] + wx * static_cast<float>(p[1] - p[0]);
        const float bot = p[step] + wx * static_cast<float>(p[step + 1] - p[step]);
        row[x] = top + wy * (bot - top);
      }
    }
    return L.count;
  }
  for (int y = 0, i = 0; y < n; ++y) {
    const float fy = static_cast<float>(y - half);
    for (int x = 0; x < n; ++x, ++i) {
      const float fx = static_cast<float>(x - half);
      out[i] = sample_checked(img, cx + a00 * fx - a10 * fy, cy + a10 * fx + a00 * fy);
      if (out[i] < 0.0f) outside_[outside_count_++] = static_cast<std::uint16_t>(i);
    }
  }
  return L.count - outside_count_;
}

// Correlation of the image under the warp with the template.
double SsdPatchTracker::correlation(const Level& L, const cv::Mat& img, double s, const Warp& w) {
  const std::size_t m = sample(L, img, s, w);
  if (m == 0) return 0.0;
  double si = 0, sii = 0, sit = 0, st = L.sum_t, stt = L.sum_tt;
  for (std::size_t k = 0; k < outside_count_; ++k) {
    const float t = L.t[outside_[k]];
    st -= t, stt -= static_cast<double>(t) * t;
    samples_[outside_[k]] = 0.0f;
  }
  for (std::size_t k = L.count; k < L.t.size(); ++k) samples_[k] = 0.0f;
  float acc[3][kLanes] = {};
  for (std::size_t i = 0; i < L.t.size(); i += kLanes)
    for (std::size_t j = 0; j < kLanes; ++j) {
      const float I = samples_[i + j];
      acc[0][j] += I, acc[1][j] += I * I, acc[2][j] += I * L.t[i + j];
    }
  for (std::size_t j = 0; j < kLanes; ++j) si += acc[0][j], sii += acc[1][j], sit += acc[2][j];
  const auto md = static_cast<double>(m);
  const double cov = sit - si * st / md, vi = sii - si * si / md, vt = stt - st * st / md;
  return vi > 1e-6 && vt > 1e-6 ? cov / std::sqrt(vi * vt) : 0.0;
}

// Inverse-compositional Gauss-Newton. The Hessian at unit weights and gain
// is the level's constant one; the gain scales the motion rows and columns,
// and the robust weights enter as a correction over the few pixels they
// down-weight (Huber: the weighted residual is the residual clipped), so an
// iteration costs one pass of sampling and one of six sums.
bool SsdPatchTracker::align(const Level& L, const cv::Mat& img, double s, Fit fit, Warp& w, int& iterations) {
  const std::size_t n = L.count, np = L.t.size();
  // Coarse levels see 2^l times the patch's context, which is rarely one
  // plane: they only bring the translation (and brightness) close, and
  // rotation, scale and contrast are estimated at full resolution. (A gain
  // estimated while still misaligned would shrink the template toward
  // flat, and with it the translation signal.)
  // With the scale held, the scale column (gx x + gy y) is left out and
  // the update composes a rotation only.
  static constexpr int kFull[6] = {0, 1, 2, 3, 4, 5}, kCoarse[3] = {0, 1, 5}, kHeld[5] = {0, 1, 3, 4, 5};
  const int* idx = fit == Fit::kSimilarity ? kFull : fit == Fit::kTranslation ? kCoarse : kHeld;
  const int m = fit == Fit::kSimilarity ? 6 : fit == Fit::kTranslation ? 3 : 5;
  const double radius = std::sqrt(2.0) * (L.side / 2) * L.spacing;  // a corner's distance from the centre
  for (int it = 0; it < config_.max_iterations; ++it) {
    ++iterations;
    const std::size_t valid = sample(L, img, s, w);
    if (static_cast<double>(valid) < (1.0 - config_.max_outside) * static_cast<double>(n)) return false;
    const float g1 = static_cast<float>(1 + w.gain), bias = static_cast<float>(w.bias);
    for (std::size_t i = 0; i < np; ++i) residual_[i] = samples_[i] - g1 * L.t[i] - bias;
    // Off the image and in the padding: no residual.
    for (std::size_t k = 0; k < outside_count_; ++k) residual_[outside_[k]] = 0.0f;
    for (std::size_t k = n; k < np; ++k) residual_[k] = 0.0f;
    // Robust scale from the median absolute residual.
    const float sigma = std::max(1.0f, 1.4826f * median_abs(residual_.data(), n, outside_count_));
    const float clip = static_cast<float>(config_.huber_sigmas) * sigma;
    float acc[6][kLanes] = {};
    for (std::size_t i = 0; i < np; i += kLanes)
      for (std::size_t j = 0; j < kLanes; ++j) {
        const std::size_t q = i + j;
        const float we = std::min(std::max(residual_[q], -clip), clip);
        acc[0][j] += L.gx[q] * we;
        acc[1][j] += L.gy[q] * we;
        acc[2][j] += L.js[q] * we;
        acc[3][j] += L.jr[q] * we;
        acc[4][j] += L.t[q] * we;
        acc[5][j] += we;
      }
    double rhs[6] = {};
    for (int r = 0; r < 6; ++r)
      for (std::size_t j = 0; j < kLanes; ++j) rhs[r] += acc[r][j];
    // sum w J J^T = H0 - sum (1 - w) J J^T, over the down-weighted pixels
    // and (weight 0) those off the image.
    double H[6][6];
    std::copy(&L.hessian[0][0], &L.hessian[0][0] + 36, &H[0][0]);
    const auto remove = [&](std::size_t q, double omega) {
      const double J[6] = {L.gx[q], L.gy[q], L.js[q], L.jr[q], L.t[q], 1.0};
      for (int r = 0; r < m; ++r)
        for (int c = r; c < m; ++c) H[idx[r]][idx[c]] -= omega * J[idx[r]] * J[idx[c]];
    };
    for (std::size_t q = 0; q < n; ++q)
      if (const float e = std::abs(residual_[q]); e > clip) remove(q, 1.0 - clip / e);
    for (std::size_t k = 0; k < outside_count_; ++k) remove(outside_[k], 1.0);
    // The gain scales the motion columns of J: J = D J0, D = diag(g, g, g, g, 1, 1).
    const double g = 1 + w.gain, D[6] = {g, g, g, g, 1.0, 1.0};
    for (int r = 0; r < m; ++r) {
      const int a = idx[r];
      rhs[a] *= D[a];
      for (int c = r; c < m; ++c) {
        const int b = idx[c];
        H[a][b] *= D[a] * D[b];
        H[b][a] = H[a][b];
      }
    }
    double d[6];
    if (!solve_spd(H, rhs, idx, m, d)) return false;
    // Inverse composition: W <- W o dW^-1, with dW(x) = dA x + dt.
    // A Gauss-Newton step far outside the small-motion model is not trusted
    // whole.
    const double da = std::clamp(d[2], -0.1, 0.1), db = std::clamp(d[3], -0.1, 0.1);
    const double det = (1 + da) * (1 + da) + db * db;
    const double i00 = (1 + da) / det, i01 = db / det;  // dA^-1 = [[i00, i01], [-i01, i00]]
    const double A00 = 1 + w.a, A10 = w.b;
    const double n00 = A00 * i00 + A10 * i01;  // (A dA^-1) keeps the similarity form
    const double n10 = A10 * i00 - A00 * i01;
    const double ccx = w.c_x * s - (n00 * d[0] - n10 * d[1]);
    const double ccy = w.c_y * s - (n10 * d[0] + n00 * d[1]);
    w.c_x = ccx / s;
    w.c_y = ccy / s;
    w.a = n00 - 1;
    w.b = n10;
    w.gain = std::clamp(w.gain + d[4], -0.5, 1.0);
    w.bias += d[5];
    // Converged when the update moves no template pixel by more than epsilon.
    if (std::hypot(d[0], d[1]) + std::hypot(da, db) * radius < config_.epsilon_px) break;
  }
  return true;
}

// The whole similarity from the first template to the image, as (a, b): the
// current one composed with the current template's own (2-D similarities
// multiply as complex numbers, and commute).
std::pair<double, double> SsdPatchTracker::total() const {
  return {(1 + w_.a) * (1 + base_a_) - w_.b * base_b_ - 1, (1 + w_.a) * base_b_ + w_.b * (1 + base_a_)};
}

bool SsdPatchTracker::update_template(const ImagePyramid& pyr, int& iterations) {
  const auto [ta, tb] = total();
  const double scale = std::hypot(1 + ta, tb);
  const int li = std::clamp(static_cast<int>(std::lround(std::log2(scale))), 0, pyr.levels() - 1);
  // The first template in level-li units: coordinates shrink by 2^li, its
  // gradients (per coordinate unit) grow by as much.
  const float k = 1.0f / static_cast<float>(1 << li);
  drift_.spacing = k;
  for (std::size_t i = 0; i < first_.t.size(); ++i) {
    drift_.gx[i] = first_.gx[i] / k;
    drift_.gy[i] = first_.gy[i] / k;
  }
  // js and jr do not change (coordinates and gradients scale inversely);
  // the Hessian's translation rows and columns do.
  const double f[6] = {1.0 / k, 1.0 / k, 1, 1, 1, 1};
  for (int r = 0; r < 6; ++r)
    for (int c = 0; c < 6; ++c) drift_.hessian[r][c] = first_.hessian[r][c] * f[r] * f[c];
  Warp w{w_.c_x, w_.c_y, ta, tb, 0, 0};
  if (!align(drift_, pyr.level(li), static_cast<double>(k), Fit::kSimilarity, w, iterations)) return false;
  const double corrected = std::hypot(1 + w.a, w.b);
  if (std::hypot(w.c_x - w_.c_x, w.c_y - w_.c_y) > config_.drift_px ||
      std::abs(corrected / scale - 1.0) > config_.drift_scale)
    return false;  // the two disagree: the current template may have drifted, keep it
  if (correlation(drift_, pyr.level(li), static_cast<double>(k), w) < config_.min_ncc) return false;
  const int levels = std::min(levels_used_, pyr.levels());
  const cv::Point2f c(static_cast<float>(w.c_x), static_cast<float>(w.c_y));
  if (!take_template(pyr, c, levels, retaken_)) return false;
  levels_.swap(retaken_);
  levels_used_ = levels;
  base_a_ = w.a;
  base_b_ = w.b;
  w_ = {w.c_x, w.c_y, 0, 0, 0, 0};
  return true;
}

SsdTrackResult SsdPatchTracker::track(const ImagePyramid& pyr, cv::Point2f predicted) {
  w_.c_x = predicted.x;
  w_.c_y = predicted.y;
  SsdTrackResult r = align_all(pyr);
  motion_x_ = motion_y_ = 0.0;
  return r;
}

SsdTrackResult SsdPatchTracker::track(const ImagePyramid& pyr) {
  const double from_x = w_.c_x, from_y = w_.c_y;
  w_.c_x += motion_x_;
  w_.c_y += motion_y_;
  SsdTrackResult r = align_all(pyr);
  motion_x_ = w_.c_x - from_x;
  motion_y_ = w_.c_y - from_y;
  return r;
}

SsdTrackResult SsdPatchTracker::align_all(const ImagePyramid& pyr) {
  SsdTrackResult r;
  if (levels_used_ == 0) {
    r.failure = "not initialised";
    return r;
  }
  const int levels = std::min(levels_used_, pyr.levels());
  Warp coarse = w_;  // the pose before the full-resolution fit: translation moved, scale as on the last frame
  for (int l = levels - 1; l >= 0; --l) {
    if (l == 0) coarse = w_;
    if (!align(levels_[static_cast<std::size_t>(l)], pyr.level(l), 1.0 / static_cast<double>(1 << l),
               l == 0 ? Fit::kSimilarity : Fit::kTranslation, w_, r.iterations)) {
      r.failure = "patch left the image";
      r.centre = centre();
      return r;
    }
  }
  // A scale change over max_scale_step in one frame is more than the
  // robot's motion makes. On a patch whose scale is poorly observable (an
  // edge, a shading ramp: growing it looks like moving it or changing its
  // contrast) the fit slides along that direction at an unchanged
  // correlation. Re-solved with the scale held at the last frame's: when
  // that costs (almost) no correlation the image does not say the scale
  // jumped, and the held fit is kept. Otherwise the jump is what the image
  // says, and it fails the scale bound below as a wrong lock, as before.
  if (const double jump = std::hypot(1 + total().first, total().second) / last_scale_;
      jump > config_.max_scale_step || jump < 1.0 / config_.max_scale_step) {
    Warp held = coarse;
    if (align(levels_[0], pyr.level(0), 1.0, Fit::kHeld, held, r.iterations)) {
      const double jumped_ncc = correlation(levels_[0], pyr.level(0), 1.0, w_);
      if (correlation(levels_[0], pyr.level(0), 1.0, held) >= jumped_ncc - config_.held_ncc_loss) {
        w_ = held;
        r.scale_held = true;
      }
    }
  }
  r.ncc = static_cast<float>(correlation(levels_[0], pyr.level(0), 1.0, w_));
  const double own = std::hypot(1 + w_.a, w_.b);
  if (r.ncc >= config_.min_ncc && config_.update_scale > 1.0 &&
      (own > config_.update_scale || own < 1.0 / config_.update_scale))
    r.updated = update_template(pyr, r.iterations);
  r.centre = centre();
  const auto [ta, tb] = total();
  r.scale = static_cast<float>(std::hypot(1 + ta, tb));
  r.angle = static_cast<float>(std::atan2(tb, 1 + ta));
  const bool own_bound = config_.update_scale > 1.0 && (own > config_.max_template_scale || own < 1.0 / config_.max_template_scale);
  const double step = r.scale / last_scale_;
  last_scale_ = r.scale;
  if (r.scale > config_.max_scale || r.scale < 1.0 / config_.max_scale || (own_bound && !r.updated) ||
      step > config_.max_scale_step || step < 1.0 / config_.max_scale_step)
    r.failure = "scale out of bounds";
  else if (std::abs(r.angle) > config_.max_rotation_rad) r.failure = "rotation out of bounds";
  else if (r.ncc < config_.min_ncc) r.failure = "correlation too low";
  else r.ok = true;
  return r;
}

cv::Mat normalised_patch(const cv::Mat& grey, cv::Point2f centre, int size) {
  cv::Mat patch;
  normalised_patch(grey, centre, size, patch);
  return patch;
}

void normalised_patch(const cv::Mat& grey, cv::Point2f centre, int size, cv::Mat& out) {
  const float h = size / 2.0f;
  if (centre.x - h < 0 || centre.y - h < 0 || centre.x + h > grey.cols - 1 || centre.y + h > grey.rows - 1) {
    out.release();
    return;
  }
  cv::getRectSubPix(grey, cv::Size(size, size), centre, out, CV_32F);
  cv::Scalar mean, sd;
  cv::meanStdDev(out, mean, sd);
  const double scale = 1.0 / std::max(1e-3, sd[0]);
  out.convertTo(out, -1, scale, -mean[0] * scale);
}

std::vector<cv::Point2f> select_patches(const cv::Mat& grey, int max_count, int patch, double min_distance,
                                        cv::Rect roi) {
  if (roi.area() == 0) roi = cv::Rect(0, 0, grey.cols, grey.rows);
  const int margin = patch / 2 + 3;
  roi &= cv::Rect(margin, margin, grey.cols - 2 * margin, grey.rows - 2 * margin);
  std::vector<cv::Point2f> pts;
  if (roi.width <= 0 || roi.height <= 0 || max_count <= 0) return pts;
  cv::goodFeaturesToTrack(grey(roi), pts, max_count, 0.02, min_distance, cv::noArray(), 7);
  for (auto& p : pts) p += cv::Point2f(static_cast<float>(roi.x), static_cast<float>(roi.y));
  return pts;
}

}  // namespace pipeline
