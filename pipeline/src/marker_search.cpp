// MarkerSearch and the describe_* functions: see pipeline/marker_search.hpp.
#include "pipeline/marker_search.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>

#include "pipeline/ssd_tracker.hpp"

namespace pipeline {

void describe_rectangle(const cv::Mat& grey, const FoundRectangle& r, uint32_t id, Marker& m) {
  m.id = id;
  m.kind = MarkerKind::Rectangle;
  m.descriptor.patch.release();
  m.descriptor.hs_histogram.release();
  m.descriptor.area_px = 0.0f;
  m.state = MarkerState{};
  m.state.corners = r.corners;
  m.state.position = r.centre();
  double twice_area = 0.0;  // shoelace
  for (std::size_t i = 0; i < 4; ++i) {
    const cv::Point2f& a = r.corners[i];
    const cv::Point2f& b = r.corners[(i + 1) % 4];
    twice_area += static_cast<double>(a.x) * b.y - static_cast<double>(b.x) * a.y;
  }
  m.state.size = static_cast<float>(std::sqrt(std::abs(twice_area) / 2.0));
  m.state.confidence = r.confidence;
  m.state.tracked = true;
  m.descriptor.aspect = r.aspect();
  m.descriptor.edge_contrast = r.contrast;
  m.descriptor.colour_edges = r.colour_edges;
  m.descriptor.interior_mean = m.descriptor.interior_stddev = 0.0f;
  // Interior statistics over the quad shrunk by 20% toward its centre, clear
  // of the edges: the pixels whose centres it holds, row by row between the
  // two sides each row crosses (the quad is convex), without a mask.
  std::array<cv::Point2f, 4> inner;
  for (std::size_t i = 0; i < 4; ++i) inner[i] = r.centre() + (r.corners[i] - r.centre()) * 0.8f;
  float top = inner[0].y, bottom = inner[0].y;
  for (const auto& p : inner) top = std::min(top, p.y), bottom = std::max(bottom, p.y);
  const int y0 = std::max(0, static_cast<int>(std::ceil(top))), y1 = std::min(grey.rows - 1, static_cast<int>(std::floor(bottom)));
  double sum = 0, sum2 = 0;
  long n = 0;
  for (int y = y0; y <= y1; ++y) {
    const auto fy = static_cast<float>(y);
    float xl = 1e9f, xr = -1e9f;
    for (std::size_t i = 0; i < 4; ++i) {
      const cv::Point2f a = inner[i], b = inner[(i + 1) % 4];
      if (a.y == b.y || fy < std::min(a.y, b.y) || fy > std::max(a.y, b.y)) continue;  // level sides: their ends count
      const float x = a.x + (fy - a.y) * (b.x - a.x) / (b.y - a.y);
      xl = std::min(xl, x), xr = std::max(xr, x);
    }
    const int x0 = std::max(0, static_cast<int>(std::ceil(xl))), x1 = std::min(grey.cols - 1, static_cast<int>(std::floor(xr)));
    const uchar* row = grey.ptr<uchar>(y);
    for (int x = x0; x <= x1; ++x) {
      sum += row[x];
      sum2 += static_cast<double>(row[x]) * row[x];
    }
    n += std::max(0, x1 - x0 + 1);
  }
  if (n == 0) return;
  const double mean = sum / static_cast<double>(n);
  m.descriptor.interior_mean = static_cast<float>(mean);
  m.descriptor.interior_stddev = static_cast<float>(std::sqrt(std::max(0.0, sum2 / static_cast<double>(n) - mean * mean)));
}

Marker describe_rectangle(const cv::Mat& grey, const FoundRectangle& r, uint32_t id) {
  Marker m;
  describe_rectangle(grey, r, id, m);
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

namespace {

// patch_centres' row passes, apart so that the compiler knows the rows do
// not overlap and vectorises them.
void gradient_products(const uchar* __restrict up, const uchar* __restrict mid, const uchar* __restrict down, int w,
                       int32_t* __restrict pxx, int32_t* __restrict pyy, int32_t* __restrict pxy) {
  for (int x = 0; x < w; ++x) {
    const int32_t dx = (up[x + 1] - up[x - 1]) + 2 * (mid[x + 1] - mid[x - 1]) + (down[x + 1] - down[x - 1]);
    const int32_t dy = (down[x - 1] - up[x - 1]) + 2 * (down[x] - up[x]) + (down[x + 1] - up[x + 1]);
    pxx[x] = dx * dx;
    pyy[x] = dy * dy;
    pxy[x] = dx * dy;
  }
}

void box7_row(const int32_t* __restrict p, int n, int32_t* __restrict out) {
  for (int x = 0; x < n; ++x) out[x] = p[x] + p[x + 1] + p[x + 2] + p[x + 3] + p[x + 4] + p[x + 5] + p[x + 6];
}

void add_row(int32_t* __restrict acc, const int32_t* __restrict v, int n) {
  for (int x = 0; x < n; ++x) acc[x] += v[x];
}

void subtract_row(int32_t* __restrict acc, const int32_t* __restrict v, int n) {
  for (int x = 0; x < n; ++x) acc[x] -= v[x];
}

void radicand_row(const int32_t* __restrict sxx, const int32_t* __restrict syy, const int32_t* __restrict sxy, int n,
                  float* __restrict out) {
  for (int x = 0; x < n; ++x) {
    const auto a = static_cast<float>(sxx[x]), b = static_cast<float>(syy[x]), c = static_cast<float>(sxy[x]);
    out[x] = 0.25f * (a - b) * (a - b) + c * c;
  }
}

// Local maxima at or above threshold: no 8-neighbour stronger.
void peaks_row(const float* __restrict above, const float* __restrict row, const float* __restrict below, int n,
               float threshold, uint8_t* __restrict peak) {
  for (int x = 0; x < n; ++x) {
    const float up = std::max(std::max(above[x - 1], above[x]), above[x + 1]);
    const float down = std::max(std::max(below[x - 1], below[x]), below[x + 1]);
    const float side = std::max(row[x - 1], row[x + 1]);
    const float e = row[x];
    peak[x] = static_cast<uint8_t>((e >= threshold) & (e >= std::max(std::max(up, down), side)));
  }
}

// The scores of a row; returns their largest (or 0).
float eigen_row(const int32_t* __restrict sxx, const int32_t* __restrict syy, const float* __restrict root, int n,
                float* __restrict score) {
  for (int x = 0; x < n; ++x) score[x] = 0.5f * (static_cast<float>(sxx[x]) + static_cast<float>(syy[x])) - root[x];
  float best = 0.0f;
  for (int x = 0; x < n; ++x) best = score[x] > best ? score[x] : best;
  return best;
}

}  // namespace

MarkerSearch::MarkerSearch(MarkerSearchConfig config) : config_(config), finder_(config.rectangles) {
  found_.resize(static_cast<std::size_t>(std::max(0, config_.max_rectangles) + std::max(0, config_.max_patches) +
                                         std::max(0, config_.max_colour_patches)));
  centres_.reserve(static_cast<std::size_t>(std::max(0, config_.max_patches)));
  for (int i = 0; i < config_.max_patches; ++i) patch_pool_.emplace_back(config_.patch, config_.patch, CV_32F);
  for (int i = 0; i < config_.max_colour_patches; ++i)
    hist_pool_.emplace_back(config_.colour.hue_bins, config_.colour.saturation_bins, CV_32F);
  blobs_.reserve(256);
}

Marker& MarkerSearch::next_slot() {
  Marker& m = found_[n_++];
  m.id = next_id_++;
  return m;
}

std::span<const cv::Point2f> MarkerSearch::patch_centres(const cv::Mat& grey, cv::Rect roi) {
  CV_Assert(grey.type() == CV_8UC1);
  centres_.clear();
  if (roi.area() == 0) roi = cv::Rect(0, 0, grey.cols, grey.rows);
  const int margin = config_.patch / 2 + 3;
  roi &= cv::Rect(margin, margin, grey.cols - 2 * margin, grey.rows - 2 * margin);
  if (roi.width <= 0 || roi.height <= 0 || config_.max_patches <= 0) return {};
  // Sobel 3x3 gradient products on the window and 3 px around it (the 7 x 7
  // block), then box sums: the structure tensor per pixel. The margin keeps
  // every neighbour inside the image. In integers (a 7 x 7 sum of products
  // of 11-bit gradients fits 32 bits): exact, and the row and column passes
  // vectorise; each row's horizontal sums go to a ring of seven rows whose
  // running column sums are the box sums of the row three above.
  constexpr int kHalf = 3, kBox = 2 * kHalf + 1;
  const int w = roi.width + 2 * kHalf, h = roi.height + 2 * kHalf, ow = roi.width;
  // Sized for the whole image, and checked on its width as well as its area:
  // the row buffers need the width, and a wider image can have a smaller area.
  const auto full_w = static_cast<std::size_t>(grey.cols + 2 * kHalf);
  const auto full_n = full_w * static_cast<std::size_t>(grey.rows + 2 * kHalf);
  if (score_.size() < full_n || products_.size() < 3 * full_w) {
    score_.resize(std::max(score_.size(), full_n));
    products_.resize(3 * full_w);
    ring_.resize(3 * kBox * full_w);
    columns_.resize(3 * full_w);
    radicand_.resize(full_w);
    peaks_.resize(full_w);
    root_.resize(full_w);
    corners_.reserve(score_.size());
  }
  int32_t* pxx = products_.data();
  int32_t* pyy = pxx + w;
  int32_t* pxy = pyy + w;
  int32_t* cxx = columns_.data();
  int32_t* cyy = cxx + ow;
  int32_t* cxy = cyy + ow;
  std::fill(cxx, cxx + 3 * ow, 0);
  float best = 0.0f;
  for (int y = 0; y < h; ++y) {
    const int gy0 = roi.y - kHalf + y;
    const int x0 = roi.x - kHalf;
    gradient_products(grey.ptr<uchar>(gy0 - 1) + x0, grey.ptr<uchar>(gy0) + x0, grey.ptr<uchar>(gy0 + 1) + x0, w, pxx,
                      pyy, pxy);
    int32_t* hxx = &ring_[static_cast<std::size_t>(3 * (y % kBox) * ow)];
    int32_t* hyy = hxx + ow;
    int32_t* hxy = hyy + ow;
    if (y >= kBox) {  // the row leaving the box
      subtract_row(cxx, hxx, ow), subtract_row(cyy, hyy, ow), subtract_row(cxy, hxy, ow);
    }
    box7_row(pxx, ow, hxx), box7_row(pyy, ow, hyy), box7_row(pxy, ow, hxy);
    add_row(cxx, hxx, ow), add_row(cyy, hyy, ow), add_row(cxy, hxy, ow);
    if (y < kBox - 1) continue;
    // The smaller eigenvalue, (a + b) / 2 - sqrt((a - b)^2 / 4 + c^2), the
    // root by cv::sqrt, which vectorises (std::sqrt keeps errno).
    radicand_row(cxx, cyy, cxy, ow, radicand_.data());
    const cv::Mat from(1, ow, CV_32F, radicand_.data());
    cv::Mat to(1, ow, CV_32F, root_.data());
    cv::sqrt(from, to);
    float* score = &score_[static_cast<std::size_t>((y - kHalf) * w + kHalf)];
    best = std::max(best, eigen_row(cxx, cyy, root_.data(), ow, score));
  }
  if (!(best > 0.0f)) return {};
  const float threshold = 0.02f * best;
  corners_.clear();
  uint8_t* peak = peaks_.data();
  for (int y = kHalf + 1; y < h - kHalf - 1; ++y) {
    const float* row = &score_[static_cast<std::size_t>(y * w + kHalf + 1)];
    const int n_x = w - 2 * kHalf - 2;
    peaks_row(row - w, row, row + w, n_x, threshold, peak);
    for (int i = 0; i < n_x; ++i)
      if (peak[i] != 0) corners_.push_back({row[i], roi.x + 1 + i, roi.y - kHalf + y});
  }
  // Strongest first (ties by row, then column): a heap, popped only as far
  // as the spacing rule takes candidates (a few, of thousands of peaks).
  const auto weaker = [](const Corner& a, const Corner& b) {
    return a.score != b.score ? a.score < b.score : (a.y != b.y ? a.y > b.y : a.x > b.x);
  };
  std::make_heap(corners_.begin(), corners_.end(), weaker);
  const auto spacing2 = static_cast<float>(config_.patch_spacing_px * config_.patch_spacing_px);
  for (auto heap_end = corners_.end(); heap_end != corners_.begin(); --heap_end) {
    std::pop_heap(corners_.begin(), heap_end, weaker);
    const Corner& c = *(heap_end - 1);
    const cv::Point2f p(static_cast<float>(c.x), static_cast<float>(c.y));
    bool clear = true;
    for (const auto& q : centres_) {
      const cv::Point2f d = p - q;
      if (d.dot(d) < spacing2) {
        clear = false;
        break;
      }
    }
    if (!clear) continue;
    centres_.push_back(p);
    if (static_cast<int>(centres_.size()) == config_.max_patches) break;
  }
  return {centres_.data(), centres_.size()};
}

void MarkerSearch::find_colour(const cv::Mat& bgr, cv::Rect window) {
  CV_Assert(bgr.type() == CV_8UC3);
  if (hsv_.size() != bgr.size()) {
    hsv_.create(bgr.size(), CV_8UC3);
    mask_.create(bgr.size(), CV_8UC1);
    label_.assign(static_cast<std::size_t>(bgr.total()), 0);
    stack_.resize(static_cast<std::size_t>(bgr.total()));
  }
  cv::Mat hsv = hsv_(window), mask = mask_(window);
  cv::cvtColor(bgr(window), hsv, cv::COLOR_BGR2HSV);
  // Strongly coloured pixels (cv::inRange would allocate its bounds per call).
  for (int y = 0; y < window.height; ++y) {
    const uchar* px = hsv.ptr<uchar>(y);
    uchar* out = mask.ptr<uchar>(y);
    for (int x = 0; x < window.width; ++x, px += 3)
      out[x] = px[1] >= config_.colour_min_saturation && px[2] >= config_.colour.min_value ? 255 : 0;
  }
  // Blobs: 8-connected components of the mask by flood fill.
  const int W = window.width, H = window.height;
  std::fill(label_.begin(), label_.begin() + static_cast<std::ptrdiff_t>(W * H), 0);
  blobs_.clear();
  int next_label = 0;
  for (int y0 = 0; y0 < H; ++y0)
    for (int x0 = 0; x0 < W; ++x0) {
      if (mask.at<uchar>(y0, x0) == 0 || label_[static_cast<std::size_t>(y0 * W + x0)] != 0) continue;
      ++next_label;
      std::size_t top = 0;
      stack_[top++] = y0 * W + x0;
      label_[static_cast<std::size_t>(y0 * W + x0)] = next_label;
      int area = 0, bx0 = x0, bx1 = x0, by0 = y0, by1 = y0;
      while (top > 0) {
        const int i = stack_[--top], x = i % W, y = i / W;
        ++area;
        bx0 = std::min(bx0, x), bx1 = std::max(bx1, x), by0 = std::min(by0, y), by1 = std::max(by1, y);
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx) {
            const int nx = x + dx, ny = y + dy;
            if (nx < 0 || ny < 0 || nx >= W || ny >= H) continue;
            const auto j = static_cast<std::size_t>(ny * W + nx);
            if (label_[j] != 0 || mask.at<uchar>(ny, nx) == 0) continue;
            label_[j] = next_label;
            stack_[top++] = static_cast<int>(j);
          }
      }
      const cv::Rect box(bx0 + window.x, by0 + window.y, bx1 - bx0 + 1, by1 - by0 + 1);
      if (area < config_.min_colour_area_px || area < config_.min_colour_fill * box.area()) continue;
      if (blobs_.size() < blobs_.capacity()) {
        blobs_.push_back({area, box});
      } else {  // keep the largest
        auto smallest = std::min_element(blobs_.begin(), blobs_.end(), [](const Blob& a, const Blob& b) { return a.area < b.area; });
        if (smallest->area < area) *smallest = {area, box};
      }
    }
  std::sort(blobs_.begin(), blobs_.end(), [](const Blob& a, const Blob& b) { return a.area > b.area; });
  const ColourTrackerConfig& c = config_.colour;
  for (std::size_t i = 0; i < blobs_.size() && static_cast<int>(i) < config_.max_colour_patches; ++i) {
    const cv::Rect box = blobs_[i].box;
    Marker& m = next_slot();
    m.kind = MarkerKind::ColourPatch;
    m.descriptor.patch.release();
    m.descriptor.aspect = m.descriptor.interior_mean = m.descriptor.interior_stddev = m.descriptor.edge_contrast = 0.0f;
    // The hue-saturation histogram of the box's coloured pixels, binned as
    // cv::calcHist bins uniform ranges (hs_histogram), from the HSV above.
    cv::Mat& hist = m.descriptor.hs_histogram;
    hist = hist_pool_[i];
    std::fill(hist.ptr<float>(), hist.ptr<float>() + hist.total(), 0.0f);
    double total = 0;
    for (int y = box.y; y < box.y + box.height; ++y) {
      const uchar* px = hsv_.ptr<uchar>(y) + 3 * box.x;
      for (int x = 0; x < box.width; ++x, px += 3) {
        if (px[1] < c.min_saturation || px[2] < c.min_value) continue;
        const int hb = std::min(c.hue_bins - 1, px[0] * c.hue_bins / 180);
        const int sb = std::min(c.saturation_bins - 1, px[1] * c.saturation_bins / 256);
        hist.at<float>(hb, sb) += 1.0f;
        total += 1;
      }
    }
    if (total > 0)
      for (float* v = hist.ptr<float>(); v != hist.ptr<float>() + hist.total(); ++v) *v = static_cast<float>(*v / total);
    m.descriptor.area_px = static_cast<float>(box.area());
    m.state = MarkerState{};
    m.state.position = cv::Point2f(box.x + box.width / 2.0f, box.y + box.height / 2.0f);
    m.state.size = std::sqrt(static_cast<float>(box.area()));
    const auto x0 = static_cast<float>(box.x), y0 = static_cast<float>(box.y);
    const auto x1 = static_cast<float>(box.x + box.width), y1 = static_cast<float>(box.y + box.height);
    m.state.corners = {{{x0, y0}, {x1, y0}, {x1, y1}, {x0, y1}}};
    m.state.confidence = 1.0f;
    m.state.tracked = true;
  }
}

std::span<const Marker> MarkerSearch::find(const cv::Mat& grey, const cv::Mat& bgr, cv::Rect window) {
  n_ = 0;
  if (window.area() == 0) window = cv::Rect(0, 0, grey.cols, grey.rows);
  window &= cv::Rect(0, 0, grey.cols, grey.rows);
  if (window.area() == 0) return {};
  if (config_.max_rectangles > 0) {
    const auto& rects = finder_.find(grey, config_.colour_rectangles ? bgr : cv::Mat(), window);
    for (std::size_t i = 0; i < rects.size() && static_cast<int>(i) < config_.max_rectangles; ++i) {
      Marker& m = next_slot();
      describe_rectangle(grey, rects[i], m.id, m);
    }
  }
  const int side = config_.patch;
  std::size_t n_patches = 0;
  for (const cv::Point2f& p : patch_centres(grey, window)) {
    Marker& m = next_slot();
    m.kind = MarkerKind::SsdPatch;
    m.descriptor.hs_histogram.release();
    m.descriptor.area_px = m.descriptor.aspect = m.descriptor.interior_mean = m.descriptor.interior_stddev =
        m.descriptor.edge_contrast = 0.0f;
    // As normalised_patch, into one of this search's templates (a slot may
    // have held another kind of marker last time: its buffer stays in the pool).
    cv::Mat& t = m.descriptor.patch;
    t = patch_pool_[n_patches++];
    cv::getRectSubPix(grey, cv::Size(side, side), p, t, CV_32F);
    cv::Scalar mean, sd;
    cv::meanStdDev(t, mean, sd);
    t.convertTo(t, CV_32F, 1.0 / std::max(1e-3, sd[0]), -mean[0] / std::max(1e-3, sd[0]));
    m.state = MarkerState{};
    m.state.position = p;
    m.state.size = static_cast<float>(side);
    m.state.confidence = 1.0f;
    m.state.tracked = true;
  }
  if (!bgr.empty() && config_.max_colour_patches > 0) find_colour(bgr, window);
  return {found_.data(), n_};
}

std::vector<Marker> MarkerSearch::search(const cv::Mat& grey, const cv::Mat& bgr, cv::Rect window) {
  std::vector<Marker> out;
  for (const Marker& f : find(grey, bgr, window)) {
    Marker& m = out.emplace_back(f);
    m.descriptor.patch = f.descriptor.patch.clone();
    m.descriptor.hs_histogram = f.descriptor.hs_histogram.clone();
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
