// Renderer: see renderer.hpp.
#include "renderer.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>

namespace sim {
namespace {

constexpr double kFar = 1e6;

// Bilinear sample of a tiled texture at continuous texel coordinates
// (texel centres at i + 0.5), wrapping in both directions.
// Bilinear blend of the 2x2 texels at (x0|x1, row0|row1), C channels.
template <int C>
inline void blend(const uchar* r0, const uchar* r1, int x0, int x1, float wx, float wy, float* out) {
  for (int c = 0; c < C; ++c) {
    const float top = r0[x0 * C + c] + wx * (r0[x1 * C + c] - r0[x0 * C + c]);
    const float bot = r1[x0 * C + c] + wx * (r1[x1 * C + c] - r1[x0 * C + c]);
    out[c] = top + wy * (bot - top);
  }
}

inline int fast_floor(float v) {
  const int i = static_cast<int>(v);
  return i - (v < static_cast<float>(i));
}

// Bilinear sample of a tiled texture at continuous texel coordinates
// (texel centres at i + 0.5), wrapping in both directions. Surface tiles are
// power-of-two sized at load, so wrapping is a mask.
template <int C>
inline void sample_tiled(const cv::Mat& tex, float fx, float fy, float* out) {
  if (tex.cols == 1 && tex.rows == 1) {  // a flat colour: nothing to interpolate
    for (int c = 0; c < C; ++c) out[c] = tex.data[c];
    return;
  }
  const int mx = tex.cols - 1, my = tex.rows - 1;
  const float x = fx - 0.5f, y = fy - 0.5f;
  const int xi = fast_floor(x), yi = fast_floor(y);
  const float wx = x - static_cast<float>(xi), wy = y - static_cast<float>(yi);
  const int x0 = xi & mx, y0 = yi & my, x1 = (xi + 1) & mx, y1 = (yi + 1) & my;
  blend<C>(tex.ptr<uchar>(y0), tex.ptr<uchar>(y1), x0, x1, wx, wy, out);
}

// Bilinear sample clamped at the edges (overlay content).
template <int C>
inline void sample_clamped(const cv::Mat& tex, double fx, double fy, float* out) {
  const double x = std::clamp(fx - 0.5, 0.0, tex.cols - 1.0), y = std::clamp(fy - 0.5, 0.0, tex.rows - 1.0);
  const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
  const int x1 = std::min(x0 + 1, tex.cols - 1), y1 = std::min(y0 + 1, tex.rows - 1);
  blend<C>(tex.ptr<uchar>(y0), tex.ptr<uchar>(y1), x0, x1, static_cast<float>(x - x0), static_cast<float>(y - y0), out);
}

template <int C>
const cv::Mat& texture(const Surface& s) {
  return C == 1 ? s.gray : s.bgr;
}
template <int C>
const cv::Mat& texture(const Overlay& o) {
  return C == 1 ? o.gray : o.bgr;
}

}  // namespace

Renderer::Renderer(const World& world, const pipeline::CameraModel& camera, int supersample)
    : world_(world), camera_(camera), ss_(std::max(1, supersample)) {
  w_ = camera.width * ss_;
  h_ = camera.height * ss_;
  const std::size_t n = static_cast<std::size_t>(w_) * h_;
  cos_a_.resize(n);
  sin_a_.resize(n);
  slope_.resize(n);
  inv_slope_.resize(n);
  bin_.resize(n);
  const CameraPose p0 = camera_pose(camera, 0.0, 0.0, 0.0);
  std::vector<double> alpha(n);
  double amin = 1e9, amax = -1e9;
  for (int y = 0; y < h_; ++y)
    for (int x = 0; x < w_; ++x) {
      // Internal pixel centre in output-pixel coordinates.
      const double px = (x + 0.5) / ss_ - 0.5, py = (y + 0.5) / ss_ - 0.5;
      const cv::Vec3d d = p0.R_wc * camera.ray(px, py);
      const double horiz = std::hypot(d[0], d[1]);
      const std::size_t i = static_cast<std::size_t>(y) * w_ + x;
      alpha[i] = std::atan2(d[1], d[0]);
      cos_a_[i] = static_cast<float>(d[0] / horiz);
      sin_a_[i] = static_cast<float>(d[1] / horiz);
      slope_[i] = static_cast<float>(d[2] / horiz);
      inv_slope_[i] = std::abs(d[2]) > 1e-12 ? static_cast<float>(horiz / d[2]) : 0.0f;
      amin = std::min(amin, alpha[i]);
      amax = std::max(amax, alpha[i]);
    }
  bins_ = std::min(65535, camera.width * 4);
  alpha_min_ = amin;
  alpha_step_ = (amax - amin) / bins_ + 1e-12;
  for (std::size_t i = 0; i < n; ++i)
    bin_[i] = static_cast<uint16_t>(std::min(bins_ - 1, static_cast<int>((alpha[i] - amin) / alpha_step_)));
  bin_wall_.resize(static_cast<std::size_t>(bins_));
  bin_overlays_.resize(static_cast<std::size_t>(bins_));
}

Hit Renderer::cast(double x, double y, double angle) const {
  const double dx = std::cos(angle), dy = std::sin(angle);
  Hit best{-1, kFar};
  for (std::size_t i = 0; i < world_.walls.size(); ++i) {
    const Wall& w = world_.walls[i];
    const double ex = w.dir.x * w.length, ey = w.dir.y * w.length;
    const double denom = dx * ey - dy * ex;
    if (std::abs(denom) < 1e-12) continue;
    const double ax = w.a.x - x, ay = w.a.y - y;
    const double t = (ax * ey - ay * ex) / denom;
    const double s = (ax * dy - ay * dx) / denom;
    if (t > 1e-9 && s >= 0.0 && s <= 1.0 && t < best.t) best = {static_cast<int>(i), t};
  }
  return best;
}

template <int C>
void Renderer::render_channels(const CameraPose& pose, cv::Mat& target) {
  const double cx = pose.position[0], cy = pose.position[1], ch = pose.position[2];
  // Turret yaw from the camera's right axis (s, -c, 0).
  const double yaw = std::atan2(pose.R_wc(0, 0), -pose.R_wc(1, 0));
  const float ceiling = static_cast<float>(world_.ceiling_height);
  const std::size_t nwalls = world_.walls.size();

  // Per wall and per overlay this frame, everything the pixel loop needs,
  // in float: the side the camera is on, the intersection constants for rays
  // from the camera, texture scales.
  wall_frame_.resize(nwalls);
  for (std::size_t i = 0; i < nwalls; ++i) {
    const Wall& w = world_.walls[i];
    WallFrame& f = wall_frame_[i];
    const double ax = w.a.x - cx, ay = w.a.y - cy;
    f.num = static_cast<float>(ax * w.dir.y - ay * w.dir.x);
    f.u_cam = static_cast<float>(-(ax * w.dir.x + ay * w.dir.y));
    f.side = (w.dir.x * -ay - w.dir.y * -ax) > 0 ? 1 : -1;
    f.top = static_cast<float>(std::min(w.height, world_.ceiling_height));
    f.ex = static_cast<float>(w.dir.x);
    f.ey = static_cast<float>(w.dir.y);
    f.length = static_cast<float>(w.length);
    f.brightness = static_cast<float>(w.brightness);
    f.tex = &texture<C>(w.surface);
    f.sx = static_cast<float>(f.tex->cols / w.surface.tile_w_m);
    f.sy = static_cast<float>(f.tex->rows / w.surface.tile_h_m);
    f.overlays.clear();
  }
  for (std::size_t o = 0; o < world_.overlays.size(); ++o) {
    const Overlay& ol = world_.overlays[o];
    if (ol.side == wall_frame_[static_cast<std::size_t>(ol.wall)].side)
      wall_frame_[static_cast<std::size_t>(ol.wall)].overlays.push_back(static_cast<int>(o));
  }
  for (int b = 0; b < bins_; ++b) {
    const double a = yaw + alpha_min_ + (b + 0.5) * alpha_step_;
    const Hit hit = cast(cx, cy, a);
    bin_wall_[static_cast<std::size_t>(b)] = hit.wall;
    auto& ov = bin_overlays_[static_cast<std::size_t>(b)];
    ov = {-1, -1, -1};
    if (hit.wall < 0) continue;
    const Wall& w = world_.walls[static_cast<std::size_t>(hit.wall)];
    const WallFrame& f = wall_frame_[static_cast<std::size_t>(hit.wall)];
    const double u = f.u_cam + hit.t * (std::cos(a) * w.dir.x + std::sin(a) * w.dir.y);
    const double margin = hit.t * alpha_step_ * 2 + 1e-3;
    int k = 0;
    for (int o : f.overlays) {
      const Overlay& ol = world_.overlays[static_cast<std::size_t>(o)];
      if (k < 3 && u >= ol.u0 - margin && u <= ol.u0 + ol.width + margin) ov[static_cast<std::size_t>(k++)] = o;
    }
  }

  const Surface& floor = world_.floor;
  const Surface& ceil = world_.ceiling;
  const cv::Mat& ftex = texture<C>(floor);
  const cv::Mat& ctex = texture<C>(ceil);
  const float f_sx = static_cast<float>(ftex.cols / floor.tile_w_m), f_sy = static_cast<float>(ftex.rows / floor.tile_h_m);
  const float c_sx = static_cast<float>(ctex.cols / ceil.tile_w_m), c_sy = static_cast<float>(ctex.rows / ceil.tile_h_m);
  const float fcx = static_cast<float>(cx), fcy = static_cast<float>(cy), fch = static_cast<float>(ch);
  const float fcyaw = static_cast<float>(std::cos(yaw)), fsyaw = static_cast<float>(std::sin(yaw));
  const float floor_k = -fch, ceil_k = ceiling - fch;
  for (int y = 0; y < h_; ++y) {
    uchar* row = target.ptr<uchar>(y);
    const std::size_t base = static_cast<std::size_t>(y) * w_;
    for (int x = 0; x < w_; ++x) {
      const std::size_t i = base + static_cast<std::size_t>(x);
      const float ca = cos_a_[i], sa = sin_a_[i], s = slope_[i];
      const float dx = fcyaw * ca - fsyaw * sa, dy = fsyaw * ca + fcyaw * sa;
      float px[C];
      bool done = false;
      const int wi = bin_wall_[bin_[i]];
      if (wi >= 0) {
        const WallFrame& f = wall_frame_[static_cast<std::size_t>(wi)];
        const float denom = dx * f.ey - dy * f.ex;
        const float t = std::abs(denom) > 1e-9f ? f.num / denom : static_cast<float>(kFar);
        const float z = fch + s * t;
        if (t > 0 && z >= 0.0f && z <= f.top) {
          const float u = std::clamp(f.u_cam + t * (dx * f.ex + dy * f.ey), 0.0f, f.length);
          for (int oi : bin_overlays_[bin_[i]]) {
            if (oi < 0) break;
            const Overlay& o = world_.overlays[static_cast<std::size_t>(oi)];
            if (u < o.u0 || u > o.u0 + o.width || z < o.z0 || z > o.z0 + o.height) continue;
            const cv::Mat& tex = texture<C>(o);
            const double fx = (o.side > 0 ? (o.u0 + o.width - u) : (u - o.u0)) / o.width * tex.cols;
            const double fy = (o.z0 + o.height - z) / o.height * tex.rows;
            sample_clamped<C>(tex, fx, fy, px);
            done = true;
            break;
          }
          // Tile rows run downward from each tile's top edge.
          if (!done) sample_tiled<C>(*f.tex, u * f.sx, (f.top - z) * f.sy, px);
          done = true;
          if (f.brightness != 1.0f)
            for (int c = 0; c < C; ++c) px[c] *= f.brightness;
        }
      }
      if (!done) {
        if (s < 0) {
          const float t = floor_k * inv_slope_[i];
          sample_tiled<C>(ftex, (fcx + t * dx) * f_sx, (fcy + t * dy) * f_sy, px);
        } else {
          const float t = s > 1e-6f ? ceil_k * inv_slope_[i] : static_cast<float>(kFar);
          sample_tiled<C>(ctex, (fcx + t * dx) * c_sx, (fcy + t * dy) * c_sy, px);
        }
      }
      for (int c = 0; c < C; ++c) row[x * C + c] = static_cast<uchar>(std::min(255.0f, std::max(0.0f, px[c] + 0.5f)));
    }
  }
}

void Renderer::render(const CameraPose& pose, cv::Mat& out) {
  const int type = out.empty() ? CV_8UC1 : out.type();
  CV_Assert(type == CV_8UC1 || type == CV_8UC3);
  out.create(camera_.height, camera_.width, type);
  cv::Mat& target = ss_ == 1 ? out : internal_;
  if (ss_ > 1) internal_.create(h_, w_, type);
  if (type == CV_8UC1) render_channels<1>(pose, target);
  else render_channels<3>(pose, target);
  if (ss_ > 1) cv::resize(internal_, out, out.size(), 0, 0, cv::INTER_AREA);
}

std::optional<cv::Point3d> Renderer::backproject(const CameraPose& pose, cv::Point2d pixel) const {
  const cv::Vec3d d = pose.R_wc * camera_.ray(pixel.x, pixel.y);
  const double horiz = std::hypot(d[0], d[1]);
  const cv::Vec3d& c = pose.position;
  double t_plane = kFar;  // along d, to the floor or ceiling
  if (d[2] < -1e-12) t_plane = -c[2] / d[2];
  else if (d[2] > 1e-12) t_plane = (world_.ceiling_height - c[2]) / d[2];
  if (horiz > 1e-12) {
    const Hit hit = cast(c[0], c[1], std::atan2(d[1], d[0]));
    if (hit.wall >= 0 && hit.t / horiz < t_plane) t_plane = hit.t / horiz;
  }
  if (t_plane >= kFar) return std::nullopt;
  return cv::Point3d(c[0] + t_plane * d[0], c[1] + t_plane * d[1], c[2] + t_plane * d[2]);
}

std::optional<cv::Point2d> Renderer::project(const CameraPose& pose, const cv::Point3d& p) const {
  const cv::Vec3d d(p.x - pose.position[0], p.y - pose.position[1], p.z - pose.position[2]);
  const cv::Vec3d pc = pose.R_wc.t() * d;
  const auto px = camera_.project_camera(pc);
  if (!px) return std::nullopt;
  if (px->x < -0.5 || px->y < -0.5 || px->x > camera_.width - 0.5 || px->y > camera_.height - 0.5) return std::nullopt;
  if (p.z < 0.0 || p.z > world_.ceiling_height) return std::nullopt;
  const double dist = std::hypot(d[0], d[1]);
  const Hit hit = cast(pose.position[0], pose.position[1], std::atan2(d[1], d[0]));
  if (hit.wall >= 0 && hit.t < dist - 1e-4) return std::nullopt;  // occluded
  return px;
}

}  // namespace sim
