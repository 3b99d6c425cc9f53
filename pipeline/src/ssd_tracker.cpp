// SsdPatchTracker and select_patches: see pipeline/ssd_tracker.hpp.
#include "pipeline/ssd_tracker.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <utility>

namespace pipeline {
namespace {

// Bilinear grey value at (u, v), or a negative number off the image.
inline float sample(const cv::Mat& img, float u, float v) {
  if (u < 0.0f || v < 0.0f || u > static_cast<float>(img.cols - 1) || v > static_cast<float>(img.rows - 1)) return -1.0f;
  const int x0 = std::min(static_cast<int>(u), img.cols - 2), y0 = std::min(static_cast<int>(v), img.rows - 2);
  const float wx = u - static_cast<float>(x0), wy = v - static_cast<float>(y0);
  const uchar* r0 = img.ptr<uchar>(y0) + x0;
  const uchar* r1 = r0 + img.step[0];
  const float top = r0[0] + wx * (r0[1] - r0[0]);
  const float bot = r1[0] + wx * (r1[1] - r1[0]);
  return top + wy * (bot - top);
}

}  // namespace

void ImagePyramid::build(const cv::Mat& grey, int levels) {
  CV_Assert(grey.type() == CV_8UC1);
  levels_.resize(static_cast<std::size_t>(std::max(1, levels)));
  grey.copyTo(levels_[0]);
  for (std::size_t l = 1; l < levels_.size(); ++l) cv::pyrDown(levels_[l - 1], levels_[l]);
}

SsdPatchTracker::SsdPatchTracker(SsdTrackerConfig config) : config_(config) {
  if (config_.patch % 2 == 0) ++config_.patch;
}

bool SsdPatchTracker::take_template(const ImagePyramid& pyr, cv::Point2f centre, int levels, std::vector<Level>& out) {
  const int n = config_.patch, half = n / 2, side = n + 2;
  const auto nn = static_cast<std::size_t>(n * n);
  if (out.size() != static_cast<std::size_t>(levels)) out.assign(static_cast<std::size_t>(levels), {});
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
            sample(img, c.x + static_cast<float>(x - 1 - half), c.y + static_cast<float>(y - 1 - half));
    const auto at = [&](int x, int y) { return window_[static_cast<std::size_t>(y * side + x)]; };
    Level& L = out[static_cast<std::size_t>(l)];
    L.t.resize(nn), L.gx.resize(nn), L.gy.resize(nn), L.x.resize(nn), L.y.resize(nn);
    std::size_t i = 0;
    for (int y = 1; y <= n; ++y)
      for (int x = 1; x <= n; ++x, ++i) {
        L.t[i] = at(x, y);
        L.gx[i] = 0.5f * (at(x + 1, y) - at(x - 1, y));
        L.gy[i] = 0.5f * (at(x, y + 1) - at(x, y - 1));
        L.x[i] = static_cast<float>(x - 1 - half);
        L.y[i] = static_cast<float>(y - 1 - half);
      }
    if (l == 0) {
      // Texture: the smaller eigenvalue of the structure tensor, per pixel.
      double sxx = 0, sxy = 0, syy = 0;
      for (std::size_t k = 0; k < nn; ++k) {
        sxx += L.gx[k] * L.gx[k];
        sxy += L.gx[k] * L.gy[k];
        syy += L.gy[k] * L.gy[k];
      }
      const double tr = (sxx + syy) / 2, det = sxx * syy - sxy * sxy;
      const double min_eig = (tr - std::sqrt(std::max(0.0, tr * tr - det))) / static_cast<double>(nn);
      if (min_eig < 4.0) return false;  // about a 2-grey-level gradient in every direction
    }
  }
  return true;
}

bool SsdPatchTracker::init(const ImagePyramid& pyr, cv::Point2f centre) {
  const int levels = std::min(config_.levels, pyr.levels());
  if (!take_template(pyr, centre, levels, levels_)) {
    levels_.clear();
    return false;
  }
  descriptor_ = normalised_patch(pyr.level(0), centre, config_.patch);
  first_ = drift_ = levels_[0];
  retaken_ = levels_;
  origin_ = centre;
  w_ = {centre.x, centre.y, 0, 0, 0, 0};
  base_a_ = base_b_ = 0.0;
  last_scale_ = 1.0;
  residual_.resize(first_.t.size());
  weight_.resize(residual_.size());
  scratch_.resize(residual_.size());
  return true;
}

cv::Point2f SsdPatchTracker::centre() const { return {static_cast<float>(w_.c_x), static_cast<float>(w_.c_y)}; }

// Correlation of the image under the warp with the template.
double SsdPatchTracker::correlation(const Level& L, const cv::Mat& img, double s, const Warp& w) const {
  double si = 0, st = 0, sii = 0, stt = 0, sit = 0;
  int m = 0;
  for (std::size_t i = 0; i < L.t.size(); ++i) {
    const float u = static_cast<float>(w.c_x * s + (1 + w.a) * L.x[i] - w.b * L.y[i]);
    const float v = static_cast<float>(w.c_y * s + w.b * L.x[i] + (1 + w.a) * L.y[i]);
    const float I = sample(img, u, v);
    if (I < 0) continue;
    si += I, st += L.t[i], sii += I * I, stt += L.t[i] * L.t[i], sit += I * L.t[i];
    ++m;
  }
  if (m == 0) return 0.0;
  const double cov = sit - si * st / m, vi = sii - si * si / m, vt = stt - st * st / m;
  return vi > 1e-6 && vt > 1e-6 ? cov / std::sqrt(vi * vt) : 0.0;
}

bool SsdPatchTracker::align(const Level& L, const cv::Mat& img, double s, bool full, Warp& w, int& iterations) {
  const std::size_t n = L.t.size();
  for (int it = 0; it < config_.max_iterations; ++it) {
    ++iterations;
    const float a00 = static_cast<float>(1 + w.a), a01 = static_cast<float>(-w.b);
    const float a10 = static_cast<float>(w.b), a11 = static_cast<float>(1 + w.a);
    const float cx = static_cast<float>(w.c_x * s), cy = static_cast<float>(w.c_y * s);
    const float g1 = static_cast<float>(1 + w.gain), bias = static_cast<float>(w.bias);
    std::size_t valid = 0;
    for (std::size_t i = 0; i < n; ++i) {
      const float u = cx + a00 * L.x[i] + a01 * L.y[i];
      const float v = cy + a10 * L.x[i] + a11 * L.y[i];
      const float I = sample(img, u, v);
      if (I < 0) {
        weight_[i] = 0.0f;
        residual_[i] = 0.0f;
        continue;
      }
      residual_[i] = I - g1 * L.t[i] - bias;
      weight_[i] = 1.0f;
      scratch_[valid++] = std::abs(residual_[i]);
    }
    if (static_cast<double>(valid) < (1.0 - config_.max_outside) * static_cast<double>(n)) return false;
    // Robust scale from the median absolute residual; Huber weights beyond.
    std::nth_element(scratch_.begin(), scratch_.begin() + static_cast<std::ptrdiff_t>(valid / 2),
                     scratch_.begin() + static_cast<std::ptrdiff_t>(valid));
    const float sigma = std::max(1.0f, 1.4826f * scratch_[valid / 2]);
    const float clip = static_cast<float>(config_.huber_sigmas) * sigma;
    double H[6][6] = {}, rhs[6] = {};
    for (std::size_t i = 0; i < n; ++i) {
      if (weight_[i] == 0.0f) continue;
      const float e = residual_[i];
      const float wt = std::abs(e) <= clip ? 1.0f : clip / std::abs(e);
      const float gx = g1 * L.gx[i], gy = g1 * L.gy[i];
      const float J[6] = {gx, gy, gx * L.x[i] + gy * L.y[i], -gx * L.y[i] + gy * L.x[i], L.t[i], 1.0f};
      for (int r = 0; r < 6; ++r) {
        const float wj = wt * J[r];
        rhs[r] += wj * e;
        for (int c = r; c < 6; ++c) H[r][c] += wj * J[c];
      }
    }
    for (int r = 0; r < 6; ++r)
      for (int c = 0; c < r; ++c) H[r][c] = H[c][r];
    // Coarse levels see 2^l times the patch's context, which is rarely one
    // plane: they only bring the translation (and brightness) close, and
    // rotation, scale and contrast are estimated at full resolution. (A gain
    // estimated while still misaligned would shrink the template toward
    // flat, and with it the translation signal.)
    if (!full)
      for (int k : {2, 3, 4}) {
        for (int c = 0; c < 6; ++c) H[k][c] = H[c][k] = 0.0;
        H[k][k] = 1.0;
        rhs[k] = 0.0;
      }
    cv::Matx66d Hm(&H[0][0]);
    cv::Vec6d bv(rhs), d;
    if (!cv::solve(Hm, bv, d, cv::DECOMP_CHOLESKY)) return false;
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
    if (std::abs(d[0]) < config_.epsilon_px && std::abs(d[1]) < config_.epsilon_px && std::abs(da) < 1e-4 &&
        std::abs(db) < 1e-4)
      break;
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
  for (std::size_t i = 0; i < first_.t.size(); ++i) {
    drift_.x[i] = first_.x[i] * k;
    drift_.y[i] = first_.y[i] * k;
    drift_.gx[i] = first_.gx[i] / k;
    drift_.gy[i] = first_.gy[i] / k;
  }
  Warp w{w_.c_x, w_.c_y, ta, tb, 0, 0};
  if (!align(drift_, pyr.level(li), static_cast<double>(k), true, w, iterations)) return false;
  const double corrected = std::hypot(1 + w.a, w.b);
  if (std::hypot(w.c_x - w_.c_x, w.c_y - w_.c_y) > config_.drift_px ||
      std::abs(corrected / scale - 1.0) > config_.drift_scale)
    return false;  // the two disagree: the current template may have drifted, keep it
  if (correlation(drift_, pyr.level(li), static_cast<double>(k), w) < config_.min_ncc) return false;
  const int levels = std::min(config_.levels, pyr.levels());
  const cv::Point2f c(static_cast<float>(w.c_x), static_cast<float>(w.c_y));
  if (!take_template(pyr, c, levels, retaken_)) return false;
  levels_.swap(retaken_);
  base_a_ = w.a;
  base_b_ = w.b;
  w_ = {w.c_x, w.c_y, 0, 0, 0, 0};
  return true;
}

SsdTrackResult SsdPatchTracker::track(const ImagePyramid& pyr, cv::Point2f predicted) {
  w_.c_x = predicted.x;
  w_.c_y = predicted.y;
  return track(pyr);
}

SsdTrackResult SsdPatchTracker::track(const ImagePyramid& pyr) {
  SsdTrackResult r;
  if (levels_.empty()) {
    r.failure = "not initialised";
    return r;
  }
  const int levels = std::min(static_cast<int>(levels_.size()), pyr.levels());
  for (int l = levels - 1; l >= 0; --l) {
    if (!align(levels_[static_cast<std::size_t>(l)], pyr.level(l), 1.0 / static_cast<double>(1 << l), l == 0, w_,
               r.iterations)) {
      r.failure = "patch left the image";
      r.centre = centre();
      return r;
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
  const float h = size / 2.0f;
  if (centre.x - h < 0 || centre.y - h < 0 || centre.x + h > grey.cols - 1 || centre.y + h > grey.rows - 1) return {};
  cv::Mat patch;
  cv::getRectSubPix(grey, cv::Size(size, size), centre, patch, CV_32F);
  cv::Scalar mean, sd;
  cv::meanStdDev(patch, mean, sd);
  return (patch - mean[0]) / std::max(1e-3, sd[0]);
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
