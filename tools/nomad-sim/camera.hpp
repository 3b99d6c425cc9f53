// The simulated camera's pose in the world: the shared camera model
// (pipeline/camera_model.hpp) on the turret of a robot at a floor position.
// Pose conventions: world x, y on the floor, z up; camera frame as OpenCV
// (x right, y down, z forward).
#pragma once

#include <opencv2/core.hpp>

#include "pipeline/camera_model.hpp"

namespace sim {

struct CameraPose {
  cv::Vec3d position;  // world
  cv::Matx33d R_wc;    // columns: camera x, y, z axes in world coordinates
};

// Camera pose for the robot at (x, y) with the turret at `turret_rad`.
CameraPose camera_pose(const pipeline::CameraModel& cam, double x, double y, double turret_rad);

}  // namespace sim
