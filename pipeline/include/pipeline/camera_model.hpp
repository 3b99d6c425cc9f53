// The camera model shared by the pipeline and the simulator: intrinsics and
// distortion from an OpenCV calibration YAML (camera_matrix /
// distortion_coefficients, as opencv_interactive-calibration writes them),
// mounted on the turret at a height, a forward offset and a downward tilt
// (CONTRACTS.md, "Camera calibration"). Camera frame as OpenCV: x right,
// y down, z forward. "Level" coordinates are the normalised image of a camera
// at the same centre whose optical axis is horizontal: the rectification the
// planar predictor and the servo law work in (PAPER.md, "Prediction").
#pragma once

#include <opencv2/core.hpp>

#include <optional>
#include <string>

#include "rt/result.hpp"

namespace pipeline {

struct CameraModel {
  // Defaults: the shipped tools/nomad-sim/cameras/nomad-camera.yaml.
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
  // Normalised undistorted ray (x, y, 1) in the camera frame for a pixel, by
  // iteration (exact to well below a thousandth of a pixel).
  cv::Vec3d ray(double px, double py) const;

  // The camera-frame ray expressed in the level frame (tilt removed; x right,
  // y down, z horizontal forward), not normalised.
  cv::Vec3d level_ray(const cv::Vec3d& camera_ray) const;
  // Level coordinates (x/z, y/z) of the ray through `pixel`: the horizon is
  // y = 0. NaN when the ray does not point ahead of the level camera (only
  // possible for a tilt near 90 degrees).
  cv::Point2d level(cv::Point2d pixel) const;
  // The pixel (distortion applied) seeing level coordinates `level_xy`, or
  // nothing when that ray is behind the tilted camera.
  std::optional<cv::Point2d> pixel_from_level(cv::Point2d level_xy) const;
  // The focal length in pixels (mean of fx and fy): the scale from level
  // coordinates to pixels near the image centre.
  double focal_px() const { return 0.5 * (K(0, 0) + K(1, 1)); }
};

// Reads camera_matrix, distortion_coefficients, image_width and image_height;
// mount keys (mount_height_m, mount_forward_m, tilt_deg) are optional. Errors
// name the file and the key.
rt::Result<CameraModel> load_camera(const std::string& path);

}  // namespace pipeline
