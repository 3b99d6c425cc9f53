// Finding new markers: in the whole image (when nothing is known), or in a
// window seeded by a prediction (position plus uncertainty) from the
// planar-motion predictor. Each find comes back as a Marker with its
// invariant descriptor filled in and a fresh id.
#pragma once

#include <opencv2/core.hpp>

#include <vector>

#include "pipeline/colour_tracker.hpp"
#include "pipeline/marker.hpp"
#include "pipeline/rectangle_finder.hpp"

namespace pipeline {

struct MarkerSearchConfig {
  int max_rectangles = 8;
  int max_patches = 12;
  int patch = 21;
  double patch_spacing_px = 40.0;
  int max_colour_patches = 6;
  int min_colour_area_px = 120;
  int colour_min_saturation = 110;  // strongly coloured signs, not tinted walls
  double min_colour_fill = 0.6;     // blob area over its bounding box
  RectangleFinderConfig rectangles;
  ColourTrackerConfig colour;
};

class MarkerSearch {
 public:
  explicit MarkerSearch(MarkerSearchConfig config = {});
  void set_calibration(const cv::Matx33d& K, const cv::Vec<double, 5>& dist, cv::Size size) {
    finder_.set_calibration(K, dist, size);
  }
  // grey: CV_8UC1; bgr: CV_8UC3 or empty (no colour patches). An empty
  // window means the whole image.
  std::vector<Marker> search(const cv::Mat& grey, const cv::Mat& bgr, cv::Rect window = cv::Rect());
  // Window of +-3 sigma plus the expected marker size around a prediction.
  std::vector<Marker> search_around(const cv::Mat& grey, const cv::Mat& bgr, cv::Point2f predicted, float sigma_px,
                                    float size_px);
  const MarkerSearchConfig& config() const { return config_; }

 private:
  MarkerSearchConfig config_;
  RectangleFinder finder_;
  uint32_t next_id_ = 1;
};

Marker describe_rectangle(const cv::Mat& grey, const FoundRectangle& r, uint32_t id);
Marker describe_patch(const cv::Mat& grey, cv::Point2f centre, int size, uint32_t id);
Marker describe_colour_patch(const cv::Mat& bgr, cv::Rect box, const ColourTrackerConfig& c, uint32_t id);

}  // namespace pipeline
