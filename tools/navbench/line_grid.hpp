// A grid of dark lines on a pale wall (a tiled ceiling, blinds, a
// bookshelf), the rectangle finder's worst case for its assembly: every pair
// of lines each way bounds a quad whose sides run on past its corners.
// navbench rect times it and the rectangle tests bound the finder's work on
// it, so both must draw the same grid.
#pragma once

#include <opencv2/imgproc.hpp>

namespace navbench {

// 3 px lines, grey 60 on 170, slightly blurred; the lines span the first
// `width` columns of a 640 x 480 image.
inline cv::Mat grid_of_lines(int columns, int rows, int width = 640) {
  cv::Mat grid(480, 640, CV_8UC1, cv::Scalar(170));
  for (int i = 0; i < columns; ++i)
    cv::rectangle(grid, cv::Rect(10 + i * (width - 20) / columns, 5, 3, 470), cv::Scalar(60), cv::FILLED);
  for (int i = 0; i < rows; ++i) cv::rectangle(grid, cv::Rect(5, 10 + i * 460 / rows, width - 10, 3), cv::Scalar(60), cv::FILLED);
  cv::GaussianBlur(grid, grid, cv::Size(3, 3), 0.8);
  return grid;
}

}  // namespace navbench
