// Colour-patch tracking: a hue-saturation histogram of the patch, back-
// projected into a search window around the last (or predicted) position and
// followed with CamShift. Gates on size, shape and how much of the window
// still looks like the patch give the failure signal.
#pragma once

#include <opencv2/core.hpp>

#include <array>
#include <cstdint>

namespace pipeline {

struct ColourTrackerConfig {
  int hue_bins = 30;
  int saturation_bins = 32;
  int min_saturation = 60;     // pixels greyer than this carry no hue
  int min_value = 40;          // nor do dark ones
  double search_margin = 1.0;  // window grows by this many patch sizes each side
  double max_size_ratio = 2.0; // side-length change since acquisition beyond this is a failure
  double max_aspect_ratio = 3.0;
  double min_support = 0.35;   // mean back-projection inside the patch (0..1) below this is a failure
};

struct ColourTrackResult {
  bool ok = false;
  cv::RotatedRect box;
  float support = 0.0f;
  const char* failure = "";
};

// Tracking allocates nothing once the working buffers (one set per thread,
// shared by its trackers) have the frame's size: reserve(), or the first
// frame; init allocates only a new histogram() while a caller still holds
// the last one.
class ColourPatchTracker {
 public:
  explicit ColourPatchTracker(ColourTrackerConfig config = {});
  // Sizes this thread's working buffers for frames of `frame` pixels now.
  void reserve(cv::Size frame);
  // bgr: CV_8UC3. False when the region has too few coloured pixels.
  bool init(const cv::Mat& bgr, cv::Rect region);
  ColourTrackResult track(const cv::Mat& bgr);
  ColourTrackResult track(const cv::Mat& bgr, cv::Point2f predicted);

  // The invariant descriptor: normalised hue-saturation histogram (sums to 1).
  const cv::Mat& histogram() const { return hist_norm_; }
  float initial_area() const { return area0_; }
  cv::Rect window() const { return window_; }

 private:
  ColourTrackerConfig config_;
  cv::Mat hist_;        // for back-projection: scaled to 0..255
  cv::Mat hist_norm_;
  // bgr(region) in HSV, into hsv_'s top-left corner.
  cv::Mat hsv_of(const cv::Mat& bgr, cv::Rect region);

  cv::Rect window_;
  float area0_ = 0.0f;
  bool initialised_ = false;
  std::array<int16_t, 256> hue_bin_{}, saturation_bin_{};  // -1: outside the range
};

// Hue-saturation histogram of the coloured pixels of a BGR region (sums to 1),
// and the similarity of two such histograms (1 - Bhattacharyya distance).
cv::Mat hs_histogram(const cv::Mat& bgr_region, const ColourTrackerConfig& config = {});
double histogram_similarity(const cv::Mat& a, const cv::Mat& b);

}  // namespace pipeline
