// Frame-to-frame tracking of a found rectangle, and re-finding it after
// loss. Each frame, the finder runs in a window around where the rectangle
// was (moved by the predicted image motion, if any); the detection whose
// corners moved least and whose look (aspect, interior grey statistics)
// matches is the rectangle. When none qualifies the rectangle is lost, and
// the window grows frame by frame, up to the whole image, matching on look
// alone until it is re-found. No allocation per frame once warm: describing
// each detection reuses this tracker's marker.
#pragma once

#include <opencv2/core.hpp>

#include "pipeline/marker.hpp"
#include "pipeline/marker_search.hpp"
#include "pipeline/rectangle_finder.hpp"

namespace pipeline {

struct RectangleTrackerConfig {
  double margin_px = 24.0;         // window beyond the rectangle's box while tracking
  double max_corner_motion_px = 20.0;  // a corner moving more than this is another rectangle
  double min_look_similarity = 0.6;    // descriptor similarity (scene.hpp) to accept
  double refind_growth = 2.0;      // window growth per lost frame
};

struct RectangleTrackResult {
  bool ok = false;
  bool refound = false;  // found again after being lost
  FoundRectangle rect;
  cv::Rect window;       // where it looked
  const char* failure = "";
};

class RectangleTracker {
 public:
  RectangleTracker(RectangleFinder& finder, RectangleTrackerConfig config = {});
  void init(const cv::Mat& grey, const FoundRectangle& r);
  // A rectangle found on colour edges (r.colour_edges) is tracked on them
  // in the colour frames given to track; any other on grey edges.
  void init(const cv::Mat& grey, const cv::Mat& bgr, const FoundRectangle& r);
  RectangleTrackResult track(const cv::Mat& grey, cv::Point2f predicted_motion = {0, 0});
  RectangleTrackResult track(const cv::Mat& grey, const cv::Mat& bgr, cv::Point2f predicted_motion = {0, 0});
  bool colour_edges() const { return colour_edges_; }
  const Marker& marker() const { return marker_; }
  bool lost() const { return lost_frames_ > 0; }

 private:
  RectangleFinder& finder_;
  RectangleTrackerConfig config_;
  Marker marker_;   // descriptor and state from the last frame it was seen in
  FoundRectangle last_;
  int lost_frames_ = 0;
  bool colour_edges_ = false;
  Marker candidate_;  // each detection's look, compared with the marker's
};

}  // namespace pipeline
