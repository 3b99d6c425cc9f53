// camera_pose: see camera.hpp. The model itself is pipeline::CameraModel.
#include "camera.hpp"

#include <cmath>

namespace sim {

CameraPose camera_pose(const pipeline::CameraModel& cam, double x, double y, double turret) {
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
