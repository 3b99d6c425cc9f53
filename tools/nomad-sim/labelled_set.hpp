// A labelled set for the marker finders: frames rendered from random poses
// inside the shipped worlds, each with the ground-truth image corners of every
// rectangle in view that fits the paper's definition (four corners visible,
// sides of at least min_side_px, two near-vertical and two near-horizontal
// sides) and whose outline the grey image actually shows. Deterministic for a
// seed.
#pragma once

#include <opencv2/core.hpp>

#include <array>
#include <string>
#include <vector>

#include "camera.hpp"

namespace sim {

struct LabelledRectangle {
  std::array<cv::Point2d, 4> corners;  // TL, TR, BR, BL
  std::string name;
};

struct LabelledFrame {
  std::string world;
  CameraPose pose;
  cv::Mat grey;
  cv::Mat colour;
  std::vector<LabelledRectangle> rectangles;
};

// The label tolerances are the definition's; a finder accepts a few degrees
// more so that measurement noise on a rectangle at the limit does not decide.
struct LabelledSetConfig {
  int frames_per_world = 20;
  int min_side_px = 20;
  double vertical_tolerance_deg = 12.0;
  double horizontal_tolerance_deg = 35.0;
  int supersample = 2;
  double min_contrast = 15.0;  // grey levels across every side
  uint64_t seed = 1996;
};

// Worlds: the world files to draw from. Frames with no labelled rectangle are
// skipped (the count per world is of frames that have at least one).
std::vector<LabelledFrame> make_labelled_set(const std::vector<std::string>& worlds, const CameraModel& camera,
                                             const LabelledSetConfig& config, std::string& error);

}  // namespace sim
