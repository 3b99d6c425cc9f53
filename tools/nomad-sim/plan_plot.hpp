// A world's plan seen from above, for trajectory plots: walls, the markers
// on them, the routes with their places, and any paths drawn over it (the
// taught path, repeated paths). x to the right, y up, the whole building in
// view with a margin.
#pragma once

#include <opencv2/core.hpp>

#include <string>
#include <vector>

#include "world.hpp"

namespace sim {

struct PlanPath {
  std::vector<cv::Point2d> points;  // floor frame, metres
  cv::Scalar colour{0, 0, 255};     // BGR
  int thickness = 2;
  std::string label;  // listed in the legend when not empty
};

struct PlanOptions {
  double px_per_m = 40.0;
  double margin_m = 0.6;
  bool routes = true;   // each route's waypoints as a thin line, its places as named dots
  bool markers = true;  // rectangles and colour patches as ticks on the side they face
};

class Plan {
 public:
  explicit Plan(const World& world, PlanOptions options = {});
  // The pixel of a floor point.
  cv::Point2d pixel(cv::Point2d floor) const;
  // The plan with the paths drawn over it (BGR).
  cv::Mat draw(const std::vector<PlanPath>& paths) const;

 private:
  const World& world_;
  PlanOptions options_;
  double x0_ = 0.0, y1_ = 0.0;  // the top-left corner in floor coordinates
  cv::Size size_;
};

}  // namespace sim
