// The rectangle finder, the rectangle tracker and the marker search keep
// their scratch between calls: once warm (one whole-image search), windows
// of sizes never seen before, tracking a door window down the corridor and
// describing every detection allocate nothing; nor does a grid of lines,
// whose thousands of quads with T corners stay within the finder's bounds,
// nor a denser one, on which the assembly stops at its pairing budget.
#include <doctest/doctest.h>

#include <opencv2/imgproc.hpp>

#include <array>

#include "alloc_counter.hpp"
#include "line_grid.hpp"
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

namespace {

cv::Mat one_rectangle() {
  cv::Mat plain(480, 640, CV_8UC1, cv::Scalar(170));
  cv::rectangle(plain, cv::Rect(250, 180, 120, 90), cv::Scalar(60), cv::FILLED);
  return plain;
}

}  // namespace

TEST_CASE("rectangles: a grid of lines (thousands of quads with T corners) stays within the finder's bounds") {
  // 24 x 16 lines make about 9,000 quads, over 3,000 of them with T
  // corners. Each bound is checked against a finder without it, which
  // keeps more, so a broken bound fails.
  const cv::Mat grid = navbench::grid_of_lines(24, 16);
  pipeline::RectangleFinderConfig config;
  config.max_candidates = 100000;
  config.max_pairings = 1L << 40;
  pipeline::RectangleFinder capped_results(config);
  config.max_results = 100000;
  pipeline::RectangleFinder unbounded(config);
  const std::size_t unbounded_found = unbounded.find(grid).size();
  const auto all = unbounded.stats();
  const pipeline::RectangleFinderConfig defaults;
  REQUIRE(!all.pairings_cut);
  REQUIRE(all.pairings > defaults.max_pairings);
  REQUIRE(all.candidates > defaults.max_candidates);
  REQUIRE(all.t_quads > defaults.max_results);
  REQUIRE(unbounded_found > static_cast<std::size_t>(defaults.max_results));
  CHECK(capped_results.find(grid).size() == static_cast<std::size_t>(defaults.max_results));
  CHECK(capped_results.stats().t_quads <= defaults.max_results);

  pipeline::RectangleFinder finder;
  REQUIRE(finder.find(one_rectangle()).size() == 1);  // warm: scratch sized for the image
  testutil::CountAllocations count;
  const std::size_t found = finder.find(grid).size();
  const uint64_t allocations = count.count();
  const auto& s = finder.stats();
  CHECK(found <= static_cast<std::size_t>(defaults.max_results));
  CHECK(s.candidates == defaults.max_candidates);
  CHECK(s.candidates_displaced > 0);
  CHECK(s.t_quads <= defaults.max_results);
  CHECK(s.pairings <= defaults.max_pairings);
  CHECK(s.pairings_cut);
  MESSAGE("24 x 16 grid: whole search " << all.pairings << " pairings, " << all.candidates << " quads, "
                                        << unbounded_found << " reported; bounded " << s.pairings << " pairings, "
                                        << s.candidates_displaced << " quads displaced, " << found << " reported");
  if (testutil::alloc_counting_available()) CHECK(allocations == 0);
}

TEST_CASE("rectangles: on a dense grid of lines the assembly stops at its pairing budget, allocating nothing") {
  // 40 x 30 lines: the whole search is over a hundred million pairings
  // (190 ms of CPU before the budget). Work is counted, never timed.
  const cv::Mat grid = navbench::grid_of_lines(40, 30);
  pipeline::RectangleFinder finder;
  REQUIRE(finder.find(one_rectangle()).size() == 1);
  testutil::CountAllocations count;
  (void)finder.find(grid);
  const uint64_t allocations = count.count();
  const auto& s = finder.stats();
  CHECK(s.pairings_cut);
  CHECK(s.pairings <= finder.config().max_pairings);
  CHECK(s.pairings > finder.config().max_pairings / 2);
  CHECK(s.tops_untried > 0);
  CHECK(s.tops_untried <= s.horizontal_segments);
  CHECK(s.junctions_dropped > 0);  // the corner lists are full: their reservation is what keeps this allocation-free
  MESSAGE("40 x 30 grid: " << s.vertical_segments << " x " << s.horizontal_segments << " sides, " << s.pairings
                           << " pairings, " << s.tops_untried << " tops untried, " << s.junctions_dropped
                           << " corners and " << s.segments_dropped << " pieces past their lists");
  if (testutil::alloc_counting_available()) CHECK(allocations == 0);

  SUBCASE("a marker beside the grid is still found: its top is among the cheapest tried") {
    cv::Mat scene = navbench::grid_of_lines(30, 30, 440);
    cv::rectangle(scene, cv::Rect(500, 200, 90, 60), cv::Scalar(60), cv::FILLED);
    const auto& found = finder.find(scene);
    CHECK(finder.stats().pairings_cut);
    bool marker = false;
    for (const auto& f : found) marker = marker || cv::norm(f.corners[0] - cv::Point2f(499.5f, 199.5f)) < 1.5;
    CHECK(marker);
  }
}
