// Renders what the turret camera sees in a World, and answers the ground-truth
// question "where in this image is that world point, if visible?".
// Walls are vertical, so the wall a pixel sees depends only on the pixel's
// azimuth: each frame casts one 2-D ray per azimuth bin (a few per pixel
// column), then every pixel intersects its own exact ray with that bin's wall
// and looks its texture up bilinearly. Floor and ceiling are planes. Frames
// are deterministic; supersampling (k x k, area-averaged) anti-aliases edges.
#pragma once

#include <opencv2/core.hpp>

#include <optional>
#include <vector>

#include "camera.hpp"
#include "world.hpp"

namespace sim {

struct Hit {
  int wall = -1;   // -1: nothing within range
  double t = 0.0;  // horizontal distance
};

class Renderer {
 public:
  Renderer(const World& world, const pipeline::CameraModel& camera, int supersample = 1);

  // out: CV_8UC1 (grey) or CV_8UC3 (BGR), camera.width x camera.height.
  void render(const CameraPose& pose, cv::Mat& out);

  // Pixel of world point p (OpenCV pixel convention), or nothing when it is
  // behind the camera, outside the image, or hidden behind a wall.
  std::optional<cv::Point2d> project(const CameraPose& pose, const cv::Point3d& p) const;

  // The world point a pixel sees (wall, floor or ceiling), or nothing.
  std::optional<cv::Point3d> backproject(const CameraPose& pose, cv::Point2d pixel) const;

  // Nearest wall along a horizontal ray from (x, y) in direction angle.
  Hit cast(double x, double y, double angle) const;

  const World& world() const { return world_; }
  const pipeline::CameraModel& camera() const { return camera_; }

 private:
  template <int C>
  void render_channels(const CameraPose& pose, cv::Mat& target);

  const World& world_;
  pipeline::CameraModel camera_;
  int ss_;
  int w_, h_;  // internal (supersampled) size
  // Per internal pixel, in the turret frame: azimuth as cos/sin, and the
  // ray's vertical slope dz / horizontal length.
  std::vector<float> cos_a_, sin_a_, slope_, inv_slope_;
  std::vector<uint16_t> bin_;
  int bins_ = 0;
  double alpha_min_ = 0.0, alpha_step_ = 0.0;
  // Per frame scratch, allocated once.
  struct WallFrame {
    float num = 0, u_cam = 0, top = 0, ex = 0, ey = 0, length = 0, brightness = 1, sx = 0, sy = 0;
    int side = 1;
    const cv::Mat* tex = nullptr;
    std::vector<int> overlays;  // on the side the camera sees
  };
  std::vector<WallFrame> wall_frame_;
  std::vector<int> bin_wall_;
  std::vector<std::array<int, 3>> bin_overlays_;
  cv::Mat internal_;
};

}  // namespace sim
