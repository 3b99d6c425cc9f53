// Planar-motion invariance: see predictor.hpp. Motion m = (right, forward,
// yaw) is a view's camera pose in the reference frame; structure s = (x, z,
// h) is a point's ground position in the reference frame and its height
// (y down). In a view at m, with d = (x - right, z - forward):
//   X = cos(yaw) d.x + sin(yaw) d.z,  Z = -sin(yaw) d.x + cos(yaw) d.z,
//   u = X / Z,  v = h / Z.
#include "pipeline/predictor.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

namespace pipeline {

namespace {

using Vec2 = Eigen::Vector2d;
using Vec3 = Eigen::Vector3d;
using Mat2 = Eigen::Matrix2d;
using Mat3 = Eigen::Matrix3d;
using Mat23 = Eigen::Matrix<double, 2, 3>;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

double wrap(double a) {
  while (a > std::numbers::pi) a -= 2 * std::numbers::pi;
  while (a <= -std::numbers::pi) a += 2 * std::numbers::pi;
  return a;
}

struct Projected {
  double u = 0, v = 0, X = 0, Z = 0;
  Mat23 Jm = Mat23::Zero(), Js = Mat23::Zero();  // d(u, v) / d motion, d(u, v) / d structure
};

Projected project(const Vec3& m, const Vec3& s, bool jacobians) {
  Projected p;
  const double c = std::cos(m[2]), sn = std::sin(m[2]);
  const double dx = s[0] - m[0], dz = s[1] - m[1];
  p.X = c * dx + sn * dz;
  p.Z = -sn * dx + c * dz;
  if (std::abs(p.Z) < 1e-12) p.Z = std::copysign(1e-12, p.Z);
  p.u = p.X / p.Z;
  p.v = s[2] / p.Z;
  if (jacobians) {
    const double iz = 1.0 / p.Z;
    p.Js << (c + p.u * sn) * iz, (sn - p.u * c) * iz, 0.0,  //
        p.v * sn * iz, -p.v * c * iz, iz;
    p.Jm << -p.Js(0, 0), -p.Js(0, 1), 1.0 + p.u * p.u,  //
        -p.Js(1, 0), -p.Js(1, 1), p.u * p.v;
  }
  return p;
}

// PlanarPredictor's structure is in inverse depth, s = (a, b, rho) with
// ground position (a, 1) / rho and height b / rho in the reference view: far
// points then sit in a nearly linear, not a long curved, valley.
Vec3 ground_of(const Vec3& s) { return Vec3(s[0] / s[2], 1.0 / s[2], s[1] / s[2]); }
Vec3 inverse_depth_of(const Vec3& g) { return Vec3(g[0] / g[1], g[2] / g[1], 1.0 / g[1]); }

Projected project_inverse_depth(const Vec3& m, const Vec3& s, bool jacobians) {
  if (!(s[2] > 1e-12)) {
    Projected behind;
    behind.Z = -1.0;
    return behind;
  }
  Projected p = project(m, ground_of(s), jacobians);
  if (jacobians) {
    const double ir = 1.0 / s[2];
    Mat3 dg;  // d(x, z, h) / d(a, b, rho)
    dg << ir, 0.0, -s[0] * ir * ir,  //
        0.0, 0.0, -ir * ir,          //
        0.0, ir, -s[1] * ir * ir;
    p.Js = p.Js * dg;
  }
  return p;
}

// The 3-D ray of level observation (u, v) from a view with yaw `yaw`, in the
// reference frame (x right, y down, z forward), normalised.
Vec3 ray_in_reference(cv::Point2d l, double yaw) {
  const double c = std::cos(yaw), s = std::sin(yaw);
  Vec3 d(l.x * c - s, l.y, l.x * s + c);
  return d.normalized();
}

double angle_between(const Vec3& a, const Vec3& b) { return std::atan2(a.cross(b).norm(), a.dot(b)); }

// Weighted 2-D Procrustes: b_i = M(yaw) (a_i - c) for ground positions a_i
// (reference) and b_i (the view). False when the points coincide.
bool procrustes(const Vec2* a, const Vec2* b, const double* w, int n, Vec3& motion) {
  double sw = 0;
  Vec2 ma = Vec2::Zero(), mb = Vec2::Zero();
  for (int i = 0; i < n; ++i) {
    sw += w[i];
    ma += w[i] * a[i];
    mb += w[i] * b[i];
  }
  if (!(sw > 0)) return false;
  ma /= sw;
  mb /= sw;
  double sc = 0, ss = 0, spread = 0;
  for (int i = 0; i < n; ++i) {
    const Vec2 pa = a[i] - ma, pb = b[i] - mb;
    sc += w[i] * (pa.x() * pb.x() + pa.y() * pb.y());
    ss += w[i] * (pa.x() * pb.y() - pa.y() * pb.x());
    spread += w[i] * pa.squaredNorm();
  }
  const double scale = std::max(ma.norm(), 1e-9);
  if (spread / sw < 1e-12 * scale * scale || std::hypot(sc, ss) < 1e-12 * spread) return false;
  // b = R(phi) a + t with R(phi) the counter-clockwise rotation in (x, z);
  // M(yaw) = R(-yaw), t = -M c.
  const double phi = std::atan2(ss, sc);
  const double c = std::cos(phi), s = std::sin(phi);
  const Vec2 t = mb - Vec2(c * ma.x() - s * ma.y(), s * ma.x() + c * ma.y());
  // c = -R(phi)^T t
  motion = Vec3(-(c * t.x() + s * t.y()), -(-s * t.x() + c * t.y()), -phi);
  return true;
}

// Two views of n points (level coordinates, |v| large enough): the paper's
// structure up to scale. Model q_i2 = M(theta) q_i1 + t with q = h (u, 1) / v,
// so h_i b_i(theta) = t for b_i = a_i2 - M(theta) a_i1, a = (u, 1) / v: at the
// right rotation every b_i is parallel to the translation. 1-D search on theta
// minimising the smallest eigenvalue of sum(I - n_i n_i^T) (n_i = b_i / |b_i|),
// whose eigenvector is the translation's direction; then h_i = b_i.t / |b_i|^2.
struct TwoView {
  PredictFailure failure = PredictFailure::None;
  double theta = 0;
  Vec2 t = Vec2::Zero();  // unit
  std::array<double, kPredictMaxPoints> h{};
};

double two_view_cost(const Vec2* a1, const Vec2* a2, int n, double theta, Vec2* t_out) {
  const double c = std::cos(theta), s = std::sin(theta);
  Mat2 P = Mat2::Zero();
  for (int i = 0; i < n; ++i) {
    const Vec2 b = a2[i] - Vec2(c * a1[i].x() + s * a1[i].y(), -s * a1[i].x() + c * a1[i].y());
    const double nb = b.norm();
    if (nb <= 1e-12 * a2[i].norm()) continue;  // no displacement: consistent with any direction
    const Vec2 u = b / nb;
    P += Mat2::Identity() - u * u.transpose();
  }
  // Smallest eigenvalue of the symmetric 2x2 and its eigenvector.
  const double tr = P(0, 0) + P(1, 1), df = P(0, 0) - P(1, 1);
  const double root = std::hypot(df, 2 * P(0, 1));
  const double lmin = 0.5 * (tr - root);
  if (t_out) {
    // Eigenvector of lmin: angle half of atan2(2 P01, df) plus 90 degrees.
    const double ang = 0.5 * std::atan2(2 * P(0, 1), df) + 0.5 * std::numbers::pi;
    *t_out = Vec2(std::cos(ang), std::sin(ang));
  }
  return std::max(lmin, 0.0);
}

TwoView two_view(const cv::Point2d* l1, const cv::Point2d* l2, int n) {
  TwoView r;
  std::array<Vec2, kPredictMaxPoints> a1, a2;
  for (int i = 0; i < n; ++i) {
    a1[i] = Vec2(l1[i].x, 1.0) / l1[i].y;
    a2[i] = Vec2(l2[i].x, 1.0) / l2[i].y;
  }
  constexpr int kSteps = 720;
  const double lo = -0.5 * std::numbers::pi, step = std::numbers::pi / kSteps;
  double best = std::numeric_limits<double>::infinity(), worst = 0;
  int best_k = 0;
  for (int k = 0; k <= kSteps; ++k) {
    const double e = two_view_cost(a1.data(), a2.data(), n, lo + k * step, nullptr);
    worst = std::max(worst, e);
    if (e < best) {
      best = e;
      best_k = k;
    }
  }
  // Every rotation explains the points equally (e.g. all at one ground
  // position): the motion is not observable.
  if (worst < 1e-9 * n) {
    r.failure = PredictFailure::Degenerate;
    return r;
  }
  // Golden-section refinement on the square root (V-shaped, so it resolves
  // the minimum to near machine precision).
  double x0 = lo + (best_k - 1) * step, x1 = lo + (best_k + 1) * step;
  const double g = 0.5 * (std::sqrt(5.0) - 1.0);
  auto f = [&](double th) { return std::sqrt(two_view_cost(a1.data(), a2.data(), n, th, nullptr)); };
  double xa = x1 - g * (x1 - x0), xb = x0 + g * (x1 - x0), fa = f(xa), fb = f(xb);
  for (int it = 0; it < 100 && x1 - x0 > 1e-15; ++it) {
    if (fa < fb) {
      x1 = xb;
      xb = xa;
      fb = fa;
      xa = x1 - g * (x1 - x0);
      fa = f(xa);
    } else {
      x0 = xa;
      xa = xb;
      fa = fb;
      xb = x0 + g * (x1 - x0);
      fb = f(xb);
    }
  }
  r.theta = 0.5 * (x0 + x1);
  two_view_cost(a1.data(), a2.data(), n, r.theta, &r.t);
  const double c = std::cos(r.theta), s = std::sin(r.theta);
  int positive = 0, usable = 0;
  for (int i = 0; i < n; ++i) {
    const Vec2 b = a2[i] - Vec2(c * a1[i].x() + s * a1[i].y(), -s * a1[i].x() + c * a1[i].y());
    const double nb2 = b.squaredNorm();
    if (nb2 <= 1e-24 * a2[i].squaredNorm()) {
      r.h[i] = kNaN;
      continue;
    }
    ++usable;
    r.h[i] = b.dot(r.t) / nb2;
    if (r.h[i] / l1[i].y > 0) ++positive;
  }
  if (usable < 2) {
    r.failure = PredictFailure::BaselineTooShort;
    return r;
  }
  if (2 * positive < usable) {
    r.t = -r.t;
    for (int i = 0; i < n; ++i) r.h[i] = -r.h[i];
  }
  return r;
}

double median_of(double* v, int n) {
  if (n <= 0) return kNaN;
  std::nth_element(v, v + n / 2, v + n);
  return v[n / 2];
}

// Huber and Cauchy: cost and IRLS weight for a whitened residual norm d.
double huber_cost(double d, double k) { return d <= k ? d * d : 2 * k * d - k * k; }
double huber_weight(double d, double k) { return d <= k ? 1.0 : k / d; }
double cauchy_cost(double d, double k) { return k * k * std::log1p(d * d / (k * k)); }
double cauchy_weight(double d, double k) { return 1.0 / (1.0 + d * d / (k * k)); }

}  // namespace

const char* failure_name(PredictFailure f) {
  switch (f) {
    case PredictFailure::None: return "none";
    case PredictFailure::TooFewPoints: return "too_few_points";
    case PredictFailure::TooFewViews: return "too_few_views";
    case PredictFailure::PointAtCameraHeight: return "point_at_camera_height";
    case PredictFailure::BaselineTooShort: return "baseline_too_short";
    case PredictFailure::Degenerate: return "degenerate_configuration";
    case PredictFailure::BehindCamera: return "behind_camera";
    case PredictFailure::UnknownPoint: return "unknown_point";
    case PredictFailure::Inconsistent: return "inconsistent";
    case PredictFailure::NotConverged: return "not_converged";
    case PredictFailure::NoDepth: return "no_depth";
    case PredictFailure::WindowTooLarge: return "window_too_large";
  }
  return "unknown";
}

const char* describe(PredictFailure f) {
  switch (f) {
    case PredictFailure::None: return "predicted";
    case PredictFailure::TooFewPoints: return "too few points seen for the method";
    case PredictFailure::TooFewViews: return "the point is seen in fewer than two views";
    case PredictFailure::PointAtCameraHeight: return "a point at camera height: its image height carries no depth";
    case PredictFailure::BaselineTooShort: return "the baseline between the structure views is too short: heights unobservable";
    case PredictFailure::Degenerate: return "degenerate configuration (coincident or collinear points): motion unobservable";
    case PredictFailure::BehindCamera: return "the predicted point is behind the camera";
    case PredictFailure::UnknownPoint: return "no such point or view in the input";
    case PredictFailure::Inconsistent:
      return "the observations do not fit one planar motion (mistracked points, or a tilt or roll not rectified)";
    case PredictFailure::NotConverged: return "the estimate did not converge";
    case PredictFailure::NoDepth: return "the markers seen, or the one asked about, have no depth in the map";
    case PredictFailure::WindowTooLarge:
      return "carried by odometry since the last fix, every marker's search window would exceed the search limit";
  }
  return "unknown";
}

ViewOffset offset_between(const FloorPose& key, const FloorPose& view) {
  const double dx = view.x_m - key.x_m, dy = view.y_m - key.y_m;
  const double c = std::cos(key.heading_rad), s = std::sin(key.heading_rad);
  return {dx * s - dy * c, dx * c + dy * s, wrap(view.heading_rad - key.heading_rad)};
}

MotionPrior odometry_prior(const FloorPose& key, const FloorPose& view, const OdometryNoise& noise) {
  MotionPrior p;
  p.known = true;
  p.mean = offset_between(key, view);
  const double d = std::hypot(view.x_m - key.x_m, view.y_m - key.y_m);
  p.sigma_right_m = p.sigma_forward_m = noise.base_m + noise.per_m * d;
  p.sigma_yaw_rad = noise.base_rad + noise.rad_per_m * d;
  return p;
}

double Prediction::sigma_px(double fx, double fy) const {
  const double a = fx * fx * cov(0, 0), b = fx * fy * cov(0, 1), d = fy * fy * cov(1, 1);
  if (!std::isfinite(a + b + d)) return kNaN;
  return std::sqrt(std::max(0.0, 0.5 * (a + d) + std::hypot(0.5 * (a - d), b)));
}

double Prediction::sigma_axis_px(int axis, double f) const {
  const double c = cov(axis, axis);
  return std::isfinite(c) ? f * std::sqrt(std::max(c, 0.0)) : kNaN;
}

// ------------------------------------------------------------ the baseline

Prediction four_point_predict(const std::array<cv::Point2d, 4>& view1, const std::array<cv::Point2d, 4>& view2,
                              const std::array<cv::Point2d, 3>& view3, const PredictorConfig& config) {
  Prediction out;
  out.cov = cv::Matx22d(kNaN, kNaN, kNaN, kNaN);
  const double vmin = config.min_height_px / config.focal_px;
  for (int i = 0; i < 4; ++i)
    if (std::abs(view1[i].y) < vmin || std::abs(view2[i].y) < vmin || (i < 3 && std::abs(view3[i].y) < vmin)) {
      out.failure = PredictFailure::PointAtCameraHeight;
      return out;
    }
  const TwoView tv = two_view(view1.data(), view2.data(), 4);
  if (tv.failure != PredictFailure::None) {
    out.failure = tv.failure;
    return out;
  }
  // Structure in view 1, and view 2's pose in it: c = -M^T t.
  std::array<Vec3, 4> s;
  for (int i = 0; i < 4; ++i) {
    if (!std::isfinite(tv.h[i])) {
      out.failure = PredictFailure::BaselineTooShort;
      return out;
    }
    s[i] = Vec3(tv.h[i] * view1[i].x / view1[i].y, tv.h[i] / view1[i].y, tv.h[i]);
  }
  double parallax = 0;
  std::array<double, 4> depth;
  for (int i = 0; i < 4; ++i) {
    parallax = std::max(parallax, angle_between(ray_in_reference(view1[i], 0.0), ray_in_reference(view2[i], tv.theta)));
    depth[i] = s[i][1];
  }
  if (parallax < config.min_parallax_rad) {
    out.failure = PredictFailure::BaselineTooShort;
    return out;
  }
  const double median = std::abs(median_of(depth.data(), 4));
  // View 3 from p0..p2 by 2-D Procrustes.
  std::array<Vec2, 3> a, b;
  std::array<double, 3> w{1.0, 1.0, 1.0};
  for (int i = 0; i < 3; ++i) {
    a[i] = s[i].head<2>();
    b[i] = Vec2(view3[i].x, 1.0) * (s[i][2] / view3[i].y);
  }
  Vec3 m3;
  if (!procrustes(a.data(), b.data(), w.data(), 3, m3)) {
    out.failure = PredictFailure::Degenerate;
    return out;
  }
  const Projected p = project(m3, s[3], false);
  out.depth = p.Z;
  if (!(p.Z > config.min_depth_ratio * median)) {
    out.failure = PredictFailure::BehindCamera;
    return out;
  }
  out.level = {p.u, p.v};
  out.failure = PredictFailure::None;
  return out;
}

// ------------------------------------------------------------ ours

void ViewSet::reset(int n_views, int n_points) {
  views = std::clamp(n_views, 0, kPredictMaxViews);
  points = std::clamp(n_points, 0, kPredictMaxPoints);
  for (auto& row : seen) row.fill(false);
  prior.fill(MotionPrior{});
}

void ViewSet::observe(int view, int point, cv::Point2d level_xy) {
  if (view < 0 || view >= views || point < 0 || point >= points) return;
  level[view][point] = level_xy;
  seen[view][point] = true;
}

PlanarPredictor::PlanarPredictor(PredictorConfig config) : config_(config) {
  sigma_level_ = config_.pixel_sigma_px / config_.focal_px;
  U_.resize(kMaxMotion, kMaxMotion);
  S_.resize(kMaxMotion, kMaxMotion);
  cov_mm_.resize(kMaxMotion, kMaxMotion);
  gm_.resize(kMaxMotion);
  bm_.resize(kMaxMotion);
  dm_.resize(kMaxMotion);
  for (auto& w : W_) w.resize(kMaxMotion, 3);
}

bool PlanarPredictor::triangulate(int i) {
  // Per view: X - u Z = 0 and h - v Z = 0, linear in (x, z, h).
  Mat3 A = Mat3::Zero();
  Vec3 rhs = Vec3::Zero();
  int n = 0;
  for (int k = 0; k < views_; ++k) {
    if (!in_->seen[k][i] || (k == skip_view_ && i == skip_point_)) continue;
    const cv::Point2d l = in_->level[k][i];
    const Vec3& m = motion_[k];
    const double c = std::cos(m[2]), s = std::sin(m[2]);
    const Vec2 rx(c, s), rz(-s, c), cc(m[0], m[1]);
    const Vec2 a = rx - l.x * rz;
    const Vec3 r1(a.x(), a.y(), 0.0), r2(-l.y * rz.x(), -l.y * rz.y(), 1.0);
    const double b1 = a.dot(cc), b2 = -l.y * rz.dot(cc);
    A += r1 * r1.transpose() + r2 * r2.transpose();
    rhs += r1 * b1 + r2 * b2;
    ++n;
  }
  if (n < 2) return false;
  Eigen::SelfAdjointEigenSolver<Mat3> eig(A);
  if (!(eig.eigenvalues()[0] > 1e-12 * eig.eigenvalues()[2])) return false;
  const Vec3 g = A.ldlt().solve(rhs);
  if (!(g[1] > 1e-9)) return false;  // not ahead of the reference view: no inverse depth
  structure_[i] = inverse_depth_of(g);
  return true;
}

PredictFailure PlanarPredictor::initialise() {
  const double vmin = config_.min_height_px / config_.focal_px;
  auto seen = [&](int k, int i) { return in_->seen[k][i] && !(k == skip_view_ && i == skip_point_); };
  std::array<bool, kPredictMaxViews> known{};
  known[0] = true;
  motion_[0] = Vec3::Zero();
  bool all_prior = true;
  for (int k = 1; k < views_; ++k) {
    if (in_->prior[k].known) {
      const auto& p = in_->prior[k].mean;
      motion_[k] = Vec3(p.right_m, p.forward_m, p.yaw_rad);
      known[k] = true;
    } else {
      all_prior = false;
    }
  }
  if (!all_prior) {
    // The paper's two-view structure with the view sharing most points with view 0.
    int best = -1, best_n = 0;
    for (int k = 1; k < views_; ++k) {
      int n = 0;
      for (int i = 0; i < points_; ++i)
        if (active_[i] && seen(0, i) && seen(k, i) && std::abs(in_->level[0][i].y) >= vmin &&
            std::abs(in_->level[k][i].y) >= vmin)
          ++n;
      if (n > best_n || (n == best_n && best >= 0 && known[best] && !known[k])) {
        best = k;
        best_n = n;
      }
    }
    if (best < 0 || best_n < 3) return PredictFailure::TooFewPoints;
    std::array<cv::Point2d, kPredictMaxPoints> l1, l2;
    std::array<int, kPredictMaxPoints> idx;
    int n = 0;
    for (int i = 0; i < points_; ++i)
      if (active_[i] && seen(0, i) && seen(best, i) && std::abs(in_->level[0][i].y) >= vmin &&
          std::abs(in_->level[best][i].y) >= vmin) {
        l1[n] = in_->level[0][i];
        l2[n] = in_->level[best][i];
        idx[n++] = i;
      }
    const TwoView tv = two_view(l1.data(), l2.data(), n);
    if (tv.failure != PredictFailure::None) return tv.failure;
    const double c = std::cos(tv.theta), s = std::sin(tv.theta);
    double scale = 1.0;
    if (in_->prior[best].known) {
      const auto& p = in_->prior[best].mean;
      scale = std::max(std::hypot(p.right_m, p.forward_m), 1e-6);
    }
    auto place = [&](double sc) {
      motion_[best] = Vec3(-(c * tv.t.x() - s * tv.t.y()) * sc, -(s * tv.t.x() + c * tv.t.y()) * sc, tv.theta);
      for (int j = 0; j < n; ++j) {
        const double h = tv.h[j] * sc;
        if (std::isfinite(h) && h / l1[j].y > 0) structure_[idx[j]] = Vec3(l1[j].x, l1[j].y, l1[j].y / h);
      }
    };
    place(scale);
    // Resection by Procrustes on the points whose height gives their ground
    // position in view k.
    auto resect = [&](int k, Vec3& motion) {
      std::array<Vec2, kPredictMaxPoints> a, b;
      std::array<double, kPredictMaxPoints> w;
      int m = 0;
      for (int j = 0; j < n; ++j) {
        const int i = idx[j];
        if (!seen(k, i) || !std::isfinite(tv.h[j]) || std::abs(in_->level[k][i].y) < vmin) continue;
        const Vec3 g = ground_of(structure_[i]);
        a[m] = g.head<2>();
        b[m] = Vec2(in_->level[k][i].x, 1.0) * (g[2] / in_->level[k][i].y);
        w[m++] = 1.0;
      }
      if (m < 2) return PredictFailure::TooFewPoints;
      return procrustes(a.data(), b.data(), w.data(), m, motion) ? PredictFailure::None : PredictFailure::Degenerate;
    };
    // The two-view scale is arbitrary; where another view's odometry says how
    // far it moved, match that view's resected translation to it.
    if (!in_->prior[best].known) {
      for (int k = 1; k < views_; ++k) {
        const MotionPrior& p = in_->prior[k];
        const double len = std::hypot(p.mean.right_m, p.mean.forward_m);
        Vec3 m;
        if (!p.known || !(len > 3 * std::max(p.sigma_right_m, p.sigma_forward_m)) || resect(k, m) != PredictFailure::None)
          continue;
        const double here = m.head<2>().norm();
        if (here > 1e-9) {
          place(len / here);
          break;
        }
      }
    }
    known[best] = true;
    for (int k = 1; k < views_; ++k) {
      if (known[k]) continue;
      if (const PredictFailure f = resect(k, motion_[k]); f != PredictFailure::None) return f;
      known[k] = true;
    }
  }
  // Structure from every view; points whose rays barely diverge carry no
  // depth and are left out (predict says why).
  for (int i = 0; i < points_; ++i) {
    if (!active_[i]) continue;
    double parallax = 0;
    for (int k = 0; k < views_; ++k) {
      if (!seen(k, i)) continue;
      for (int j = k + 1; j < views_; ++j)
        if (seen(j, i))
          parallax = std::max(parallax, angle_between(ray_in_reference(in_->level[k][i], motion_[k][2]),
                                                      ray_in_reference(in_->level[j][i], motion_[j][2])));
    }
    if (parallax < config_.min_parallax_rad || !triangulate(i)) {
      active_[i] = false;
      low_parallax_[i] = true;
    }
  }
  return PredictFailure::None;
}

double PlanarPredictor::cost(const std::array<Vec3, kPredictMaxViews>& motion,
                             const std::array<Vec3, kPredictMaxPoints>& structure) const {
  const double k = config_.huber_sigmas;
  double e = 0;
  for (int i = 0; i < points_; ++i) {
    if (!active_[i]) continue;
    for (int v = 0; v < views_; ++v) {
      if (!in_->seen[v][i] || (v == skip_view_ && i == skip_point_)) continue;
      const Projected p = project_inverse_depth(motion[v], structure[i], false);
      if (!(p.Z > 0)) return std::numeric_limits<double>::infinity();
      const cv::Point2d l = in_->level[v][i];
      const double d = std::hypot(l.x - p.u, l.y - p.v) / sigma_level_;
      e += loss_ == Loss::Huber ? huber_cost(d, k) : cauchy_cost(d, k);
    }
  }
  for (int v = 1; v < views_; ++v) {
    const MotionPrior& pr = in_->prior[v];
    if (!pr.known) continue;
    const double r0 = (pr.mean.right_m - motion[v][0]) / pr.sigma_right_m;
    const double r1 = (pr.mean.forward_m - motion[v][1]) / pr.sigma_forward_m;
    const double r2 = wrap(pr.mean.yaw_rad - motion[v][2]) / pr.sigma_yaw_rad;
    e += r0 * r0 + r1 * r1 + r2 * r2;
  }
  if (anchor_view_ > 0) {
    const double r = (anchor_length_ - motion[anchor_view_].head<2>().norm()) / (0.01 * anchor_length_);
    e += r * r;
  }
  return e;
}

void PlanarPredictor::linearise() {
  const int nm = 3 * (views_ - 1);
  const double k = config_.huber_sigmas, iv = 1.0 / (sigma_level_ * sigma_level_);
  U_.setZero(nm, nm);
  gm_.setZero(nm);
  for (int i = 0; i < points_; ++i) {
    if (!active_[i]) continue;
    Mat3& V = V_[i];
    Vec3& gs = gs_[i];
    MatM3& W = W_[i];
    V.setZero();
    gs.setZero();
    W.setZero(nm, 3);
    for (int v = 0; v < views_; ++v) {
      if (!in_->seen[v][i] || (v == skip_view_ && i == skip_point_)) continue;
      const Projected p = project_inverse_depth(motion_[v], structure_[i], true);
      const cv::Point2d l = in_->level[v][i];
      const Eigen::Vector2d r(l.x - p.u, l.y - p.v);
      const double d = r.norm() / sigma_level_;
      const double w = (loss_ == Loss::Huber ? huber_weight(d, k) : cauchy_weight(d, k)) * iv;
      V += w * p.Js.transpose() * p.Js;
      gs += w * p.Js.transpose() * r;
      if (v == 0) continue;
      const int o = 3 * (v - 1);
      U_.block<3, 3>(o, o) += w * p.Jm.transpose() * p.Jm;
      gm_.segment<3>(o) += w * p.Jm.transpose() * r;
      W.block<3, 3>(o, 0) += w * p.Jm.transpose() * p.Js;
    }
  }
  for (int v = 1; v < views_; ++v) {
    const MotionPrior& pr = in_->prior[v];
    if (!pr.known) continue;
    const int o = 3 * (v - 1);
    const Vec3 is(1.0 / (pr.sigma_right_m * pr.sigma_right_m), 1.0 / (pr.sigma_forward_m * pr.sigma_forward_m),
                  1.0 / (pr.sigma_yaw_rad * pr.sigma_yaw_rad));
    const Vec3 r(pr.mean.right_m - motion_[v][0], pr.mean.forward_m - motion_[v][1], wrap(pr.mean.yaw_rad - motion_[v][2]));
    for (int j = 0; j < 3; ++j) {
      U_(o + j, o + j) += is[j];
      gm_(o + j) += is[j] * r[j];
    }
  }
  if (anchor_view_ > 0) {
    const int o = 3 * (anchor_view_ - 1);
    const Vec2 c = motion_[anchor_view_].head<2>();
    const double len = c.norm(), sa = 0.01 * anchor_length_;
    const Vec2 J = c / std::max(len, 1e-12);
    const double r = anchor_length_ - len;
    U_.block<2, 2>(o, o) += J * J.transpose() / (sa * sa);
    gm_.segment<2>(o) += J * r / (sa * sa);
  }
}

PredictFailure PlanarPredictor::covariance() {
  const int nm = 3 * (views_ - 1);
  linearise();
  S_ = U_;
  for (int i = 0; i < points_; ++i) {
    if (!active_[i]) continue;
    Eigen::SelfAdjointEigenSolver<Mat3> eig(V_[i]);
    if (!(eig.eigenvalues()[0] > 1e-12 * eig.eigenvalues()[2])) return PredictFailure::Degenerate;
    Vinv_[i] = V_[i].inverse();
    S_.noalias() -= W_[i] * Vinv_[i] * W_[i].transpose();
  }
  Eigen::SelfAdjointEigenSolver<MatM> eig(S_, Eigen::EigenvaluesOnly);
  const auto& ev = eig.eigenvalues();
  if (!(ev[0] > 1e-10 * ev[nm - 1])) return PredictFailure::Degenerate;
  Eigen::LDLT<MatM> ldlt(S_);
  cov_mm_.setIdentity(nm, nm);
  ldlt.solveInPlace(cov_mm_);
  return PredictFailure::None;
}

int PlanarPredictor::minimise() {
  const int nm = 3 * (views_ - 1);
  double lambda = 1e-4;
  double c0 = cost(motion_, structure_);
  if (!std::isfinite(c0)) return -1;
  int it = 0;
  for (; it < config_.max_iterations; ++it) {
    linearise();
    bool accepted = false;
    double c1 = c0;
    for (int attempt = 0; attempt < 12 && !accepted; ++attempt) {
      S_ = U_;
      for (int j = 0; j < nm; ++j) S_(j, j) += lambda * (U_(j, j) + 1e-9);
      bm_ = gm_;
      for (int i = 0; i < points_; ++i) {
        if (!active_[i]) continue;
        Mat3 Vd = V_[i];
        for (int j = 0; j < 3; ++j) Vd(j, j) += lambda * (V_[i](j, j) + 1e-9);
        Vinv_[i] = Vd.inverse();
        S_.noalias() -= W_[i] * Vinv_[i] * W_[i].transpose();
        bm_.noalias() -= W_[i] * (Vinv_[i] * gs_[i]);
      }
      Eigen::LDLT<MatM> ldlt(S_);
      dm_ = ldlt.solve(bm_);
      if (!dm_.allFinite()) {
        lambda *= 10;
        continue;
      }
      trial_motion_ = motion_;
      for (int v = 1; v < views_; ++v) trial_motion_[v] += dm_.segment<3>(3 * (v - 1));
      trial_structure_ = structure_;
      for (int i = 0; i < points_; ++i)
        if (active_[i]) trial_structure_[i] += Vinv_[i] * (gs_[i] - W_[i].transpose() * dm_);
      c1 = cost(trial_motion_, trial_structure_);
      if (c1 <= c0) {
        accepted = true;
        motion_ = trial_motion_;
        structure_ = trial_structure_;
        lambda = std::max(lambda * 0.1, 1e-12);
      } else {
        lambda *= 10;
      }
    }
    if (!accepted) {
      last_gain_ = 0.0;
      break;
    }
    const double gain = c0 - c1;
    c0 = c1;
    last_gain_ = gain / (1.0 + c0);
    if (gain <= 1e-12 * (1.0 + c0)) break;
  }
  return it;
}

PredictFailure PlanarPredictor::solve(const ViewSet& in, int skip_view, int skip_point) {
  solved_ = false;
  in_ = &in;
  skip_view_ = skip_view;
  skip_point_ = skip_point;
  views_ = in.views;
  points_ = in.points;
  iterations_ = 0;
  anchor_view_ = -1;
  active_.fill(false);
  low_parallax_.fill(false);
  if (views_ < 2) return failure_ = PredictFailure::TooFewViews;
  int n_active = 0;
  for (int i = 0; i < points_; ++i) {
    int n = 0;
    for (int k = 0; k < views_; ++k) n += (in.seen[k][i] && !(k == skip_view && i == skip_point)) ? 1 : 0;
    active_[i] = n >= 2;
    n_active += active_[i] ? 1 : 0;
  }
  if (n_active < 2) return failure_ = PredictFailure::TooFewPoints;
  // Metric when some view's odometry says it translated: that fixes the scale.
  metric_ = false;
  for (int k = 1; k < views_; ++k) {
    const MotionPrior& p = in.prior[k];
    if (p.known && std::hypot(p.mean.right_m, p.mean.forward_m) > 3 * std::max(p.sigma_right_m, p.sigma_forward_m))
      metric_ = true;
  }
  for (int k = 1; k < views_; ++k) {
    if (in.prior[k].known) continue;
    int n = 0;
    for (int i = 0; i < points_; ++i) n += (active_[i] && in.seen[k][i] && !(k == skip_view && i == skip_point)) ? 1 : 0;
    if (n < 2) return failure_ = PredictFailure::TooFewPoints;
  }
  if (PredictFailure f = initialise(); f != PredictFailure::None) return failure_ = f;
  n_active = 0;
  for (int i = 0; i < points_; ++i) n_active += active_[i] ? 1 : 0;
  if (n_active < 2) return failure_ = PredictFailure::BaselineTooShort;
  if (!metric_) {
    // The scale is free: hold the longest baseline at its initial length.
    double longest = 0;
    for (int k = 1; k < views_; ++k) {
      const double len = motion_[k].head<2>().norm();
      if (len > longest) {
        longest = len;
        anchor_view_ = k;
      }
    }
    if (!(longest > 0)) return failure_ = PredictFailure::BaselineTooShort;
    anchor_length_ = longest;
  }

  // Huber first (convex: no wrong basin from a rough start), then Cauchy
  // from there, which all but ignores a wrong track instead of letting it
  // pull with a bounded force.
  loss_ = Loss::Huber;
  const int it_huber = minimise();
  // A start with a seen point behind its camera: the observations contradict
  // each other.
  if (it_huber < 0) return failure_ = PredictFailure::Inconsistent;
  loss_ = Loss::Cauchy;
  const int it_cauchy = minimise();
  loss_ = Loss::Huber;  // the covariance: inliers at full weight
  if (it_cauchy < 0) return failure_ = PredictFailure::Inconsistent;
  iterations_ = it_huber + it_cauchy;
  // Out of iterations while still gaining: not there yet. (Creeping along a
  // flat valley at the end, a few points and no odometry, is there enough.)
  if (it_cauchy >= config_.max_iterations && last_gain_ > 1e-4) return failure_ = PredictFailure::NotConverged;
  // Most of a view's observations far off the fit: they do not come from one
  // planar motion (mistracked points, or a tilt or roll not rectified).
  for (int v = 0; v < views_; ++v) {
    std::array<double, kPredictMaxPoints> d;
    int m = 0;
    for (int i = 0; i < points_; ++i) {
      if (!active_[i] || !in.seen[v][i] || (v == skip_view && i == skip_point)) continue;
      const Projected p = project_inverse_depth(motion_[v], structure_[i], false);
      d[m++] = std::hypot(in.level[v][i].x - p.u, in.level[v][i].y - p.v) / sigma_level_;
    }
    if (m > 0 && median_of(d.data(), m) > config_.max_median_residual_sigmas) return failure_ = PredictFailure::Inconsistent;
  }
  if (PredictFailure f = covariance(); f != PredictFailure::None) return failure_ = f;
  std::array<double, kPredictMaxPoints> depth;
  int n = 0;
  double residual = 0;
  int n_obs = 0;
  for (int i = 0; i < points_; ++i) {
    if (!active_[i]) continue;
    depth[n++] = 1.0 / structure_[i][2];
    for (int v = 0; v < views_; ++v) {
      if (!in.seen[v][i] || (v == skip_view && i == skip_point)) continue;
      const Projected p = project_inverse_depth(motion_[v], structure_[i], false);
      residual += (in.level[v][i].x - p.u) * (in.level[v][i].x - p.u) + (in.level[v][i].y - p.v) * (in.level[v][i].y - p.v);
      ++n_obs;
    }
  }
  median_depth_ = median_of(depth.data(), n);
  rms_px_ = n_obs > 0 ? config_.focal_px * std::sqrt(residual / (2.0 * n_obs)) : 0.0;
  solved_ = true;
  return failure_ = PredictFailure::None;
}

Prediction PlanarPredictor::predict(int view, int point) const {
  Prediction out;
  if (view < 0 || view >= views_ || point < 0 || point >= points_) return out;  // UnknownPoint
  if (!solved_) {
    out.failure = failure_;
    return out;
  }
  if (!active_[point]) {
    out.failure = low_parallax_[point] ? PredictFailure::BaselineTooShort : PredictFailure::TooFewViews;
    return out;
  }
  const Projected p = project_inverse_depth(motion_[view], structure_[point], true);
  out.depth = p.Z;
  if (!(p.Z > config_.min_depth_ratio * median_depth_)) {
    out.failure = PredictFailure::BehindCamera;
    return out;
  }
  // Covariance of (motion of view, structure of point) from the inverse of
  // the normal matrix, by blocks of its Schur complement.
  const MatM3& W = W_[point];
  const Mat3& Vi = Vinv_[point];
  Mat3 Sss = Vi;
  Eigen::Matrix2d C;
  if (view == 0) {
    Sss += Vi * (W.transpose() * cov_mm_ * W) * Vi;
    C = p.Js * Sss * p.Js.transpose();
  } else {
    const int o = 3 * (view - 1);
    const Eigen::Matrix<double, 3, Eigen::Dynamic, 0, 3, kMaxMotion> WtC = W.transpose() * cov_mm_;
    Sss += Vi * (WtC * W) * Vi;
    const Mat3 Smm = cov_mm_.block<3, 3>(o, o);
    const Mat3 Ssm = -Vi * WtC.block<3, 3>(0, o);
    const Eigen::Matrix2d cross = p.Js * Ssm * p.Jm.transpose();
    C = p.Jm * Smm * p.Jm.transpose() + p.Js * Sss * p.Js.transpose() + cross + cross.transpose();
  }
  out.level = {p.u, p.v};
  out.cov = cv::Matx22d(C(0, 0), C(0, 1), C(1, 0), C(1, 1));
  out.failure = PredictFailure::None;
  return out;
}

ViewOffset PlanarPredictor::offset(int view) const {
  if (view <= 0 || view >= views_) return {};
  return {motion_[view][0], motion_[view][1], motion_[view][2]};
}

cv::Matx33d PlanarPredictor::offset_cov(int view) const {
  cv::Matx33d c = cv::Matx33d::zeros();
  if (!solved_ || view <= 0 || view >= views_) return c;
  const int o = 3 * (view - 1);
  for (int r = 0; r < 3; ++r)
    for (int q = 0; q < 3; ++q) c(r, q) = cov_mm_(o + r, o + q);
  return c;
}

// ------------------------------------------------------------ known structure

KnownPoint known_point(cv::Point2d key_level, const mapstore::DepthEstimate& d) {
  KnownPoint p;
  p.key_level = key_level;
  if (!d.known) return p;  // depth 0: unknown
  p.depth_m = d.depth_m;
  p.depth_var = d.depth_var;
  p.height_m = d.height_m;
  p.height_var = d.height_var;
  return p;
}

void KnownScene::reset(int n_points) {
  points = std::clamp(n_points, 0, kPredictMaxPoints);
  seen.fill(false);
  prior = MotionPrior{};
}

void KnownScene::observe(int i, cv::Point2d level_xy) {
  if (i < 0 || i >= points) return;
  level[i] = level_xy;
  seen[i] = true;
}

KeyScenePredictor::KeyScenePredictor(PredictorConfig config) : config_(config) {
  sigma_level_ = config_.pixel_sigma_px / config_.focal_px;
}

void KeyScenePredictor::structure_of(int i, Vec3& s, Mat3& cov) const {
  const KnownPoint& k = scene_->point[i];
  const double u = k.key_level.x, z = k.depth_m, h = -k.height_m;  // y down
  const double vu = sigma_level_ * sigma_level_, vz = std::max(k.depth_var, 0.0), vh = std::max(k.height_var, 0.0);
  // A triangulated height scales with its depth: correlate them, within what
  // the variances allow.
  const double limit = 0.99 * std::sqrt(vz * vh);
  const double czh = std::clamp(h / z * vz, -limit, limit);
  s = Vec3(u * z, z, h);
  cov << z * z * vu + u * u * vz, u * vz, u * czh,  //
      u * vz, vz, czh,                               //
      u * czh, czh, vh;
}

PredictFailure KeyScenePredictor::locate(const KnownScene& scene, int skip_point) {
  located_ = false;
  scene_ = &scene;
  used_ = 0;
  const double vmin = config_.min_height_px / config_.focal_px, k = config_.huber_sigmas;
  std::array<double, kPredictMaxPoints> depth;
  std::array<int, kPredictMaxPoints> idx;
  int nd = 0, at_height = 0, seen_without_depth = 0;
  for (int i = 0; i < scene.points; ++i) {
    if (!(scene.point[i].depth_m > 0)) {
      seen_without_depth += scene.seen[i] && i != skip_point ? 1 : 0;
      continue;
    }
    depth[nd++] = scene.point[i].depth_m;
    if (scene.seen[i] && i != skip_point) {
      idx[used_++] = i;
      if (std::abs(scene.level[i].y) < vmin) ++at_height;
    }
  }
  median_depth_ = nd > 0 ? median_of(depth.data(), nd) : 1.0;
  const MotionPrior& pr = scene.prior;
  if (used_ < 2 && !pr.known)
    return used_ + seen_without_depth >= 2 ? PredictFailure::NoDepth : PredictFailure::TooFewPoints;

  // Initial offset: weighted Procrustes between the map's ground positions and
  // those the current view's heights give; else the odometry; else none.
  std::array<Eigen::Vector2d, kPredictMaxPoints> a, b;
  std::array<double, kPredictMaxPoints> w;
  int m = 0;
  for (int j = 0; j < used_; ++j) {
    const int i = idx[j];
    Vec3 s;
    Mat3 cs;
    structure_of(i, s, cs);
    const cv::Point2d l = scene.level[i];
    if (std::abs(l.y) < vmin || s[2] / l.y <= 0) continue;
    a[m] = s.head<2>();
    b[m] = Eigen::Vector2d(l.x, 1.0) * (s[2] / l.y);
    const double qz = b[m].y();
    const double rel = cs(2, 2) / std::max(s[2] * s[2], 1e-12) + (sigma_level_ / l.y) * (sigma_level_ / l.y);
    w[m++] = 1.0 / (qz * qz * rel + cs(1, 1) + 1e-9);
  }
  motion_ = pr.known ? Vec3(pr.mean.right_m, pr.mean.forward_m, pr.mean.yaw_rad) : Vec3::Zero();
  Vec3 init;
  if (m >= 2 && procrustes(a.data(), b.data(), w.data(), m, init)) motion_ = init;

  // Gauss-Newton on the reprojections, each whitened by pixel noise plus its
  // structure's uncertainty, with the odometry prior: Huber, then Cauchy from
  // the Huber solution (as PlanarPredictor).
  Mat3 prior_info = Mat3::Zero();
  if (pr.known && pr.correlated) {
    Mat3 c;
    for (int r = 0; r < 3; ++r)
      for (int q = 0; q < 3; ++q) c(r, q) = pr.cov(r, q);
    const Eigen::LDLT<Mat3> ldlt(c);
    if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().minCoeff() > 0)) return PredictFailure::Degenerate;
    prior_info = ldlt.solve(Mat3::Identity());
  } else if (pr.known) {
    prior_info.diagonal() = Vec3(1.0 / (pr.sigma_right_m * pr.sigma_right_m), 1.0 / (pr.sigma_forward_m * pr.sigma_forward_m),
                                 1.0 / (pr.sigma_yaw_rad * pr.sigma_yaw_rad));
  }
  bool cauchy = false;
  auto evaluate = [&](const Vec3& mo, Mat3* H, Vec3* g) {
    double e = 0;
    if (H) {
      H->setZero();
      g->setZero();
    }
    for (int j = 0; j < used_; ++j) {
      const int i = idx[j];
      Vec3 s;
      Mat3 cs;
      structure_of(i, s, cs);
      const Projected p = project(mo, s, true);
      if (!(p.Z > 0)) return std::numeric_limits<double>::infinity();
      const Eigen::Vector2d r(scene.level[i].x - p.u, scene.level[i].y - p.v);
      const Eigen::Matrix2d R = sigma_level_ * sigma_level_ * Eigen::Matrix2d::Identity() + p.Js * cs * p.Js.transpose();
      const Eigen::Matrix2d Ri = R.inverse();
      const double d = std::sqrt(std::max(r.dot(Ri * r), 0.0));
      e += cauchy ? cauchy_cost(d, k) : huber_cost(d, k);
      if (H) {
        const double wt = cauchy ? cauchy_weight(d, k) : huber_weight(d, k);
        *H += wt * p.Jm.transpose() * Ri * p.Jm;
        *g += wt * p.Jm.transpose() * Ri * r;
      }
    }
    if (pr.known) {
      const Vec3 r(pr.mean.right_m - mo[0], pr.mean.forward_m - mo[1], wrap(pr.mean.yaw_rad - mo[2]));
      e += r.dot(prior_info * r);
      if (H) {
        *H += prior_info;
        *g += prior_info * r;
      }
    }
    return e;
  };
  Mat3 H;
  Vec3 g;
  double c0 = evaluate(motion_, &H, &g);
  if (!std::isfinite(c0)) {
    // A seen marker behind the camera at the start: try the odometry's word.
    if (!pr.known) return PredictFailure::Inconsistent;
    motion_ = Vec3(pr.mean.right_m, pr.mean.forward_m, pr.mean.yaw_rad);
    c0 = evaluate(motion_, &H, &g);
    if (!std::isfinite(c0)) return PredictFailure::Inconsistent;
  }
  for (int it = 0; it < 2 * config_.max_iterations; ++it) {
    Eigen::SelfAdjointEigenSolver<Mat3> eig(H);
    if (!(eig.eigenvalues()[0] > 1e-12 * eig.eigenvalues()[2]))
      return 2 * at_height > used_ ? PredictFailure::PointAtCameraHeight : PredictFailure::Degenerate;
    const Vec3 step = H.ldlt().solve(g);
    double t = 1.0, c1 = c0;
    Vec3 next = motion_;
    for (int half = 0; half < 20; ++half, t *= 0.5) {
      next = motion_ + t * step;
      c1 = evaluate(next, nullptr, nullptr);
      if (c1 <= c0) break;
    }
    const bool moved = c1 <= c0;
    if (moved) motion_ = next;
    const double gain = moved ? c0 - c1 : 0.0;
    c0 = evaluate(motion_, &H, &g);
    if (!moved || gain <= 1e-12 * (1.0 + c0) || step.norm() * t < 1e-13 || it + 1 == config_.max_iterations) {
      if (cauchy) break;
      cauchy = true;
      c0 = evaluate(motion_, &H, &g);
    }
  }
  // The covariance: inliers at full weight.
  cauchy = false;
  evaluate(motion_, &H, &g);
  Eigen::SelfAdjointEigenSolver<Mat3> eig(H);
  if (!(eig.eigenvalues()[0] > 1e-12 * eig.eigenvalues()[2]))
    return 2 * at_height > used_ ? PredictFailure::PointAtCameraHeight : PredictFailure::Degenerate;
  cov_ = H.inverse();
  // Unobservable in fact though invertible in floats: two markers at one
  // ground position (one above the other) leave the yaw free, two at camera
  // height leave the range free.
  if (!(std::sqrt(std::max(cov_(0, 0), cov_(1, 1))) <= config_.max_offset_sigma_m &&
        std::sqrt(cov_(2, 2)) <= config_.max_offset_sigma_rad))
    return 2 * at_height > used_ ? PredictFailure::PointAtCameraHeight : PredictFailure::Degenerate;
  // Two markers (or one and the odometry) cannot outvote a wrong track: a
  // residual far off the fit is refused rather than predicted from. More
  // markers leave it to the Cauchy loss.
  if (used_ > 0 && used_ <= 2) {
    std::array<double, kPredictMaxPoints> d;
    for (int j = 0; j < used_; ++j) {
      Vec3 s;
      Mat3 cs;
      structure_of(idx[j], s, cs);
      const Projected p = project(motion_, s, true);
      const Eigen::Vector2d r(scene.level[idx[j]].x - p.u, scene.level[idx[j]].y - p.v);
      const Eigen::Matrix2d R = sigma_level_ * sigma_level_ * Eigen::Matrix2d::Identity() + p.Js * cs * p.Js.transpose();
      d[j] = std::sqrt(std::max(r.dot(R.inverse() * r), 0.0));
    }
    if (median_of(d.data(), used_) > config_.max_median_residual_sigmas) return PredictFailure::Inconsistent;
  }
  for (int r = 0; r < 3; ++r)
    for (int q = 0; q < 3; ++q) offset_cov_(r, q) = cov_(r, q);
  located_ = true;
  return PredictFailure::None;
}

Prediction KeyScenePredictor::predict(int point) const {
  Prediction out;
  if (!scene_ || point < 0 || point >= scene_->points) return out;  // UnknownPoint
  if (!located_) {
    out.failure = PredictFailure::NotConverged;
    return out;
  }
  if (!(scene_->point[point].depth_m > 0)) {
    out.failure = PredictFailure::NoDepth;
    return out;
  }
  Vec3 s;
  Mat3 cs;
  structure_of(point, s, cs);
  const Projected p = project(motion_, s, true);
  out.depth = p.Z;
  if (!(p.Z > config_.min_depth_ratio * median_depth_)) {
    out.failure = PredictFailure::BehindCamera;
    return out;
  }
  const Eigen::Matrix2d C = p.Jm * cov_ * p.Jm.transpose() + p.Js * cs * p.Js.transpose();
  out.level = {p.u, p.v};
  out.cov = cv::Matx22d(C(0, 0), C(0, 1), C(1, 0), C(1, 1));
  out.failure = PredictFailure::None;
  return out;
}

ViewOffset KeyScenePredictor::offset() const { return {motion_[0], motion_[1], motion_[2]}; }

FloorPose camera_pose(double x_m, double y_m, double turret_rad, double mount_forward_m) {
  return {x_m + mount_forward_m * std::cos(turret_rad), y_m + mount_forward_m * std::sin(turret_rad), turret_rad};
}

MotionPrior carried_prior(const LastFix& fix, const FloorPose& now, const FloorPose& key, const PredictorConfig& config) {
  MotionPrior p;
  if (!fix.valid) return p;
  // This run's odometry and the taught one differ by a rigid motion, fixed
  // at the fix: the odometry's displacement since, turned by beta, moves the
  // fix's camera in the taught frame.
  const double beta = fix.camera.heading_rad - fix.odometry_camera.heading_rad;
  const double cb = std::cos(beta), sb = std::sin(beta);
  const double dx = now.x_m - fix.odometry_camera.x_m, dy = now.y_m - fix.odometry_camera.y_m;
  const Vec2 moved(cb * dx - sb * dy, sb * dx + cb * dy);
  const FloorPose here{fix.camera.x_m + moved.x(), fix.camera.y_m + moved.y(),
                       fix.camera.heading_rad + (now.heading_rad - fix.odometry_camera.heading_rad)};
  Mat3 fix_cov;
  for (int r = 0; r < 3; ++r)
    for (int q = 0; q < 3; ++q) fix_cov(r, q) = fix.cov(r, q);
  // The fix's heading error turns the whole displacement.
  Mat3 J = Mat3::Identity();
  J(0, 2) = -moved.y();
  J(1, 2) = moved.x();
  Mat3 cov = J * fix_cov * J.transpose();
  // Odometry noise: this run's since the fix, and the teaching run's between
  // the fix's key scene and this one (the chord; its trail is not here).
  const double taught_m = std::hypot(key.x_m - fix.camera.x_m, key.y_m - fix.camera.y_m);
  const double taught_rad = std::abs(wrap(key.heading_rad - fix.camera.heading_rad));
  const double st = config.odometry_sigma_per_m;
  const double tr = config.odometry_rad_per_m, rr = config.odometry_rad_per_rad;
  const double var_t = st * st * (fix.driven_m * fix.driven_m + taught_m * taught_m);
  const double var_h = tr * tr * (fix.driven_m * fix.driven_m + taught_m * taught_m) +
                       rr * rr * (fix.turned_rad * fix.turned_rad + taught_rad * taught_rad);
  cov(0, 0) += var_t;
  cov(1, 1) += var_t;
  cov(2, 2) += var_h;
  // Into the key scene's camera frame (offset_between's Jacobian).
  const double c = std::cos(key.heading_rad), s = std::sin(key.heading_rad);
  Mat3 A;
  A << s, -c, 0.0,  //
      c, s, 0.0,    //
      0.0, 0.0, 1.0;
  const Mat3 off = A * cov * A.transpose();
  p.known = true;
  p.mean = offset_between(key, here);
  p.correlated = true;
  for (int r = 0; r < 3; ++r)
    for (int q = 0; q < 3; ++q) p.cov(r, q) = off(r, q);
  p.sigma_right_m = std::sqrt(off(0, 0));
  p.sigma_forward_m = std::sqrt(off(1, 1));
  p.sigma_yaw_rad = std::sqrt(off(2, 2));
  return p;
}

namespace {

// The markers of the input not tracked, predicted by the located `predictor`;
// by odometry, only those whose window fits the search limit.
void publish_predictions(const PredictorInput& in, const CameraModel& camera, const KeyScenePredictor& predictor,
                         bool by_odometry, MarkerPredictions& out) {
  out.failure = 0;
  out.by_odometry = by_odometry;
  out.used_points = predictor.used_points();
  const ViewOffset o = predictor.offset();
  out.right_m = static_cast<float>(o.right_m);
  out.forward_m = static_cast<float>(o.forward_m);
  out.yaw_rad = static_cast<float>(o.yaw_rad);
  const double f = camera.focal_px();
  const PredictorConfig& config = predictor.config();
  const int n = std::clamp(in.count, 0, kPredictMaxPoints);
  for (int i = 0; i < n; ++i) {
    if (in.seen[i] || !in.depth_known[i]) continue;
    const Prediction p = predictor.predict(i);
    if (!p.ok()) continue;
    const auto px = camera.pixel_from_level(p.level);
    const double sigma = p.sigma_px(f, f);
    if (!px || !std::isfinite(sigma)) continue;
    if (by_odometry && !(config.window_sigmas * sigma <= config.max_window_px)) {
      ++out.refused_wide;
      continue;
    }
    const int k = out.count++;
    out.id[k] = in.id[i];
    out.x[k] = static_cast<float>(px->x);
    out.y[k] = static_cast<float>(px->y);
    out.sigma_px[k] = static_cast<float>(sigma);
  }
  if (by_odometry && out.count == 0 && out.refused_wide > 0)
    out.failure = static_cast<uint8_t>(PredictFailure::WindowTooLarge);
}

}  // namespace

void predict_markers(const PredictorInput& in, const CameraModel& camera, KeyScenePredictor& predictor,
                     KnownScene& scene, MarkerPredictions& out) {
  LastFix none;
  predict_markers(in, camera, predictor, scene, none, out);
}

void predict_markers(const PredictorInput& in, const CameraModel& camera, KeyScenePredictor& predictor,
                     KnownScene& scene, LastFix& fix, MarkerPredictions& out) {
  out = MarkerPredictions{};
  out.based_on_frame_seq = in.frame_seq;
  out.key_scene = in.key_scene;
  // The odometry since the fix, integrated over every input; without it the
  // fix cannot be carried, and is dropped.
  const double mount = camera.mount_forward_m;
  if (!in.odometry_known) {
    fix.valid = fix.have_last = false;
  } else {
    if (fix.have_last) {
      fix.driven_m += std::hypot(in.odo_x_m - fix.last_x_m, in.odo_y_m - fix.last_y_m);
      fix.turned_rad += std::abs(in.odo_turret_rad - fix.last_turret_rad);
    }
    fix.have_last = true;
    fix.last_x_m = in.odo_x_m;
    fix.last_y_m = in.odo_y_m;
    fix.last_turret_rad = in.odo_turret_rad;
  }
  if (in.key_scene == 0) return;
  const int n = std::clamp(in.count, 0, kPredictMaxPoints);
  scene.reset(n);
  for (int i = 0; i < n; ++i) {
    mapstore::DepthEstimate d;
    d.known = in.depth_known[i];
    d.depth_m = in.depth_m[i];
    d.depth_var = in.depth_var[i];
    d.height_m = in.height_m[i];
    d.height_var = in.height_var[i];
    scene.point[i] = known_point({in.key_u[i], in.key_v[i]}, d);
    if (in.seen[i]) scene.observe(i, {in.u[i], in.v[i]});
  }
  const PredictFailure located = predictor.locate(scene);
  out.failure = static_cast<uint8_t>(located);
  const bool taught = in.odometry_known && in.key_sequence != 0;
  const FloorPose key = camera_pose(in.key_x_m, in.key_y_m, in.key_turret_rad, mount);
  if (located == PredictFailure::None) {
    if (taught) {
      // A visual fix: the camera in the key scene's taught odometry.
      const ViewOffset o = predictor.offset();
      const double c = std::cos(key.heading_rad), s = std::sin(key.heading_rad);
      fix.valid = true;
      fix.sequence = in.key_sequence;
      fix.camera = {key.x_m + o.right_m * s + o.forward_m * c, key.y_m - o.right_m * c + o.forward_m * s,
                    key.heading_rad + o.yaw_rad};
      const cv::Matx33d B(s, c, 0.0, -c, s, 0.0, 0.0, 0.0, 1.0);
      fix.cov = B * predictor.offset_cov() * B.t();
      fix.odometry_camera = camera_pose(in.odo_x_m, in.odo_y_m, in.odo_turret_rad, mount);
      fix.driven_m = fix.turned_rad = 0.0;
    }
    publish_predictions(in, camera, predictor, false, out);
    return;
  }
  // Too few tracked markers with depths: the fix carried by the odometry,
  // if it is in this key scene's taught odometry.
  if (located != PredictFailure::TooFewPoints && located != PredictFailure::NoDepth) return;
  if (!taught || !fix.valid || fix.sequence != in.key_sequence) return;
  scene.prior = carried_prior(fix, camera_pose(in.odo_x_m, in.odo_y_m, in.odo_turret_rad, mount), key, predictor.config());
  const PredictFailure carried = predictor.locate(scene);
  out.failure = static_cast<uint8_t>(carried);
  if (carried != PredictFailure::None) return;
  publish_predictions(in, camera, predictor, true, out);
}

}  // namespace pipeline
