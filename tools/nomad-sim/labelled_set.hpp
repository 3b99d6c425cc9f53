// A labelled set for the marker finders: frames rendered from random poses
// inside the shipped worlds (some looking along a wall, as down a corridor),
// each with the ground-truth image corners of every rectangle in view whose
// four corners are visible, whose sides are at least min_side_px and within
// the label tolerances, and whose outline the grey image actually shows.
// Each label says whether it fits the paper's definition (facing) and its
// weakest grey step, so a benchmark can score the finder per class, and each
// frame lists the world's other rectangles in view so that a detection of a
// real but unlabelled rectangle is not counted as false. Deterministic for a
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
  bool facing = true;     // sides within the paper's tolerances (facing_*_deg)
  double contrast = 0.0;  // grey step across its weakest side
  // Colour step across its weakest side: the largest of the three channels'
  // steps (a sign as bright as its wall in grey still steps in colour).
  double colour_contrast = 0.0;
};

struct LabelledFrame {
  std::string world;
  CameraPose pose;
  cv::Mat grey;
  cv::Mat colour;
  std::vector<LabelledRectangle> rectangles;
  // The world's other rectangles with four corners in view: too small, too
  // slanted or too faint to label, or the edge of a photograph's content.
  std::vector<LabelledRectangle> unlabelled;
};

// The default label tolerances are the definition's (a finder accepts a few
// degrees more so that measurement noise on a rectangle at the limit does
// not decide); 90 labels every slant.
struct LabelledSetConfig {
  int frames_per_world = 20;
  int min_side_px = 20;
  double vertical_tolerance_deg = 12.0;
  double horizontal_tolerance_deg = 35.0;
  int supersample = 2;
  double min_contrast = 15.0;  // grey levels across every side
  // Also label rectangles under min_contrast in grey whose every side steps
  // at least this much in one colour channel (0: the grey outline only).
  double min_colour_contrast = 0.0;
  // A flat border's inner outline is a rectangle of its own only where the
  // border is at least this wide in the image; thinner, the border and its
  // content are one marker (listed, not labelled). 0: always labelled.
  double min_inner_border_px = 0.0;
  // The paper's definition, for LabelledRectangle::facing.
  double facing_vertical_deg = 12.0;
  double facing_horizontal_deg = 35.0;
  // Fraction of frames looking along a wall (±15°), as down a corridor; the
  // others look in a uniformly random direction.
  double along_wall_fraction = 0.0;
  uint64_t seed = 1996;
};

// Worlds: the world files to draw from. Frames with no labelled rectangle are
// skipped (the count per world is of frames that have at least one).
std::vector<LabelledFrame> make_labelled_set(const std::vector<std::string>& worlds, const pipeline::CameraModel& camera,
                                             const LabelledSetConfig& config, std::string& error);

}  // namespace sim
