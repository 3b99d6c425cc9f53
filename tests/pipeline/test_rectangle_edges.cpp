// The rectangle finder's edges: a colour sign as bright as its wall in grey
// is found on colour edges only, says so, and is tracked on them; a grey
// rectangle found on colour edges does not need them; a poster in a thick
// frame is found once, by its outer outline, not by its frame's inner edge
// or a mix of the two; a frame wider than one side shows both outlines and
// none of their mixes; a quad inside a found one, cells sharing a side and a
// stripe cut out of two long lines are not markers; edge points are
// undistorted through a coarse map as accurately as through the exact one;
// quads whose sides meet in T junctions (stripes over a poster) are not
// markers.
#include <doctest/doctest.h>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include <array>
#include <vector>

#include "pipeline/rectangle_finder.hpp"
#include "pipeline/rectangle_tracker.hpp"

namespace {

using Quad = std::array<cv::Point2d, 4>;

Quad box(double x0, double y0, double x1, double y1) { return {cv::Point2d(x0, y0), {x1, y0}, {x1, y1}, {x0, y1}}; }

// Filled quads in order on a plain wall, anti-aliased (drawn 4x, averaged).
cv::Mat draw(const cv::Scalar& wall, const std::vector<std::pair<Quad, cv::Scalar>>& quads) {
  constexpr int kSs = 4;
  cv::Mat big(480 * kSs, 640 * kSs, CV_8UC3, wall);
  for (const auto& [q, colour] : quads) {
    std::vector<cv::Point> pts;
    for (const auto& c : q) pts.emplace_back(cvRound((c.x + 0.5) * kSs - 0.5), cvRound((c.y + 0.5) * kSs - 0.5));
    cv::fillConvexPoly(big, pts, colour);
  }
  cv::Mat out;
  cv::resize(big, out, cv::Size(640, 480), 0, 0, cv::INTER_AREA);
  return out;
}

double worst_corner(const Quad& truth, const pipeline::FoundRectangle& f) {
  double worst = 0;
  for (std::size_t i = 0; i < 4; ++i) worst = std::max(worst, cv::norm(cv::Point2d(f.corners[i]) - truth[i]));
  return worst;
}

// How many found quads lie with every corner within 25 px of `truth`'s: the
// one rectangle, plus whatever mixes of its outlines came back too.
int found_near(const Quad& truth, const std::vector<pipeline::FoundRectangle>& found) {
  int n = 0;
  for (const auto& f : found) n += worst_corner(truth, f) <= 25.0;
  return n;
}

const pipeline::FoundRectangle* match(const std::vector<pipeline::FoundRectangle>& found, const Quad& truth, double px) {
  const pipeline::FoundRectangle* best = nullptr;
  for (const auto& f : found)
    if (worst_corner(truth, f) <= px && (!best || worst_corner(truth, f) < worst_corner(truth, *best))) best = &f;
  return best;
}

cv::Mat grey_of(const cv::Mat& bgr) {
  cv::Mat g;
  cv::cvtColor(bgr, g, cv::COLOR_BGR2GRAY);
  return g;
}

}  // namespace

TEST_CASE("an orange sign as bright as its wall in grey is found on colour edges only, and tracked on them") {
  const cv::Scalar wall(165, 175, 180), orange(60, 160, 255);  // grey 175 and 177
  const Quad sign = box(250.3, 180.6, 370.8, 270.2);
  const cv::Mat bgr = draw(wall, {{sign, orange}});
  const cv::Mat grey = grey_of(bgr);
  pipeline::RectangleFinder finder;
  CHECK(match(finder.find(grey), sign, 3.0) == nullptr);
  const cv::Rect all(0, 0, grey.cols, grey.rows);
  const pipeline::FoundRectangle* f = match(finder.find(grey, bgr, all), sign, 1.0);
  REQUIRE(f != nullptr);
  CHECK(f->colour_edges);
  const pipeline::FoundRectangle start = *f;

  SUBCASE("tracked on colour edges, not on grey") {
    const Quad moved = box(256.1, 183.4, 376.6, 273.0);
    const cv::Mat bgr2 = draw(wall, {{moved, orange}});
    const cv::Mat grey2 = grey_of(bgr2);
    pipeline::RectangleTracker tracker(finder);
    tracker.init(grey, bgr, start);
    CHECK(tracker.colour_edges());
    const auto res = tracker.track(grey2, bgr2);
    REQUIRE(res.ok);
    CHECK(worst_corner(moved, res.rect) < 1.0);
    pipeline::RectangleTracker grey_only(finder);
    grey_only.init(grey, start);
    CHECK_FALSE(grey_only.colour_edges());
    CHECK_FALSE(grey_only.track(grey2).ok);
  }
  SUBCASE("a dark poster beside it, found on colour edges too, needs only grey") {
    const Quad poster = box(420.2, 150.7, 560.4, 300.1);
    const cv::Mat both = draw(wall, {{sign, orange}, {poster, cv::Scalar(50, 55, 60)}});
    const auto& found = finder.find(grey_of(both), both, all);
    const pipeline::FoundRectangle* p = match(found, poster, 1.0);
    REQUIRE(p != nullptr);
    CHECK_FALSE(p->colour_edges);
    REQUIRE(match(found, sign, 1.0) != nullptr);
    CHECK(match(found, sign, 1.0)->colour_edges);
  }
}

TEST_CASE("a poster in a thick frame is found once, by its outer outline") {
  // A 6 px dark frame round a pale picture with a darker band in it.
  const Quad outer = box(200.4, 150.3, 420.7, 310.6);
  const Quad inner = box(206.4, 156.3, 414.7, 304.6);
  const cv::Mat bgr = draw(cv::Scalar(170, 170, 170), {{outer, cv::Scalar(30, 30, 30)},
                                                      {inner, cv::Scalar(215, 215, 215)},
                                                      {box(206.4, 230.0, 414.7, 262.0), cv::Scalar(120, 120, 120)}});
  const cv::Mat grey = grey_of(bgr);
  pipeline::RectangleFinder finder;
  const auto& found = finder.find(grey);
  CHECK(found_near(outer, found) == 1);
  const pipeline::FoundRectangle* f = match(found, outer, 1.0);
  REQUIRE(f != nullptr);
  CHECK(f->dark_inside);
  CHECK(match(found, inner, 3.0) == nullptr);
  // Without the frame's outlines taken as one side, the inner outline and
  // the mixes of the two come back as rectangles of their own.
  pipeline::RectangleFinderConfig apart;
  apart.frame_px = 0.0;
  pipeline::RectangleFinder separate(apart);
  CHECK(found_near(outer, separate.find(grey)) > 1);
}

TEST_CASE("a frame wider than frame_px: its outer and inner outlines are found, no quad mixing them") {
  // A 12 px dark frame round a pale picture: two outlines too far apart to
  // be one side, whose sides also meet crosswise at corners.
  const Quad outer = box(200.4, 150.3, 420.7, 310.6);
  const Quad inner = box(212.4, 162.3, 408.7, 298.6);
  const cv::Mat grey = grey_of(draw(cv::Scalar(170, 170, 170), {{outer, cv::Scalar(30, 30, 30)},
                                                               {inner, cv::Scalar(215, 215, 215)}}));
  pipeline::RectangleFinder finder;
  const auto& found = finder.find(grey);
  CHECK(match(found, outer, 1.0) != nullptr);
  CHECK(match(found, inner, 1.0) != nullptr);
  CHECK(found_near(outer, found) == 2);
  pipeline::RectangleFinderConfig mixing;
  mixing.mixed_outline_fraction = 0.0;
  pipeline::RectangleFinder mixed(mixing);
  CHECK(found_near(outer, mixed.find(grey)) > 2);
}

TEST_CASE("a quad inside a found rectangle is its content, two quads sharing a side are cells, a stripe is a band") {
  pipeline::RectangleFinder finder;
  SUBCASE("a dark window in a poster's picture") {
    const Quad poster = box(150.4, 120.3, 450.7, 340.6);
    const Quad window = box(250.2, 200.1, 300.6, 250.4);
    const cv::Mat grey = grey_of(draw(cv::Scalar(170, 170, 170), {{poster, cv::Scalar(225, 225, 225)},
                                                                 {window, cv::Scalar(60, 60, 60)}}));
    const auto& found = finder.find(grey);
    CHECK(match(found, poster, 1.0) != nullptr);
    CHECK(match(found, window, 3.0) == nullptr);
    pipeline::RectangleFinderConfig keep;
    keep.drop_contents = false;
    pipeline::RectangleFinder keeping(keep);
    CHECK(match(keeping.find(grey), window, 1.0) != nullptr);
  }
  SUBCASE("two panels side by side sharing their middle outline") {
    const Quad left = box(150.4, 150.3, 250.6, 300.5), right = box(250.6, 150.3, 350.8, 300.5);
    const cv::Mat grey = grey_of(draw(cv::Scalar(170, 170, 170), {{left, cv::Scalar(40, 40, 40)},
                                                                 {right, cv::Scalar(100, 100, 100)}}));
    pipeline::RectangleFinderConfig no_contents;
    no_contents.drop_contents = false;  // the two panels' union contains them
    pipeline::RectangleFinder cells(no_contents);
    const auto& found = cells.find(grey);
    CHECK(match(found, left, 3.0) == nullptr);
    CHECK(match(found, right, 3.0) == nullptr);
    no_contents.drop_cells = false;
    pipeline::RectangleFinder keeping(no_contents);
    const auto& kept = keeping.find(grey);
    CHECK(match(kept, left, 1.0) != nullptr);
    CHECK(match(kept, right, 1.0) != nullptr);
  }
  SUBCASE("a stripe between the ceiling's and the floor's edges") {
    const Quad stripe = box(300.3, 100.4, 330.6, 300.5);
    const cv::Mat grey = grey_of(draw(cv::Scalar(170, 170, 170), {{box(0, 0, 640, 100.4), cv::Scalar(220, 220, 220)},
                                                                 {box(0, 300.5, 640, 480), cv::Scalar(40, 40, 40)},
                                                                 {stripe, cv::Scalar(60, 60, 60)}}));
    CHECK(match(finder.find(grey), stripe, 3.0) == nullptr);
    pipeline::RectangleFinderConfig bands;
    bands.max_run_on_fraction = 1e9;
    bands.max_t_ends = 0;  // its four sides run on past its corners too
    pipeline::RectangleFinder keeping(bands);
    CHECK(match(keeping.find(grey), stripe, 1.0) != nullptr);
  }
}

TEST_CASE("the finder's coarse undistortion map is within 0.01 px of the exact undistortion") {
  const cv::Matx33d K(520, 0, 319.5, 0, 520, 239.5, 0, 0, 1);
  // The shipped turret lens, and one with twice its barrel distortion.
  for (const double k1 : {-0.08, -0.16}) {
    const cv::Vec<double, 5> dist(k1, 0.02, 0, 0, 0);
    pipeline::RectangleFinder finder;
    finder.set_calibration(K, dist, cv::Size(640, 480));
    std::vector<cv::Point2f> raw, exact;
    for (float y = 0; y <= 479; y += 3.7f)
      for (float x = 0; x <= 639; x += 3.3f) raw.emplace_back(x, y);
    cv::undistortPoints(raw, exact, cv::Mat(K), cv::Mat(dist), cv::noArray(), cv::Mat(K));
    double worst = 0;
    for (std::size_t i = 0; i < raw.size(); ++i)
      worst = std::max(worst, cv::norm(finder.undistort(raw[i].x, raw[i].y) - exact[i]));
    CAPTURE(k1);
    CHECK(worst < 0.01);
  }
}

TEST_CASE("a quad whose sides run on past its corners (T junctions) is not a marker; a poster beside them is") {
  // A striped wall between a bright ceiling and a dark floor, a poster over
  // the stripes: stripes' edges end on the ceiling's edge and on the
  // poster's top, which both run on past them.
  std::vector<std::pair<Quad, cv::Scalar>> scene = {{box(0, 0, 640, 100.4), cv::Scalar(225, 225, 225)},
                                                    {box(0, 360.5, 640, 480), cv::Scalar(40, 40, 40)}};
  for (int i = 0; i < 8; ++i)
    scene.push_back({box(140.3 + 45.0 * i, 100.4, 162.8 + 45.0 * i, 360.5), cv::Scalar(95, 95, 95)});
  const Quad poster = box(230.6, 230.2, 340.4, 300.7);
  scene.push_back({poster, cv::Scalar(200, 200, 200)});
  // And one on the plain wall beside the stripes.
  const Quad plain = box(520.3, 200.2, 610.6, 280.4);
  scene.push_back({plain, cv::Scalar(60, 60, 60)});
  const cv::Mat grey = grey_of(draw(cv::Scalar(150, 150, 150), scene));
  // Quads standing on the poster's top or on the ceiling's edge, between
  // stripes' edges: none is a rectangle of the world.
  auto t_quads = [&poster](const std::vector<pipeline::FoundRectangle>& found) {
    int n = 0;
    for (const auto& f : found)
      n += worst_corner(poster, f) > 3.0 && (std::abs(f.corners[0].y - 100.4) < 3 || std::abs(f.corners[3].y - 230.2) < 3);
    return n;
  };
  // The tall quads between stripes' edges from the ceiling's edge to the
  // floor's would hold the poster as their content.
  pipeline::RectangleFinderConfig on;
  on.drop_contents = false;
  pipeline::RectangleFinder finder(on);
  const auto& found = finder.find(grey);
  CHECK(match(found, plain, 1.0) != nullptr);
  CHECK(t_quads(found) == 0);
  pipeline::RectangleFinderConfig off = on;
  off.max_t_ends = 0;
  pipeline::RectangleFinder without(off);
  const auto& all = without.find(grey);
  CHECK(match(all, plain, 1.0) != nullptr);
  CHECK(t_quads(all) > 0);
}
