// The simulated camera: intrinsics and distortion from an OpenCV calibration
// YAML (camera_matrix / distortion_coefficients, as
// opencv_interactive-calibration writes them), mounted on the turret at a
// height, a forward offset and a downward tilt. Pose conventions: world x, y
// on the floor, z up; camera frame as OpenCV (x right, y down, z forward).
#pragma once

#include <opencv2/core.hpp>

#include <optional>
#include <string>

#include "rt/result.hpp"

namespace sim {

struct CameraModel {
  // Defaults: the shipped cameras/nomad-camera.yaml.
  cv::Matx33d K = cv::Matx33d(520, 0, 319.5, 0, 520, 239.5, 0, 0, 1);
  cv::Vec<double, 5> dist = cv::Vec<double, 5>(-0.08, 0.02, 0, 0, 0);  // k1 k2 p1 p2 k3
  int width = 640;
  int height = 480;
  double mount_height_m = 1.05;
  double mount_forward_m = 0.12;
  double tilt_rad = 0.0;  // positive: looking down

  // Pixel of a point in the camera frame (distortion applied), or nothing
  // when it is behind the camera.
  std::optional<cv::Point2d> project_camera(const cv::Vec3d& pc) const;
  // Normalised undistorted ray (x, y, 1) for a pixel, by iteration.
  cv::Vec3d ray(double px, double py) const;
};

// Reads camera_matrix, distortion_coefficients, image_width and image_height;
// mount keys (mount_height_m, mount_forward_m, tilt_deg) are optional.
rt::Result<CameraModel> load_camera(const std::string& path);

struct CameraPose {
  cv::Vec3d position;  // world
  cv::Matx33d R_wc;    // columns: camera x, y, z axes in world coordinates
};

// Camera pose for the robot at (x, y) with the turret at `turret_rad`.
CameraPose camera_pose(const CameraModel& cam, double x, double y, double turret_rad);

}  // namespace sim
