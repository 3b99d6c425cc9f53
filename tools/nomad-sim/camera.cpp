// CameraModel: see camera.hpp. The distortion model is OpenCV's (k1, k2, p1,
// p2, k3), so projections agree with cv::projectPoints.
#include "camera.hpp"

#include "pipeline/yaml_file.hpp"

#include <cmath>
#include <numbers>

namespace sim {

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

rt::Result<CameraModel> load_camera(const std::string& path) {
  CameraModel cam;
  auto opened = pipeline::open_yaml(path, "calibration file");
  if (!opened) return opened.error();
  try {
    cv::FileStorage& fs = **opened;
    cv::Mat K, D;
    fs["camera_matrix"] >> K;
    fs["distortion_coefficients"] >> D;
    if (K.empty() || K.rows != 3 || K.cols != 3) return rt::make_error(path + ": key 'camera_matrix' must be a 3x3 matrix");
    if (D.empty() || D.total() < 4 || D.total() > 5 || D.total() == 0)
      return rt::make_error(path + ": key 'distortion_coefficients' must hold 4 or 5 values (k1 k2 p1 p2 [k3])");
    K.convertTo(K, CV_64F);
    D.convertTo(D, CV_64F);
    cam.K = cv::Matx33d(K.ptr<double>());
    for (int i = 0; i < static_cast<int>(D.total()); ++i) cam.dist[i] = D.ptr<double>()[i];
    if (!fs["image_width"].empty()) cam.width = static_cast<int>(fs["image_width"]);
    if (!fs["image_height"].empty()) cam.height = static_cast<int>(fs["image_height"]);
    if (cam.width < 16 || cam.height < 16 || cam.width > 4096 || cam.height > 4096)
      return rt::make_error(path + ": image_width/image_height out of range");
    if (!fs["mount_height_m"].empty()) cam.mount_height_m = static_cast<double>(fs["mount_height_m"]);
    if (!fs["mount_forward_m"].empty()) cam.mount_forward_m = static_cast<double>(fs["mount_forward_m"]);
    if (!fs["tilt_deg"].empty()) cam.tilt_rad = static_cast<double>(fs["tilt_deg"]) * std::numbers::pi / 180.0;
  } catch (const cv::Exception& e) {
    return rt::make_error(path + ": " + e.msg);
  }
  return cam;
}

CameraPose camera_pose(const CameraModel& cam, double x, double y, double turret) {
  const double c = std::cos(turret), s = std::sin(turret);
  const double ct = std::cos(cam.tilt_rad), st = std::sin(cam.tilt_rad);
  const cv::Vec3d z(c * ct, s * ct, -st);  // forward, tilted down
  const cv::Vec3d xr(s, -c, 0.0);          // right
  const cv::Vec3d yd = z.cross(xr);        // down
  CameraPose p;
  p.position = cv::Vec3d(x + cam.mount_forward_m * c, y + cam.mount_forward_m * s, cam.mount_height_m);
  p.R_wc = cv::Matx33d(xr[0], yd[0], z[0], xr[1], yd[1], z[1], xr[2], yd[2], z[2]);
  return p;
}

}  // namespace sim
