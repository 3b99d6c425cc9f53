// ColourPatchTracker: see pipeline/colour_tracker.hpp.
#include "pipeline/colour_tracker.hpp"

#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include <algorithm>

namespace pipeline {
namespace {

void hs_mask(const cv::Mat& bgr, const ColourTrackerConfig& c, cv::Mat& hsv, cv::Mat& mask) {
  cv::cvtColor(bgr, hsv, cv::COLOR_BGR2HSV);
  cv::inRange(hsv, cv::Scalar(0, c.min_saturation, c.min_value), cv::Scalar(180, 256, 256), mask);
}

cv::Mat histogram_of(const cv::Mat& hsv, const cv::Mat& mask, const ColourTrackerConfig& c) {
  const int channels[] = {0, 1};
  const int sizes[] = {c.hue_bins, c.saturation_bins};
  const float hue[] = {0, 180}, sat[] = {0, 256};
  const float* ranges[] = {hue, sat};
  cv::Mat hist;
  cv::calcHist(&hsv, 1, channels, mask, hist, 2, sizes, ranges);
  return hist;
}

}  // namespace

cv::Mat hs_histogram(const cv::Mat& bgr_region, const ColourTrackerConfig& config) {
  cv::Mat hsv, mask;
  hs_mask(bgr_region, config, hsv, mask);
  cv::Mat h = histogram_of(hsv, mask, config);
  const double total = cv::sum(h)[0];
  if (total > 0) h /= total;
  return h;
}

double histogram_similarity(const cv::Mat& a, const cv::Mat& b) {
  if (a.empty() || b.empty() || a.size != b.size) return 0.0;
  return 1.0 - cv::compareHist(a, b, cv::HISTCMP_BHATTACHARYYA);
}

ColourPatchTracker::ColourPatchTracker(ColourTrackerConfig config) : config_(config) {}

bool ColourPatchTracker::init(const cv::Mat& bgr, cv::Rect region) {
  CV_Assert(bgr.type() == CV_8UC3);
  region &= cv::Rect(0, 0, bgr.cols, bgr.rows);
  if (region.area() < 16) return false;
  hs_mask(bgr(region), config_, hsv_, mask_);
  if (cv::countNonZero(mask_) < region.area() / 3) return false;
  hist_ = histogram_of(hsv_, mask_, config_);
  hist_norm_ = hist_ / std::max(1.0, cv::sum(hist_)[0]);
  cv::normalize(hist_, hist_, 0, 255, cv::NORM_MINMAX);
  window_ = region;
  area0_ = static_cast<float>(region.area());
  return true;
}

ColourTrackResult ColourPatchTracker::track(const cv::Mat& bgr, cv::Point2f predicted) {
  window_.x = cvRound(predicted.x - window_.width / 2.0);
  window_.y = cvRound(predicted.y - window_.height / 2.0);
  return track(bgr);
}

ColourTrackResult ColourPatchTracker::track(const cv::Mat& bgr) {
  ColourTrackResult r;
  if (hist_.empty()) {
    r.failure = "not initialised";
    return r;
  }
  // Work in a search region around the window only.
  const int mx = static_cast<int>(window_.width * config_.search_margin) + 4;
  const int my = static_cast<int>(window_.height * config_.search_margin) + 4;
  const cv::Rect search = cv::Rect(window_.x - mx, window_.y - my, window_.width + 2 * mx, window_.height + 2 * my) &
                          cv::Rect(0, 0, bgr.cols, bgr.rows);
  if (search.area() < 16) {
    r.failure = "patch left the image";
    return r;
  }
  hs_mask(bgr(search), config_, hsv_, mask_);
  const int channels[] = {0, 1};
  const float hue[] = {0, 180}, sat[] = {0, 256};
  const float* ranges[] = {hue, sat};
  cv::calcBackProject(&hsv_, 1, channels, hist_, back_, ranges);
  back_ &= mask_;
  cv::Rect local = (window_ - search.tl()) & cv::Rect(0, 0, search.width, search.height);
  if (local.area() <= 0) local = cv::Rect(search.width / 4, search.height / 4, search.width / 2, search.height / 2);
  const cv::RotatedRect box =
      cv::CamShift(back_, local, cv::TermCriteria(cv::TermCriteria::EPS | cv::TermCriteria::COUNT, 10, 0.5));
  r.box = cv::RotatedRect(box.center + cv::Point2f(search.tl()), box.size, box.angle);
  const cv::Rect inside = local & cv::Rect(0, 0, search.width, search.height);
  r.support = inside.area() > 0 ? static_cast<float>(cv::mean(back_(inside))[0] / 255.0) : 0.0f;
  window_ = local + search.tl();
  const float area = box.size.area();
  const float aspect = std::max(box.size.width, box.size.height) / std::max(1.0f, std::min(box.size.width, box.size.height));
  if (area < 4.0f) r.failure = "no colour left";
  else if (area > area0_ * config_.max_size_ratio * config_.max_size_ratio || area < area0_ / (config_.max_size_ratio * config_.max_size_ratio))
    r.failure = "size out of bounds";
  else if (aspect > config_.max_aspect_ratio) r.failure = "shape out of bounds";
  else if (r.support < config_.min_support) r.failure = "too little of the colour in the window";
  else r.ok = true;
  return r;
}

}  // namespace pipeline
