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

// The search region in HSV and its back-projection, used within one call
// only: one pair per thread, shared by every tracker on it, so a tracker
// first used late in a run finds them already sized.
struct Scratch {
  cv::Mat hsv, back;  // the frame's size; a region uses their top-left corner
};
thread_local Scratch t_scratch;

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

ColourPatchTracker::ColourPatchTracker(ColourTrackerConfig config) : config_(config) {
  // cv::calcHist's and cv::calcBackProject's uniform bins of 8-bit values
  // (floor(v bins / range), none at or past the range's end), as tables.
  const auto bin = [](int v, int bins, double range) {
    return static_cast<int16_t>(v < range ? std::clamp(cvFloor(v * (bins / range)), 0, bins - 1) : -1);
  };
  for (int v = 0; v < 256; ++v) {
    hue_bin_[static_cast<std::size_t>(v)] = bin(v, config_.hue_bins, 180.0);
    saturation_bin_[static_cast<std::size_t>(v)] = bin(v, config_.saturation_bins, 256.0);
  }
  hist_.create(config_.hue_bins, config_.saturation_bins, CV_32F);
  hist_norm_.create(config_.hue_bins, config_.saturation_bins, CV_32F);
}

void ColourPatchTracker::reserve(cv::Size frame) {
  Scratch& s = t_scratch;
  if (s.hsv.rows >= frame.height && s.hsv.cols >= frame.width) return;
  s.hsv.create(frame, CV_8UC3);
  s.back.create(frame, CV_8UC1);
}

cv::Mat ColourPatchTracker::hsv_of(const cv::Mat& bgr, cv::Rect region) {
  reserve(bgr.size());
  cv::Mat hsv = t_scratch.hsv(cv::Rect(0, 0, region.width, region.height));
  cv::cvtColor(bgr(region), hsv, cv::COLOR_BGR2HSV);
  return hsv;
}

bool ColourPatchTracker::init(const cv::Mat& bgr, cv::Rect region) {
  CV_Assert(bgr.type() == CV_8UC3);
  region &= cv::Rect(0, 0, bgr.cols, bgr.rows);
  if (region.area() < 16) return false;
  const cv::Mat hsv = hsv_of(bgr, region);
  // The hue-saturation histogram of the coloured pixels (hs_mask's), counted
  // into hist_ in place.
  std::fill(hist_.ptr<float>(), hist_.ptr<float>() + hist_.total(), 0.0f);
  int coloured = 0;
  for (int y = 0; y < hsv.rows; ++y) {
    const uchar* p = hsv.ptr<uchar>(y);
    for (int x = 0; x < hsv.cols; ++x, p += 3) {
      if (p[1] < config_.min_saturation || p[2] < config_.min_value) continue;
      ++coloured;
      const int h = hue_bin_[p[0]];
      if (h >= 0) ++hist_.at<float>(h, saturation_bin_[p[1]]);
    }
  }
  if (coloured < region.area() / 3) {
    initialised_ = false;  // the histogram is no longer the last patch's
    return false;
  }
  // hist_norm_ is this tracker's own unless a caller kept it.
  if (hist_norm_.u && hist_norm_.u->refcount > 1) hist_norm_ = cv::Mat(hist_.size(), CV_32F);
  hist_.convertTo(hist_norm_, CV_32F, 1.0 / std::max(1.0, cv::sum(hist_)[0]));
  cv::normalize(hist_, hist_, 0, 255, cv::NORM_MINMAX);
  window_ = region;
  area0_ = static_cast<float>(region.area());
  initialised_ = true;
  return true;
}

ColourTrackResult ColourPatchTracker::track(const cv::Mat& bgr, cv::Point2f predicted) {
  window_.x = cvRound(predicted.x - window_.width / 2.0);
  window_.y = cvRound(predicted.y - window_.height / 2.0);
  return track(bgr);
}

ColourTrackResult ColourPatchTracker::track(const cv::Mat& bgr) {
  ColourTrackResult r;
  if (!initialised_) {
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
  // The back-projection of the histogram over the coloured pixels of the
  // search region (cv::calcBackProject's, masked as hs_mask masks), into
  // buffers of the frame's size reused frame to frame.
  const cv::Mat hsv = hsv_of(bgr, search);
  cv::Mat back = t_scratch.back(cv::Rect(0, 0, search.width, search.height));
  for (int y = 0; y < hsv.rows; ++y) {
    const uchar* p = hsv.ptr<uchar>(y);
    uchar* b = back.ptr<uchar>(y);
    for (int x = 0; x < hsv.cols; ++x, p += 3) {
      const int h = hue_bin_[p[0]];
      b[x] = p[1] < config_.min_saturation || p[2] < config_.min_value || h < 0
                 ? 0
                 : cv::saturate_cast<uchar>(hist_.at<float>(h, saturation_bin_[p[1]]));
    }
  }
  cv::Rect local = (window_ - search.tl()) & cv::Rect(0, 0, search.width, search.height);
  if (local.area() <= 0) local = cv::Rect(search.width / 4, search.height / 4, search.width / 2, search.height / 2);
  const cv::RotatedRect box =
      cv::CamShift(back, local, cv::TermCriteria(cv::TermCriteria::EPS | cv::TermCriteria::COUNT, 10, 0.5));
  r.box = cv::RotatedRect(box.center + cv::Point2f(search.tl()), box.size, box.angle);
  const cv::Rect inside = local & cv::Rect(0, 0, search.width, search.height);
  r.support = inside.area() > 0 ? static_cast<float>(cv::mean(back(inside))[0] / 255.0) : 0.0f;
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
