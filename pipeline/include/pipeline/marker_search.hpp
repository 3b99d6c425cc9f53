// Finding new markers: in the whole image (when nothing is known), or in a
// window seeded by a prediction (position plus uncertainty) from the
// planar-motion predictor. Each find comes back as a Marker with its
// invariant descriptor filled in and a fresh id.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <span>
#include <vector>

#include "pipeline/colour_tracker.hpp"
#include "pipeline/marker.hpp"
#include "pipeline/rectangle_finder.hpp"

namespace pipeline {

struct MarkerSearchConfig {
  int max_rectangles = 8;
  // Rectangles on colour edges too when a colour image is given (signs as
  // bright as their wall in grey); each found marker says which it needs.
  // Off until the Teacher tracks such markers on colour edges as well.
  bool colour_rectangles = false;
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
  // window means the whole image. The markers own their descriptors.
  std::vector<Marker> search(const cv::Mat& grey, const cv::Mat& bgr, cv::Rect window = cv::Rect());
  // Window of +-3 sigma plus the expected marker size around a prediction.
  std::vector<Marker> search_around(const cv::Mat& grey, const cv::Mat& bgr, cv::Point2f predicted, float sigma_px,
                                    float size_px);
  // The same search without allocating once warm (the first calls size
  // every buffer to the image): the markers and their descriptors live in
  // this object and are overwritten by the next call.
  std::span<const Marker> find(const cv::Mat& grey, const cv::Mat& bgr, cv::Rect window = cv::Rect());
  // Patch selection only: centres of strong texture (the smaller eigenvalue
  // of the structure tensor over 7 x 7 Sobel gradients, at least 2% of the
  // window's strongest, local maxima), strongest first, patch_spacing_px
  // apart, clear of the border by half a patch; at most max_patches.
  // Without allocating once warm; valid until the next call.
  std::span<const cv::Point2f> patch_centres(const cv::Mat& grey, cv::Rect window = cv::Rect());
  const MarkerSearchConfig& config() const { return config_; }

 private:
  struct Corner {
    float score;
    int x, y;
  };
  struct Blob {
    int area;
    cv::Rect box;
  };
  Marker& next_slot();
  void find_colour(const cv::Mat& bgr, cv::Rect window);

  MarkerSearchConfig config_;
  RectangleFinder finder_;
  uint32_t next_id_ = 1;
  std::vector<Marker> found_;  // a pool: found_[0..n_) are this call's
  // Each kind's descriptor buffers, shared into whichever slot holds it.
  std::vector<cv::Mat> patch_pool_, hist_pool_;
  std::size_t n_ = 0;
  // patch_centres: a row's gradient products, the ring of horizontal box
  // sums, their running column sums, a row's eigenvalue terms, the scores,
  // candidates.
  std::vector<int32_t> products_, ring_, columns_;
  std::vector<float> radicand_, root_, score_;
  std::vector<uint8_t> peaks_;  // a row's local maxima
  std::vector<Corner> corners_;
  std::vector<cv::Point2f> centres_;
  // colour: HSV and mask of the image, blob labels and a flood-fill stack.
  cv::Mat hsv_, mask_;
  std::vector<int> label_, stack_;
  std::vector<Blob> blobs_;
};

Marker describe_rectangle(const cv::Mat& grey, const FoundRectangle& r, uint32_t id);
// The same into `out`, without allocating.
void describe_rectangle(const cv::Mat& grey, const FoundRectangle& r, uint32_t id, Marker& out);
Marker describe_patch(const cv::Mat& grey, cv::Point2f centre, int size, uint32_t id);
Marker describe_colour_patch(const cv::Mat& bgr, cv::Rect box, const ColourTrackerConfig& c, uint32_t id);

}  // namespace pipeline
