// RectangleTracker: see pipeline/rectangle_tracker.hpp.
#include "pipeline/rectangle_tracker.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <array>
#include <cmath>

#include "pipeline/marker_search.hpp"
#include "pipeline/scene.hpp"

namespace pipeline {

RectangleTracker::RectangleTracker(RectangleFinder& finder, RectangleTrackerConfig config)
    : finder_(finder), config_(config) {}

void RectangleTracker::init(const cv::Mat& grey, const FoundRectangle& r) { init(grey, cv::Mat(), r); }

void RectangleTracker::init(const cv::Mat& grey, const cv::Mat& bgr, const FoundRectangle& r) {
  describe_rectangle(grey, r, marker_.id, marker_);
  last_ = r;
  lost_frames_ = 0;
  colour_edges_ = r.colour_edges && !bgr.empty();
}

RectangleTrackResult RectangleTracker::track(const cv::Mat& grey, cv::Point2f motion) {
  return track(grey, cv::Mat(), motion);
}

RectangleTrackResult RectangleTracker::track(const cv::Mat& grey, const cv::Mat& bgr, cv::Point2f motion) {
  RectangleTrackResult res;
  std::array<cv::Point2f, 4> moved;
  float x0 = 1e9f, y0 = 1e9f, x1 = -1e9f, y1 = -1e9f;
  for (std::size_t i = 0; i < 4; ++i) {
    moved[i] = last_.corners[i] + motion;
    x0 = std::min(x0, moved[i].x), x1 = std::max(x1, moved[i].x);
    y0 = std::min(y0, moved[i].y), y1 = std::max(y1, moved[i].y);
  }
  // cv::boundingRect of the moved corners, without its vector.
  const cv::Rect box(cvFloor(x0), cvFloor(y0), cvFloor(x1) - cvFloor(x0) + 1, cvFloor(y1) - cvFloor(y0) + 1);
  double margin = config_.margin_px;
  for (int i = 0; i < lost_frames_; ++i) margin = margin * config_.refind_growth + box.width;
  res.window = cv::Rect(box.x - static_cast<int>(margin), box.y - static_cast<int>(margin),
                        box.width + 2 * static_cast<int>(margin), box.height + 2 * static_cast<int>(margin)) &
               cv::Rect(0, 0, grey.cols, grey.rows);
  const bool refinding = lost_frames_ > 0;
  double best = 1e9;
  for (const FoundRectangle& f : finder_.find(grey, colour_edges_ ? bgr : cv::Mat(), res.window)) {
    describe_rectangle(grey, f, 0, candidate_);
    if (descriptor_similarity(marker_, candidate_) < config_.min_look_similarity) continue;
    double motion_px = 0;
    for (int i = 0; i < 4; ++i) motion_px = std::max(motion_px, cv::norm(f.corners[static_cast<std::size_t>(i)] - moved[static_cast<std::size_t>(i)]));
    // While tracking, the nearest look-alike within the motion bound; when
    // re-finding, the nearest look-alike anywhere in the window.
    if (!refinding && motion_px > config_.max_corner_motion_px) continue;
    if (motion_px < best) {
      best = motion_px;
      res.rect = f;
      res.ok = true;
    }
  }
  if (!res.ok) {
    ++lost_frames_;
    res.failure = refinding ? "not re-found yet" : "no matching rectangle near its last position";
    return res;
  }
  res.refound = refinding;
  lost_frames_ = 0;
  last_ = res.rect;
  // The look follows the view: aspect and interior drift with perspective
  // as the robot moves, so re-finding compares with the last view.
  describe_rectangle(grey, res.rect, marker_.id, marker_);
  return res;
}

}  // namespace pipeline
