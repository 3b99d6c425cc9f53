// The rectangle finder under perspective: a rectangle on a side wall seen
// down a corridor, whose horizontal sides slant past the strict tolerance but
// meet on the horizon, is found; quads whose steep sides share no vanishing
// point on the horizon (as inside a photograph) are not, on a plain wall or
// inside a photograph that is itself found.
#include <doctest/doctest.h>

#include <opencv2/imgproc.hpp>

#include <array>
#include <cmath>
#include <initializer_list>
#include <numbers>
#include <utility>
#include <vector>

#include "pipeline/rectangle_finder.hpp"

namespace {

// An uncalibrated finder puts the horizon on the image centre's row: the
// principal point of this pinhole camera.
constexpr double kF = 520.0, kCx = 319.5, kCy = 239.5;

cv::Point2d project(double x, double y, double z) { return {kCx + kF * x / z, kCy + kF * y / z}; }

using Quad = std::array<cv::Point2d, 4>;

// Quads (TL, TR, BR, BL) filled with their grey on a pale wall, each over
// the ones before, anti-aliased (drawn 4x, averaged).
cv::Mat draw(std::initializer_list<std::pair<Quad, int>> layers) {
  constexpr int kSs = 4;
  cv::Mat big(480 * kSs, 640 * kSs, CV_8UC1, cv::Scalar(170));
  for (const auto& [q, grey] : layers) {
    std::vector<cv::Point> pts;
    for (const auto& c : q) pts.emplace_back(cvRound((c.x + 0.5) * kSs - 0.5), cvRound((c.y + 0.5) * kSs - 0.5));
    cv::fillConvexPoly(big, pts, cv::Scalar(grey));
  }
  cv::Mat out;
  cv::resize(big, out, cv::Size(640, 480), 0, 0, cv::INTER_AREA);
  return out;
}

// A dark quad on a pale wall.
cv::Mat draw(const Quad& q) { return draw({{q, 60}}); }

double worst_corner(const std::array<cv::Point2d, 4>& truth, const pipeline::FoundRectangle& f) {
  double worst = 0;
  for (int i = 0; i < 4; ++i)
    worst = std::max(worst, cv::norm(cv::Point2d(f.corners[static_cast<std::size_t>(i)]) - truth[static_cast<std::size_t>(i)]));
  return worst;
}

double best_match(pipeline::RectangleFinder& finder, const cv::Mat& grey, const std::array<cv::Point2d, 4>& truth) {
  double best = 1e9;
  for (const auto& f : finder.find(grey)) best = std::min(best, worst_corner(truth, f));
  return best;
}

double slant_deg(cv::Point2d a, cv::Point2d b) { return std::atan2(std::abs(b.y - a.y), std::abs(b.x - a.x)) * 180.0 / std::numbers::pi; }

}  // namespace

TEST_CASE("a rectangle on a side wall at a 55 degree slant is found, and only through the wall-plane test") {
  // A poster on the right-hand wall (x = 0.42 m), 2 to 3 m ahead, from 0.6 m
  // above the camera to 0.45 m below it.
  const std::array<cv::Point2d, 4> truth = {project(0.42, -0.6, 3.0), project(0.42, -0.6, 2.0),
                                            project(0.42, 0.45, 2.0), project(0.42, 0.45, 3.0)};
  REQUIRE(slant_deg(truth[0], truth[1]) >= 55.0 - 1e-9);
  REQUIRE(slant_deg(truth[3], truth[2]) > 40.0);
  const cv::Mat grey = draw(truth);
  pipeline::RectangleFinder finder;
  CHECK(best_match(finder, grey, truth) <= 1.5);
  pipeline::RectangleFinderConfig strict;
  strict.oblique_horizontal_deg = strict.horizontal_tolerance_deg;
  pipeline::RectangleFinder strict_finder(strict);
  CHECK(best_match(strict_finder, grey, truth) > 3.0);
}

TEST_CASE("quads whose steep horizontal sides share no vanishing point on the horizon are rejected") {
  pipeline::RectangleFinder finder;
  SUBCASE("parallel sides at 55 degrees: the vanishing point is at infinity") {
    const double rise = 40.0 * std::tan(55.0 * std::numbers::pi / 180.0);
    const std::array<cv::Point2d, 4> quad = {cv::Point2d(400, 150), cv::Point2d(440, 150 - rise),
                                             cv::Point2d(440, 330 - rise), cv::Point2d(400, 330)};
    CHECK(finder.find(draw(quad)).empty());
  }
  SUBCASE("sides meeting 390 px above the horizon") {
    // Lines through (700, -150): the top at 45 degrees, the bottom at 58.
    const cv::Point2d vp(700, -150);
    auto on = [&](cv::Point2d p, double x) { return cv::Point2d(x, vp.y + (p.y - vp.y) * (x - vp.x) / (p.x - vp.x)); };
    const cv::Point2d tl(400, 150), bl(400, 330);
    const std::array<cv::Point2d, 4> quad = {tl, on(tl, 440), on(bl, 440), bl};
    REQUIRE(slant_deg(quad[3], quad[2]) > 55.0);
    CHECK(finder.find(draw(quad)).empty());
  }
}

TEST_CASE("a quad inside a photograph whose steep sides share no vanishing point on the horizon is rejected") {
  // A photograph facing the camera (grey on the pale wall) shows a dark quad
  // whose top and bottom, at 54 and 61 degrees, meet 390 px above the
  // horizon: the perspective of something in the picture, not of the wall.
  const cv::Point2d vp(600, -150);
  auto on = [&](cv::Point2d p, double x) { return cv::Point2d(x, vp.y + (p.y - vp.y) * (x - vp.x) / (p.x - vp.x)); };
  const cv::Point2d tl(330, 220), bl(330, 340);
  const Quad quad = {tl, on(tl, 370), on(bl, 370), bl};
  REQUIRE(slant_deg(quad[0], quad[1]) > 50.0);
  REQUIRE(slant_deg(quad[3], quad[2]) > 60.0);
  const Quad photo = {cv::Point2d(250, 120), cv::Point2d(530, 120), cv::Point2d(530, 380), cv::Point2d(250, 380)};
  const cv::Mat grey = draw({{photo, 115}, {quad, 40}});
  pipeline::RectangleFinderConfig config;
  config.drop_contents = false;  // so that only the vanishing-point test can reject the quad
  pipeline::RectangleFinder finder(config);
  CHECK(best_match(finder, grey, photo) <= 1.5);
  CHECK(best_match(finder, grey, quad) > 3.0);
  // With any vanishing point taken as on the horizon the same quad is found:
  // it is that test which rejects it.
  config.horizon_tolerance_px = 1e6;
  pipeline::RectangleFinder any_vanishing_point(config);
  CHECK(best_match(any_vanishing_point, grey, quad) <= 1.5);
}

TEST_CASE("pale frames on a noisy wall at a 53 to 60 degree slant: steep sides followed through their staircase") {
  // The frame drawn as on the wall of the first case (0.35 to 0.45 m to the
  // right, 0.5 m deep), blurred and with grey noise: along a steep edge the
  // sub-pixel positions jump by more than a pixel from row to row, which the
  // linker's fixed room (1 px off the course) broke into pieces too short to
  // keep. Measured: 42 of the 144 views found, 31 with the fixed room; most
  // of the others still lose a steep side in the linker (not yet solved).
  pipeline::RectangleFinder finder;
  int found = 0, views = 0;
  for (const double x : {0.35, 0.40, 0.45})
    for (int step = 0; step < 8; ++step)
      for (const double blur : {0.7, 1.0})
        for (const unsigned seed : {7u, 11u, 13u}) {
          const double near = 1.6 + 0.2 * step, far = near + 0.5;
          const Quad truth = {project(x, -0.6, far), project(x, -0.6, near), project(x, 0.45, near),
                              project(x, 0.45, far)};
          REQUIRE(slant_deg(truth[0], truth[1]) > 53.0);
          REQUIRE(slant_deg(truth[0], truth[1]) < 60.0);
          cv::Mat grey = draw({{truth, 235}});
          cv::GaussianBlur(grey, grey, cv::Size(0, 0), blur);
          cv::Mat noise(grey.size(), CV_16SC1), wide;
          cv::theRNG().state = seed;
          cv::randn(noise, 0, 3);
          grey.convertTo(wide, CV_16SC1);
          wide += noise;
          wide.convertTo(grey, CV_8UC1);
          ++views;
          found += best_match(finder, grey, truth) <= 1.5;
        }
  MESSAGE(found << " of " << views << " steep frames found");
  CHECK(found >= 38);
}
