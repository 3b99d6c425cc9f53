// The rectangle finder, the rectangle tracker and the marker search keep
// their scratch between calls: once warm (one whole-image search), windows
// of sizes never seen before, tracking a door window down the corridor and
// describing every detection allocate nothing.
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
