// Normalised cross-correlation and template resampling without heap
// allocation once warm (see pipeline/ncc.hpp).
#include "pipeline/ncc.hpp"

#include <algorithm>
#include <cfloat>
#include <cmath>

namespace pipeline {

void NccScratch::reserve(int window_cols, int window_rows) {
  const auto c = static_cast<std::size_t>(window_cols), r = static_cast<std::size_t>(window_rows);
  sum.reserve((c + 1) * (r + 1));
  squares.reserve((c + 1) * (r + 1));
  products.reserve(c);
  scores.reserve(c * r);
}

// The window's box sums come from integral images and the products from
// row-wise multiply-adds over the template, all in `scratch`.
void best_ncc(const cv::Mat& window, const cv::Mat& templ, NccScratch& scratch, double& best, cv::Point& at) {
  best = -1.0;
  at = {0, 0};
  const int w = window.cols, h = window.rows, s = templ.cols;
  const int nx = w - s + 1, ny = h - s + 1;
  if (nx <= 0 || ny <= 0 || templ.rows != s || s > kMaxNccTemplateSide) return;
  const std::size_t stride = static_cast<std::size_t>(w) + 1;
  auto& sum = scratch.sum;
  auto& sq = scratch.squares;
  auto& acc = scratch.products;
  sum.resize(stride * static_cast<std::size_t>(h + 1));
  sq.resize(sum.size());
  acc.resize(static_cast<std::size_t>(nx));
  scratch.scores.resize(static_cast<std::size_t>(nx) * static_cast<std::size_t>(ny));
  scratch.cols = nx;
  scratch.rows = ny;
  std::fill(sum.begin(), sum.begin() + static_cast<std::ptrdiff_t>(stride), 0);
  std::fill(sq.begin(), sq.begin() + static_cast<std::ptrdiff_t>(stride), 0);
  for (int y = 0; y < h; ++y) {
    const uchar* row = window.ptr<uchar>(y);
    int64_t rs = 0, rq = 0;
    const std::size_t up = static_cast<std::size_t>(y) * stride, at_row = up + stride;
    sum[at_row] = sq[at_row] = 0;
    for (int x = 0; x < w; ++x) {
      rs += row[x];
      rq += static_cast<int64_t>(row[x]) * row[x];
      sum[at_row + static_cast<std::size_t>(x) + 1] = sum[up + static_cast<std::size_t>(x) + 1] + rs;
      sq[at_row + static_cast<std::size_t>(x) + 1] = sq[up + static_cast<std::size_t>(x) + 1] + rq;
    }
  }
  int64_t st = 0, stt = 0;
  for (int i = 0; i < s; ++i) {
    const uchar* t = templ.ptr<uchar>(i);
    for (int j = 0; j < s; ++j) st += t[j], stt += static_cast<int64_t>(t[j]) * t[j];
  }
  const double n = static_cast<double>(s) * s;
  const double templ_var = static_cast<double>(stt) - static_cast<double>(st) * static_cast<double>(st) / n;
  if (!(templ_var > 0.0)) return;  // a flat template correlates with nothing
  for (int y = 0; y < ny; ++y) {
    std::fill(acc.begin(), acc.end(), 0);
    for (int i = 0; i < s; ++i) {
      const uchar* img = window.ptr<uchar>(y + i);
      const uchar* t = templ.ptr<uchar>(i);
      for (int j = 0; j < s; ++j) {
        const int32_t tv = t[j];
        const uchar* src = img + j;
        int32_t* a = acc.data();
        for (int x = 0; x < nx; ++x) a[x] += static_cast<int32_t>(src[x]) * tv;
      }
    }
    const std::size_t top = static_cast<std::size_t>(y) * stride, bottom = static_cast<std::size_t>(y + s) * stride;
    for (int x = 0; x < nx; ++x) {
      const std::size_t l = static_cast<std::size_t>(x), r = static_cast<std::size_t>(x + s);
      const double si = static_cast<double>(sum[bottom + r] - sum[bottom + l] - sum[top + r] + sum[top + l]);
      const double sii = static_cast<double>(sq[bottom + r] - sq[bottom + l] - sq[top + r] + sq[top + l]);
      const double window_var = sii - si * si / n;
      // A flat window scores 0, as in matchTemplate (its rounding guard).
      double r_ncc = 0.0;
      if (window_var > std::min(0.5, 10.0 * FLT_EPSILON * sii))
        r_ncc = (static_cast<double>(acc[static_cast<std::size_t>(x)]) - si * static_cast<double>(st) / n) /
                std::sqrt(window_var * templ_var);
      scratch.scores[static_cast<std::size_t>(y) * static_cast<std::size_t>(nx) + l] = static_cast<float>(r_ncc);
      if (r_ncc > best) {
        best = r_ncc;
        at = {x, y};
      }
    }
  }
}

void resample(const cv::Mat& src, cv::Mat& dst) {
  CV_Assert(src.type() == CV_8UC1 && dst.type() == CV_8UC1 && !src.empty());
  const float sx = static_cast<float>(src.cols) / static_cast<float>(dst.cols);
  const float sy = static_cast<float>(src.rows) / static_cast<float>(dst.rows);
  for (int y = 0; y < dst.rows; ++y) {
    const float fy = std::clamp((static_cast<float>(y) + 0.5f) * sy - 0.5f, 0.0f, static_cast<float>(src.rows - 1));
    const int y0 = static_cast<int>(fy), y1 = std::min(y0 + 1, src.rows - 1);
    const float wy = fy - static_cast<float>(y0);
    const uchar* a = src.ptr<uchar>(y0);
    const uchar* b = src.ptr<uchar>(y1);
    uchar* o = dst.ptr<uchar>(y);
    for (int x = 0; x < dst.cols; ++x) {
      const float fx = std::clamp((static_cast<float>(x) + 0.5f) * sx - 0.5f, 0.0f, static_cast<float>(src.cols - 1));
      const int x0 = static_cast<int>(fx), x1 = std::min(x0 + 1, src.cols - 1);
      const float wx = fx - static_cast<float>(x0);
      const float top = a[x0] + wx * static_cast<float>(a[x1] - a[x0]);
      const float bottom = b[x0] + wx * static_cast<float>(b[x1] - b[x0]);
      o[x] = static_cast<uchar>(std::lround(top + wy * (bottom - top)));
    }
  }
}

void resample_area(const cv::Mat& src, cv::Mat& dst) {
  CV_Assert(src.type() == CV_8UC1 && dst.type() == CV_8UC1 && !src.empty() && dst.cols <= src.cols &&
            dst.rows <= src.rows);
  const double sx = static_cast<double>(src.cols) / dst.cols, sy = static_cast<double>(src.rows) / dst.rows;
  // The overlap of source cell i with the footprint [a, b).
  const auto overlap = [](int i, double a, double b) { return std::max(0.0, std::min(b, i + 1.0) - std::max(a, double(i))); };
  for (int y = 0; y < dst.rows; ++y) {
    const double ya = y * sy, yb = ya + sy;
    const int y0 = static_cast<int>(ya), y1 = std::min(src.rows, static_cast<int>(std::ceil(yb)));
    uchar* o = dst.ptr<uchar>(y);
    for (int x = 0; x < dst.cols; ++x) {
      const double xa = x * sx, xb = xa + sx;
      const int x0 = static_cast<int>(xa), x1 = std::min(src.cols, static_cast<int>(std::ceil(xb)));
      double total = 0.0;
      for (int i = y0; i < y1; ++i) {
        const double wy = overlap(i, ya, yb);
        const uchar* row = src.ptr<uchar>(i);
        for (int j = x0; j < x1; ++j) total += wy * overlap(j, xa, xb) * row[j];
      }
      o[x] = cv::saturate_cast<uchar>(total / (sx * sy));
    }
  }
}

}  // namespace pipeline
