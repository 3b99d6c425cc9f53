// CameraModel: see camera_model.hpp. The distortion model is OpenCV's (k1, k2,
// p1, p2, k3), so projections agree with cv::projectPoints.
#include "pipeline/camera_model.hpp"

#include "pipeline/yaml_file.hpp"

#include <cmath>
#include <limits>
#include <numbers>

namespace pipeline {

std::optional<cv::Point2d> CameraModel::project_camera(const cv::Vec3d& pc) const {
  if (pc[2] <= 1e-6) return std::nullopt;
  const double x = pc[0] / pc[2], y = pc[1] / pc[2];
  const double r2 = x * x + y * y;
  const double radial = 1 + dist[0] * r2 + dist[1] * r2 * r2 + dist[4] * r2 * r2 * r2;
  const double xd = x * radial + 2 * dist[2] * x * y + dist[3] * (r2 + 2 * x * x);
  const double yd = y * radial + dist[2] * (r2 + 2 * y * y) + 2 * dist[3] * x * y;
  return cv::Point2d(K(0, 0) * xd + K(0, 1) * yd + K(0, 2), K(1, 1) * yd + K(1, 2));
}

cv::Vec3d CameraModel::ray(double px, double py) const {
  const double yd = (py - K(1, 2)) / K(1, 1);
  const double xd = (px - K(0, 2) - K(0, 1) * yd) / K(0, 0);
  double x = xd, y = yd;
  // Fixed-point undistortion, refined until the reprojection is exact to
  // well below a thousandth of a pixel.
  for (int it = 0; it < 50; ++it) {
    const double r2 = x * x + y * y;
    const double radial = 1 + dist[0] * r2 + dist[1] * r2 * r2 + dist[4] * r2 * r2 * r2;
    const double dx = 2 * dist[2] * x * y + dist[3] * (r2 + 2 * x * x);
    const double dy = dist[2] * (r2 + 2 * y * y) + 2 * dist[3] * x * y;
    const double nx = (xd - dx) / radial, ny = (yd - dy) / radial;
    const bool done = std::abs(nx - x) < 1e-12 && std::abs(ny - y) < 1e-12;
    x = nx;
    y = ny;
    if (done) break;
  }
  return {x, y, 1.0};
}

// The tilted camera's axes in the level frame: its optical axis is
// (0, sin t, cos t) (down is +y), its y axis (0, cos t, -sin t).
cv::Vec3d CameraModel::level_ray(const cv::Vec3d& r) const {
  const double c = std::cos(tilt_rad), s = std::sin(tilt_rad);
  return {r[0], c * r[1] + s * r[2], -s * r[1] + c * r[2]};
}

cv::Point2d CameraModel::level(cv::Point2d pixel) const {
  const cv::Vec3d l = level_ray(ray(pixel.x, pixel.y));
  if (l[2] <= 1e-9) {
    const double nan = std::numeric_limits<double>::quiet_NaN();
    return {nan, nan};
  }
  return {l[0] / l[2], l[1] / l[2]};
}

std::optional<cv::Point2d> CameraModel::pixel_from_level(cv::Point2d lv) const {
  const double c = std::cos(tilt_rad), s = std::sin(tilt_rad);
  const cv::Vec3d pc(lv.x, c * lv.y - s, s * lv.y + c);
  return project_camera(pc);
}

rt::Result<CameraModel> load_camera(const std::string& path) {
  CameraModel cam;
  auto opened = open_yaml(path, "calibration file");
  if (!opened) return opened.error();
  try {
    cv::FileStorage& fs = **opened;
    cv::Mat K, D;
    fs["camera_matrix"] >> K;
    fs["distortion_coefficients"] >> D;
    if (K.empty() || K.rows != 3 || K.cols != 3) return rt::make_error(path + ": key 'camera_matrix' must be a 3x3 matrix");
    if (D.empty() || D.total() < 4 || D.total() > 5)
      return rt::make_error(path + ": key 'distortion_coefficients' must hold 4 or 5 values (k1 k2 p1 p2 [k3])");
    K.convertTo(K, CV_64F);
    D.convertTo(D, CV_64F);
    cam.K = cv::Matx33d(K.ptr<double>());
    if (!(cam.K(0, 0) > 0) || !(cam.K(1, 1) > 0))
      return rt::make_error(path + ": key 'camera_matrix' must have positive focal lengths");
    for (int i = 0; i < static_cast<int>(D.total()); ++i) cam.dist[i] = D.ptr<double>()[i];
    if (!fs["image_width"].empty()) cam.width = static_cast<int>(fs["image_width"]);
    if (!fs["image_height"].empty()) cam.height = static_cast<int>(fs["image_height"]);
    if (cam.width < 16 || cam.height < 16 || cam.width > 4096 || cam.height > 4096)
      return rt::make_error(path + ": keys 'image_width'/'image_height' out of range (16..4096)");
    if (!fs["mount_height_m"].empty()) cam.mount_height_m = static_cast<double>(fs["mount_height_m"]);
    if (!fs["mount_forward_m"].empty()) cam.mount_forward_m = static_cast<double>(fs["mount_forward_m"]);
    if (!fs["tilt_deg"].empty()) {
      const double tilt_deg = static_cast<double>(fs["tilt_deg"]);
      if (!(std::abs(tilt_deg) < 80.0)) return rt::make_error(path + ": key 'tilt_deg' must lie within -80..80");
      cam.tilt_rad = tilt_deg * std::numbers::pi / 180.0;
    }
  } catch (const cv::Exception& e) {
    return rt::make_error(path + ": " + e.msg);
  }
  return cam;
}

}  // namespace pipeline
