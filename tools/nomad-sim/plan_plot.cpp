// Plan: see plan_plot.hpp.
#include "plan_plot.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>

namespace sim {

Plan::Plan(const World& world, PlanOptions options) : world_(world), options_(options) {
  double x0 = 1e9, y0 = 1e9, x1 = -1e9, y1 = -1e9;
  auto grow = [&](cv::Point2d p) {
    x0 = std::min(x0, p.x), y0 = std::min(y0, p.y), x1 = std::max(x1, p.x), y1 = std::max(y1, p.y);
  };
  for (const Wall& w : world.walls) grow(w.a), grow(w.b);
  for (const Route& r : world.routes) {
    grow({r.start_x, r.start_y});
    for (const RouteWaypoint& w : r.waypoints) grow(w.at);
  }
  x0_ = x0 - options_.margin_m;
  y1_ = y1 + options_.margin_m;
  size_ = cv::Size(static_cast<int>(std::ceil((x1 - x0 + 2 * options_.margin_m) * options_.px_per_m)),
                   static_cast<int>(std::ceil((y1 - y0 + 2 * options_.margin_m) * options_.px_per_m)));
}

cv::Point2d Plan::pixel(cv::Point2d p) const {
  return {(p.x - x0_) * options_.px_per_m, (y1_ - p.y) * options_.px_per_m};
}

cv::Mat Plan::draw(const std::vector<PlanPath>& paths) const {
  cv::Mat img(size_, CV_8UC3, cv::Scalar(255, 255, 255));
  constexpr int kShift = 4;  // sub-pixel drawing: coordinates in 1/16 px
  auto at = [&](cv::Point2d p) {
    const cv::Point2d q = pixel(p) * (1 << kShift);
    return cv::Point(static_cast<int>(std::lround(q.x)), static_cast<int>(std::lround(q.y)));
  };
  auto text = [&](const std::string& s, cv::Point2d floor, cv::Scalar colour) {
    const cv::Point2d q = pixel(floor);
    int baseline = 0;
    const int width = cv::getTextSize(s, cv::FONT_HERSHEY_SIMPLEX, 0.4, 1, &baseline).width;
    // Right of the point, or left of it where the plan ends.
    const int x = q.x + 5 + width < img.cols ? static_cast<int>(q.x) + 5 : static_cast<int>(q.x) - 5 - width;
    cv::putText(img, s, cv::Point(x, static_cast<int>(q.y) - 5), cv::FONT_HERSHEY_SIMPLEX, 0.4, colour, 1, cv::LINE_AA);
  };
  for (const Wall& w : world_.walls) cv::line(img, at(w.a), at(w.b), cv::Scalar(40, 40, 40), 3, cv::LINE_AA, kShift);
  if (options_.markers) {
    for (const Overlay& o : world_.overlays) {
      const Wall& w = world_.walls[static_cast<std::size_t>(o.wall)];
      // A tick just off the wall on the side the marker faces.
      const cv::Point2d normal = cv::Point2d(-w.dir.y, w.dir.x) * (o.side * 0.08);
      const cv::Point2d a = w.a + w.dir * o.u0 + normal, b = w.a + w.dir * (o.u0 + o.width) + normal;
      cv::Scalar colour(200, 120, 0);
      if (o.kind == OverlayKind::ColourPatch) {
        const cv::Vec3b c = o.bgr.at<cv::Vec3b>(o.bgr.rows / 2, o.bgr.cols / 2);
        colour = cv::Scalar(c[0], c[1], c[2]);
      }
      cv::line(img, at(a), at(b), colour, 3, cv::LINE_AA, kShift);
    }
  }
  if (options_.routes) {
    for (const Route& r : world_.routes) {
      cv::Point2d from(r.start_x, r.start_y);
      cv::circle(img, at(from), 4 << kShift, cv::Scalar(0, 150, 0), 1, cv::LINE_AA, kShift);
      for (const RouteWaypoint& w : r.waypoints) {
        cv::line(img, at(from), at(w.at), cv::Scalar(150, 200, 150), 1, cv::LINE_AA, kShift);
        from = w.at;
      }
      for (const RouteWaypoint& w : r.waypoints)
        if (!w.mark.empty()) {
          cv::circle(img, at(w.at), 4 << kShift, cv::Scalar(0, 150, 0), cv::FILLED, cv::LINE_AA, kShift);
          text(w.mark, w.at, cv::Scalar(0, 110, 0));
        }
    }
  }
  int legend = 0;
  for (const PlanPath& p : paths) {
    for (std::size_t i = 1; i < p.points.size(); ++i)
      cv::line(img, at(p.points[i - 1]), at(p.points[i]), p.colour, p.thickness, cv::LINE_AA, kShift);
    if (p.label.empty()) continue;
    const cv::Point org(8, 16 + 16 * legend++);
    int baseline = 0;
    const cv::Size ts = cv::getTextSize(p.label, cv::FONT_HERSHEY_SIMPLEX, 0.4, 1, &baseline);
    cv::rectangle(img, org + cv::Point(-4, -12), org + cv::Point(28 + ts.width, 4), cv::Scalar(255, 255, 255), cv::FILLED);
    cv::line(img, org + cv::Point(0, -4), org + cv::Point(18, -4), p.colour, 2, cv::LINE_AA);
    cv::putText(img, p.label, org + cv::Point(24, 0), cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  }
  return img;
}

}  // namespace sim
