// Normalised cross-correlation of a grey template over a grey window, and
// the template resampling that goes with it, without heap allocation once
// the scratch has grown to the largest window: the tracking loop's searches
// (the teacher's re-finding, the repeater's acquisition) run them every
// frame, and cv::matchTemplate and cv::resize allocate per call.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <vector>

namespace pipeline {

// The sums best_ncc works in, and its scores; once they have grown to a
// window's size, searching windows no larger allocates nothing.
struct NccScratch {
  std::vector<int64_t> sum, squares;  // integral images of the window and of its squares
  std::vector<int32_t> products;      // one row of template products
  std::vector<float> scores;          // every position's score, row by row
  int cols = 0, rows = 0;             // the positions of the last search
  float score(int x, int y) const { return scores[static_cast<std::size_t>(y) * static_cast<std::size_t>(cols) + static_cast<std::size_t>(x)]; }
  // Room for windows up to cols x rows.
  void reserve(int cols, int rows);
};

// The largest template side whose products still sum in int32
// (181^2 * 255^2 < 2^31).
constexpr int kMaxNccTemplateSide = 181;

// cv::matchTemplate's TM_CCOEFF_NORMED maximum of CV_8UC1 `templ` over
// CV_8UC1 `window` and the first position holding it, row by row (as
// cv::minMaxLoc finds it), in exact integer sums; best is -1 when the
// template does not fit, is flat or is wider than kMaxNccTemplateSide.
// Its cost grows with the template's area (matchTemplate's DFT hardly
// does): 2.2 against 3.4 ms for a 21 px template over 141x141 positions,
// 12.7 against 1.8 ms at 63 px (one loaded core). The repeater's stored
// templates are the tracker's 21 px, grown by a key scene's scale. Every position's score is left in
// scratch.scores (a sub-pixel peak reads its neighbours there).
// matchTemplate correlates through a DFT whose plans and buffers it
// allocates per call.
void best_ncc(const cv::Mat& window, const cv::Mat& templ, NccScratch& scratch, double& best, cv::Point& at);

// `src` resampled bilinearly to `dst`'s size (pixel centres aligned, as
// cv::resize's INTER_LINEAR), both CV_8UC1: cv::resize allocates its tables
// on the heap for larger templates. Small shrinks (the teacher's 1.15 scale
// steps) need no area filter; larger ones take resample_area.
void resample(const cv::Mat& src, cv::Mat& dst);

// `src` shrunk to `dst`'s size by the mean over each output pixel's
// footprint, fractional edges weighted by their overlap (cv::resize's
// INTER_AREA), both CV_8UC1; dst no larger than src on either axis.
void resample_area(const cv::Mat& src, cv::Mat& dst);

}  // namespace pipeline
