// MarkerSearch and the describe_* functions: see pipeline/marker_search.hpp.
#include "pipeline/marker_search.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>

#include "pipeline/ssd_tracker.hpp"

namespace pipeline {

Marker describe_rectangle(const cv::Mat& grey, const FoundRectangle& r, uint32_t id) {
  Marker m;
  m.id = id;
  m.kind = MarkerKind::Rectangle;
  m.state.corners = r.corners;
  m.state.position = r.centre();
  m.state.size = std::sqrt(static_cast<float>(cv::contourArea(std::vector<cv::Point2f>(r.corners.begin(), r.corners.end()))));
  m.state.confidence = r.confidence;
  m.state.tracked = true;
  m.descriptor.aspect = r.aspect();
  m.descriptor.edge_contrast = r.contrast;
  // Interior statistics over the quad shrunk by 20% toward its centre, clear
  // of the edges.
  std::vector<cv::Point> inner;
  for (const auto& c : r.corners) inner.emplace_back(r.centre() + (c - r.centre()) * 0.8f);
  const cv::Rect box = cv::boundingRect(inner) & cv::Rect(0, 0, grey.cols, grey.rows);
  if (box.area() > 0) {
    cv::Mat mask = cv::Mat::zeros(box.size(), CV_8UC1);
    for (auto& p : inner) p -= box.tl();
    cv::fillConvexPoly(mask, inner, cv::Scalar(255));
    cv::Scalar mean, sd;
    cv::meanStdDev(grey(box), mean, sd, mask);
    m.descriptor.interior_mean = static_cast<float>(mean[0]);
    m.descriptor.interior_stddev = static_cast<float>(sd[0]);
  }
  return m;
}

Marker describe_patch(const cv::Mat& grey, cv::Point2f centre, int size, uint32_t id) {
  Marker m;
  m.id = id;
  m.kind = MarkerKind::SsdPatch;
  m.descriptor.patch = normalised_patch(grey, centre, size);
  m.state.position = centre;
  m.state.size = static_cast<float>(size);
  m.state.confidence = 1.0f;
  m.state.tracked = !m.descriptor.patch.empty();
  return m;
}

Marker describe_colour_patch(const cv::Mat& bgr, cv::Rect box, const ColourTrackerConfig& c, uint32_t id) {
  Marker m;
  m.id = id;
  m.kind = MarkerKind::ColourPatch;
  box &= cv::Rect(0, 0, bgr.cols, bgr.rows);
  m.descriptor.hs_histogram = hs_histogram(bgr(box), c);
  m.descriptor.area_px = static_cast<float>(box.area());
  m.state.position = cv::Point2f(box.x + box.width / 2.0f, box.y + box.height / 2.0f);
  m.state.size = std::sqrt(static_cast<float>(box.area()));
  // The blob's box, so that a tracker can start from its real shape.
  const auto x0 = static_cast<float>(box.x), y0 = static_cast<float>(box.y);
  const auto x1 = static_cast<float>(box.x + box.width), y1 = static_cast<float>(box.y + box.height);
  m.state.corners = {{{x0, y0}, {x1, y0}, {x1, y1}, {x0, y1}}};
  m.state.confidence = 1.0f;
  m.state.tracked = true;
  return m;
}

MarkerSearch::MarkerSearch(MarkerSearchConfig config) : config_(config), finder_(config.rectangles) {}

std::vector<Marker> MarkerSearch::search(const cv::Mat& grey, const cv::Mat& bgr, cv::Rect window) {
  if (window.area() == 0) window = cv::Rect(0, 0, grey.cols, grey.rows);
  window &= cv::Rect(0, 0, grey.cols, grey.rows);
  std::vector<Marker> out;
  if (window.area() == 0) return out;
  const auto& rects = finder_.find(grey, window);
  for (std::size_t i = 0; i < rects.size() && static_cast<int>(i) < config_.max_rectangles; ++i)
    out.push_back(describe_rectangle(grey, rects[i], next_id_++));
  for (const auto& p : select_patches(grey, config_.max_patches, config_.patch, config_.patch_spacing_px, window)) {
    Marker m = describe_patch(grey, p, config_.patch, next_id_);
    if (m.state.tracked) {
      out.push_back(std::move(m));
      ++next_id_;
    }
  }
  if (!bgr.empty() && config_.max_colour_patches > 0) {
    cv::Mat hsv, mask, labels, stats, centroids;
    cv::cvtColor(bgr(window), hsv, cv::COLOR_BGR2HSV);
    cv::inRange(hsv, cv::Scalar(0, config_.colour_min_saturation, config_.colour.min_value), cv::Scalar(180, 256, 256),
                mask);
    const int n = cv::connectedComponentsWithStats(mask, labels, stats, centroids, 8, CV_32S);
    std::vector<std::pair<int, cv::Rect>> blobs;
    for (int i = 1; i < n; ++i) {
      const int area = stats.at<int>(i, cv::CC_STAT_AREA);
      const cv::Rect box(stats.at<int>(i, cv::CC_STAT_LEFT), stats.at<int>(i, cv::CC_STAT_TOP),
                         stats.at<int>(i, cv::CC_STAT_WIDTH), stats.at<int>(i, cv::CC_STAT_HEIGHT));
      if (area >= config_.min_colour_area_px && area >= config_.min_colour_fill * box.area())
        blobs.emplace_back(area, box + window.tl());
    }
    std::sort(blobs.begin(), blobs.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
    for (std::size_t i = 0; i < blobs.size() && static_cast<int>(i) < config_.max_colour_patches; ++i)
      out.push_back(describe_colour_patch(bgr, blobs[i].second, config_.colour, next_id_++));
  }
  return out;
}

std::vector<Marker> MarkerSearch::search_around(const cv::Mat& grey, const cv::Mat& bgr, cv::Point2f predicted,
                                                float sigma_px, float size_px) {
  const float half = 3.0f * sigma_px + size_px;
  const cv::Rect window(cvRound(predicted.x - half), cvRound(predicted.y - half), cvRound(2 * half), cvRound(2 * half));
  return search(grey, bgr, window);
}

}  // namespace pipeline
