// The rectangle finder, the rectangle tracker and the marker search keep
// their scratch between calls: once warm (one whole-image search), windows
// of sizes never seen before, tracking a door window down the corridor and
// describing every detection allocate nothing; nor does a grid of lines,
// whose thousands of quads with T corners stay within the reservations.
#include <doctest/doctest.h>

#include <opencv2/imgproc.hpp>

#include <array>

#include "alloc_counter.hpp"
#include "pipeline/marker_search.hpp"
#include "pipeline/rectangle_finder.hpp"
#include "pipeline/rectangle_tracker.hpp"
#include "renderer.hpp"

namespace {

const std::string kWorlds = NAVD_SOURCE_DIR "/tools/nomad-sim/worlds/";

}  // namespace

TEST_CASE("rectangles: once warm, windows of new sizes, tracking and describing allocate nothing") {
  if (!testutil::alloc_counting_available()) return;
  auto world = sim::load_world(kWorlds + "corridor.yaml");
  REQUIRE(world.ok());
  const pipeline::CameraModel cam;
  sim::Renderer r(*world, cam, 1);
  const sim::Overlay* door = nullptr;
  for (const auto& o : world->overlays)
    if (o.name == "door-window-1") door = &o;
  REQUIRE(door);
  const auto corners = world->inner_corners(*door);
  std::vector<cv::Mat> frames(8), colour(8);
  for (int f = 0; f < 8; ++f) {
    colour[static_cast<std::size_t>(f)].create(cam.height, cam.width, CV_8UC3);
    r.render(sim::camera_pose(cam, 1.6 + 0.03 * f, 0.4, -0.75 + 0.01 * f), colour[static_cast<std::size_t>(f)]);
    cv::cvtColor(colour[static_cast<std::size_t>(f)], frames[static_cast<std::size_t>(f)], cv::COLOR_BGR2GRAY);
  }
  pipeline::RectangleFinder finder;
  finder.set_calibration(cam.K, cam.dist, cv::Size(cam.width, cam.height));
  const auto truth0 = *r.project(sim::camera_pose(cam, 1.6, 0.4, -0.75), corners[0]);
  const pipeline::FoundRectangle* start = nullptr;
  for (const auto& f : finder.find(frames[0]))
    if (cv::norm(cv::Point2d(f.corners[0]) - truth0) < 1.5) start = &f;
  REQUIRE(start);
  pipeline::RectangleTracker tracker(finder);
  tracker.init(frames[0], *start);
  REQUIRE(tracker.track(frames[1]).ok);

  SUBCASE("windows of sizes the finder has not seen") {
    testutil::CountAllocations count;
    int found = 0;
    for (int k = 0; k < 12; ++k) {
      const cv::Rect w(10 + 7 * k, 5 + 3 * k, 200 + 29 * k, 150 + 23 * k);
      found += static_cast<int>(finder.find(frames[2], w).size());
    }
    CHECK(found > 0);
    CHECK(count.count() == 0);
  }
  SUBCASE("tracking through frames") {
    testutil::CountAllocations count;
    int ok = 0;
    for (std::size_t f = 2; f < frames.size(); ++f) ok += tracker.track(frames[f]).ok;
    CHECK(ok == 6);
    CHECK(count.count() == 0);
  }
  SUBCASE("the marker search, whole image and windows, grey and colour") {
    pipeline::MarkerSearch search;
    search.set_calibration(cam.K, cam.dist, cv::Size(cam.width, cam.height));
    (void)search.find(frames[0], colour[0]);
    testutil::CountAllocations count;
    std::size_t n = 0;
    for (std::size_t f = 1; f < frames.size(); ++f) {
      n += search.find(frames[f], colour[f]).size();
      n += search.find(frames[f], colour[f], cv::Rect(40 + 11 * static_cast<int>(f), 30, 300, 260)).size();
    }
    CHECK(n > 0);
    CHECK(count.count() == 0);
  }
}

TEST_CASE("rectangles: a grid of lines (thousands of quads with T corners) stays within the finder's reservations") {
  // Every pair of lines each way bounds a quad whose sides run on past its
  // corners: 24 x 16 lines make about 9,000 quads, over 1,200 of them
  // reported with T corners before the contents test.
  cv::Mat grid(480, 640, CV_8UC1, cv::Scalar(170));
  for (int i = 0; i < 24; ++i) cv::rectangle(grid, cv::Rect(10 + i * 620 / 24, 5, 3, 470), cv::Scalar(60), cv::FILLED);
  for (int i = 0; i < 16; ++i) cv::rectangle(grid, cv::Rect(5, 10 + i * 460 / 16, 630, 3), cv::Scalar(60), cv::FILLED);
  cv::GaussianBlur(grid, grid, cv::Size(3, 3), 0.8);
  cv::Mat plain(480, 640, CV_8UC1, cv::Scalar(170));
  cv::rectangle(plain, cv::Rect(250, 180, 120, 90), cv::Scalar(60), cv::FILLED);
  pipeline::RectangleFinder finder;
  REQUIRE(finder.find(plain).size() == 1);  // warm: scratch sized for the image
  testutil::CountAllocations count;
  const std::size_t found = finder.find(grid).size();
  const uint64_t allocations = count.count();
  CHECK(found <= static_cast<std::size_t>(finder.config().max_results));
  if (testutil::alloc_counting_available()) CHECK(allocations == 0);
}
