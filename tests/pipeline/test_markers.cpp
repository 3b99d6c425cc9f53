// Markers and scenes on rendered frames with ground truth and on real
// images: rectangle recall and corner accuracy, windowed search, windows in a
// real photograph, SSD tracking against the simulator's truth and through
// the real ViSP sequences (forward-backward), failure signals, colour-patch
// tracking, C(s), scene events and scene equivalence; patch selection
// against its direct definition.
#include <doctest/doctest.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cstdint>
#include <filesystem>
#include <numbers>

#include "labelled_set.hpp"
#include "pipeline/colour_tracker.hpp"
#include "pipeline/marker_search.hpp"
#include "pipeline/rectangle_finder.hpp"
#include "pipeline/rectangle_tracker.hpp"
#include "pipeline/scene.hpp"
#include "pipeline/ssd_tracker.hpp"
#include "renderer.hpp"

namespace {

const std::string kWorlds = NAVD_SOURCE_DIR "/tools/nomad-sim/worlds/";

double worst_corner(const std::array<cv::Point2d, 4>& truth, const std::array<cv::Point2f, 4>& found) {
  double worst = 0;
  for (const auto& t : truth) {
    double best = 1e9;
    for (const auto& f : found) best = std::min(best, std::hypot(f.x - t.x, f.y - t.y));
    worst = std::max(worst, best);
  }
  return worst;
}

std::vector<cv::Mat> read_images(const std::string& dir, std::size_t n) {
  std::vector<std::string> files;
  for (const auto& e : std::filesystem::directory_iterator(dir))
    if (e.path().extension() == ".pgm") files.push_back(e.path().string());
  std::sort(files.begin(), files.end());
  std::vector<cv::Mat> out;
  for (std::size_t i = 0; i < files.size() && out.size() < n; ++i) out.push_back(cv::imread(files[i], cv::IMREAD_GRAYSCALE));
  return out;
}

// Tracks patches forward through frames and back again; returns the
// distances between start and return for the patches that survived.
std::vector<double> forward_backward(const std::vector<cv::Mat>& frames, int patches) {
  const auto pts = pipeline::select_patches(frames[0], patches, 21, 20.0);
  std::vector<double> err;
  pipeline::ImagePyramid pyr;
  for (const auto& p : pts) {
    pyr.build(frames[0], 3);
    pipeline::SsdPatchTracker fwd;
    if (!fwd.init(pyr, p)) continue;
    bool ok = true;
    for (std::size_t f = 1; f < frames.size() && ok; ++f) {
      pyr.build(frames[f], 3);
      ok = fwd.track(pyr).ok;
    }
    if (!ok) continue;
    pipeline::SsdPatchTracker back;
    if (!back.init(pyr, fwd.centre())) continue;
    for (std::size_t f = frames.size() - 1; f-- > 0 && ok;) {
      pyr.build(frames[f], 3);
      ok = back.track(pyr).ok;
    }
    if (ok) err.push_back(cv::norm(back.centre() - p));
  }
  return err;
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 1e9 : v[v.size() / 2];
}

}  // namespace

TEST_CASE("rectangle finder on rendered frames: recall and sub-pixel corners against ground truth") {
  sim::LabelledSetConfig lc;
  lc.frames_per_world = 10;
  std::string error;
  const auto set = sim::make_labelled_set({kWorlds + "corridor.yaml", kWorlds + "l_corner.yaml", kWorlds + "building_loop.yaml"},
                                          pipeline::CameraModel{}, lc, error);
  REQUIRE_MESSAGE(!set.empty(), error);
  pipeline::RectangleFinder finder;
  const pipeline::CameraModel cam;
  finder.set_calibration(cam.K, cam.dist, cv::Size(cam.width, cam.height));
  int truths = 0, found = 0;
  double err_sum = 0;
  for (const auto& f : set) {
    const auto& rects = finder.find(f.grey);
    for (const auto& t : f.rectangles) {
      ++truths;
      double best = 1e9;
      for (const auto& r : rects) best = std::min(best, worst_corner(t.corners, r.corners));
      if (best <= 3.0) {
        ++found;
        err_sum += best;
      }
    }
  }
  const double recall = static_cast<double>(found) / truths;
  MESSAGE("recall " << recall << " over " << truths << " rectangles, mean worst-corner error " << err_sum / found << " px");
  CHECK(truths >= 30);
  CHECK(recall >= 0.9);
  CHECK(err_sum / found < 0.6);
}

TEST_CASE("windowed search finds the rectangle in its window and nothing of it outside") {
  auto world = sim::load_world(kWorlds + "corridor.yaml");
  REQUIRE(world.ok());
  const pipeline::CameraModel cam;
  sim::Renderer r(*world, cam, 2);
  const auto pose = sim::camera_pose(cam, 1.8, 0.4, -0.7);  // facing door-window-1
  cv::Mat grey(cam.height, cam.width, CV_8UC1);
  r.render(pose, grey);
  const sim::Overlay* door = nullptr;
  for (const auto& o : world->overlays)
    if (o.name == "door-window-1") door = &o;
  REQUIRE(door);
  std::array<cv::Point2d, 4> truth;
  const auto corners = world->inner_corners(*door);
  for (int i = 0; i < 4; ++i) {
    const auto px = r.project(pose, corners[static_cast<std::size_t>(i)]);
    REQUIRE(px);
    truth[static_cast<std::size_t>(i)] = *px;
  }
  const cv::Rect box = cv::boundingRect(std::vector<cv::Point2f>{cv::Point2f(truth[0]), cv::Point2f(truth[1]),
                                                                 cv::Point2f(truth[2]), cv::Point2f(truth[3])});
  pipeline::RectangleFinder finder;
  finder.set_calibration(cam.K, cam.dist, cv::Size(cam.width, cam.height));
  const cv::Rect window(box.x - 30, box.y - 30, box.width + 60, box.height + 60);
  double best = 1e9;
  for (const auto& f : finder.find(grey, window)) {
    best = std::min(best, worst_corner(truth, f.corners));
    for (const auto& c : f.corners) CHECK(window.contains(cv::Point(c)));
  }
  CHECK(best < 1.0);
  const cv::Rect elsewhere(box.x + box.width + 40, box.y, 120, 120);
  double other = 1e9;
  for (const auto& f : finder.find(grey, elsewhere)) other = std::min(other, worst_corner(truth, f.corners));
  CHECK(other > 10.0);
  // Degenerate windows: too small, or off the image.
  CHECK(finder.find(grey, cv::Rect(10, 10, 5, 5)).empty());
  CHECK(finder.find(grey, cv::Rect(5000, 5000, 100, 100)).empty());
}

TEST_CASE("windows of a real building photograph (opencv-doc building.jpg), corners labelled by hand") {
  const cv::Mat img = cv::imread("/usr/share/doc/opencv-doc/examples/data/building.jpg", cv::IMREAD_GRAYSCALE);
  REQUIRE(!img.empty());
  // The panes tile the facade, lie inside its larger quads and inside their
  // own window frames' outlines: as markers they would be dropped (cells,
  // contents, mixed outlines: pane b is, by the last); here the panes'
  // geometry is what is tested.
  pipeline::RectangleFinderConfig panes;
  panes.drop_contents = false;
  panes.drop_cells = false;
  panes.mixed_outline_fraction = 0.0;
  pipeline::RectangleFinder finder(panes);
  const auto& found = finder.find(img);
  CHECK(found.size() >= 10);
  // Two dark window panes, corners read off an 8x enlargement (+-1.5 px).
  const std::array<cv::Point2d, 4> pane_a = {cv::Point2d(644.0, 298.7), {665.6, 290.6}, {668.1, 321.2}, {645.6, 329.4}};
  const std::array<cv::Point2d, 4> pane_b = {cv::Point2d(761.3, 271.3), {791.9, 260.6}, {795.0, 295.0}, {763.8, 305.0}};
  for (const auto* pane : {&pane_a, &pane_b}) {
    double best = 1e9;
    for (const auto& f : found) best = std::min(best, worst_corner(*pane, f.corners));
    CHECK(best < 3.0);
  }
}

TEST_CASE("SSD tracking of rendered motion agrees with the simulator's ground truth") {
  auto world = sim::load_world(kWorlds + "corridor.yaml");
  REQUIRE(world.ok());
  const pipeline::CameraModel cam;
  sim::Renderer r(*world, cam, 2);
  std::vector<sim::CameraPose> poses;
  std::vector<cv::Mat> frames;
  for (int f = 0; f < 30; ++f) {
    const double t = f / 30.0;
    // Forward at 0.5 m/s, 30 fps, the turret sweeping +-12 degrees over 2 s:
    // up to 13 px of image motion per frame.
    poses.push_back(sim::camera_pose(cam, 1.0 + 0.5 * t, 0.2, 0.25 + 0.2 * std::sin(std::numbers::pi * t)));
    frames.emplace_back(cam.height, cam.width, CV_8UC1);
    r.render(poses.back(), frames.back());
  }
  const auto pts = pipeline::select_patches(frames[0], 15, 21, 30.0);
  REQUIRE(pts.size() >= 8);
  std::vector<double> err;
  int frames_tracked = 0;
  pipeline::ImagePyramid pyr;
  for (const auto& p : pts) {
    const auto world_point = r.backproject(poses[0], p);
    REQUIRE(world_point);
    pyr.build(frames[0], 3);
    pipeline::SsdPatchTracker tr;
    if (!tr.init(pyr, p)) continue;
    bool ok = true;
    cv::Point2f prev = p, cur = p;
    for (std::size_t f = 1; f < frames.size() && ok; ++f) {
      pyr.build(frames[f], 3);
      // Seeded by constant image velocity, as the tracking loop seeds it.
      const auto res = tr.track(pyr, cur + (cur - prev));
      prev = cur;
      cur = res.centre;
      ok = res.ok;
      const auto truth = r.project(poses[f], *world_point);
      if (ok && truth) err.push_back(cv::norm(cv::Point2d(res.centre) - *truth));
      frames_tracked += ok;
    }
  }
  // Patches are lost as they leave the image or loom too large as the robot
  // nears the wall; until then they must be where the truth says, and never
  // silently somewhere else.
  const double worst = *std::max_element(err.begin(), err.end());
  MESSAGE("median error " << median(err) << " px, worst " << worst << " px over " << err.size() << " patch-frames");
  CHECK(frames_tracked >= static_cast<int>(pts.size() * (frames.size() - 1)) * 6 / 10);
  CHECK(median(err) < 0.3);
  CHECK(worst < 2.0);
}

TEST_CASE("SSD tracking through the real ViSP mire-2 and cube sequences returns where it started") {
  // The cube turns out of plane, beyond what a similarity warp follows for
  // long: it is scored over a shorter stretch.
  for (const auto& [seq, n] : {std::pair{"mire-2", 40}, std::pair{"cube", 20}}) {
    const auto frames = read_images(std::string("/usr/share/visp-images-data/ViSP-images/") + seq, static_cast<std::size_t>(n));
    REQUIRE(frames.size() == static_cast<std::size_t>(n));
    const auto err = forward_backward(frames, 12);
    INFO(std::string(seq) << ": " << err.size() << " patches there and back, median " << median(err) << " px");
    CHECK(err.size() >= 5);
    CHECK(median(err) < 0.5);
  }
}

TEST_CASE("SSD failure signal: occlusion, leaving the image, and an untextured patch") {
  const auto frames = read_images("/usr/share/visp-images-data/ViSP-images/mire-2", 2);
  pipeline::ImagePyramid pyr;
  pyr.build(frames[0], 3);
  const auto pts = pipeline::select_patches(frames[0], 1, 21, 20.0);
  REQUIRE(pts.size() == 1);
  pipeline::SsdPatchTracker tr;
  REQUIRE(tr.init(pyr, pts[0]));
  CHECK(tr.track(pyr).ok);
  cv::Mat occluded = frames[1].clone();
  cv::circle(occluded, cv::Point(pts[0]), 14, cv::Scalar(255), -1);
  pyr.build(occluded, 3);
  const auto res = tr.track(pyr, pts[0]);
  CHECK_FALSE(res.ok);
  CHECK(std::string(res.failure) != "");
  pyr.build(frames[0], 3);
  const auto off = tr.track(pyr, cv::Point2f(-40.0f, 10.0f));
  CHECK_FALSE(off.ok);
  const cv::Mat flat(100, 100, CV_8UC1, cv::Scalar(128));
  pyr.build(flat, 3);
  pipeline::SsdPatchTracker none;
  CHECK_FALSE(none.init(pyr, cv::Point2f(50, 50)));
  CHECK_FALSE(none.init(pyr, cv::Point2f(3, 3)));  // too close to the border
}

TEST_CASE("SSD tracking starts each frame from the patch's last motion, so steady motion costs fewer iterations") {
  const auto frames = read_images("/usr/share/visp-images-data/ViSP-images/mire-2", 1);
  REQUIRE(frames.size() == 1);
  const auto pts = pipeline::select_patches(frames[0], 1, 21, 20.0);
  REQUIRE(pts.size() == 1);
  // The image slides 7 px right and 3 px down per frame (integer shifts:
  // exact truth); past the first frame the motion is known.
  const auto shifted = [&](int f) {
    cv::Mat out;
    const cv::Matx23d m(1, 0, 7.0 * f, 0, 1, 3.0 * f);
    cv::warpAffine(frames[0], out, m, frames[0].size(), cv::INTER_NEAREST, cv::BORDER_REPLICATE);
    return out;
  };
  pipeline::ImagePyramid pyr;
  pyr.build(frames[0], 3);
  pipeline::SsdPatchTracker tr;
  REQUIRE(tr.init(pyr, pts[0]));
  std::vector<int> iterations;
  for (int f = 1; f <= 5; ++f) {
    pyr.build(shifted(f), 3);
    const auto r = tr.track(pyr);
    REQUIRE(r.ok);
    CHECK(cv::norm(r.centre - (pts[0] + cv::Point2f(7.0f * f, 3.0f * f))) < 0.1);
    iterations.push_back(r.iterations);
  }
  INFO("iterations per frame: " << iterations[0] << " " << iterations[1] << " " << iterations[2] << " "
                                << iterations[3] << " " << iterations[4]);
  for (std::size_t f = 1; f < iterations.size(); ++f) CHECK(iterations[f] < iterations[0]);
  // A caller's prediction replaces the motion for its frame, and the motion
  // is then unknown: the next frame starts where that one ended.
  pyr.build(shifted(6), 3);
  REQUIRE(tr.track(pyr, pts[0] + cv::Point2f(42.0f, 18.0f)).ok);
  pyr.build(shifted(6), 3);
  const auto still = tr.track(pyr);
  REQUIRE(still.ok);
  CHECK(cv::norm(still.centre - (pts[0] + cv::Point2f(42.0f, 18.0f))) < 0.1);
  CHECK(still.iterations < iterations[0]);
}

TEST_CASE("colour-patch tracking follows a simulated sign and fails when it is gone") {
  auto world = sim::load_world(kWorlds + "corridor.yaml");
  REQUIRE(world.ok());
  const pipeline::CameraModel cam;
  sim::Renderer r(*world, cam);
  const sim::Overlay* sign = nullptr;
  for (const auto& o : world->overlays)
    if (o.name == "red-sign") sign = &o;
  REQUIRE(sign);
  const auto corners = world->corners(*sign);
  const cv::Point3d centre = (corners[0] + corners[2]) * 0.5;
  pipeline::ColourPatchTracker tr;
  cv::Mat bgr(cam.height, cam.width, CV_8UC3);
  int frames_ok = 0, frames_scored = 0;
  double worst = 0;
  for (int f = 0; f < 20; ++f) {
    const auto pose = sim::camera_pose(cam, 2.0 + 0.05 * f, -0.2, 0.55 - 0.01 * f);
    r.render(pose, bgr);
    const auto truth = r.project(pose, centre);
    REQUIRE(truth);
    if (f == 0) {
      cv::Rect box;
      for (const auto& c : corners) box |= cv::Rect(cv::Point(*r.project(pose, c)), cv::Size(1, 1));
      REQUIRE(tr.init(bgr, box));
      continue;
    }
    const auto res = tr.track(bgr);
    if (!res.ok) break;
    ++frames_ok;
    // Scored while the whole sign is in view (then the box follows the
    // visible part, as it should).
    bool whole = true;
    for (const auto& c : corners) whole = whole && r.project(pose, c).has_value();
    if (whole) {
      ++frames_scored;
      worst = std::max(worst, cv::norm(cv::Point2d(res.box.center) - *truth));
    }
  }
  CHECK(frames_ok == 19);
  CHECK(frames_scored >= 12);
  CHECK(worst < 3.0);
  // The sign is painted over: the tracker must say so.
  cv::Mat grey_frame = bgr.clone();
  grey_frame.setTo(cv::Scalar(150, 150, 150));
  CHECK_FALSE(tr.track(grey_frame).ok);
}

TEST_CASE("C(s): one rectangle, or four well-spread non-collinear points") {
  auto point = [](uint32_t id, float x, float y) {
    pipeline::Marker m;
    m.id = id;
    m.state.position = {x, y};
    m.state.tracked = true;
    return m;
  };
  pipeline::Scene s;
  CHECK_FALSE(pipeline::supports_servoing(s));
  s.markers = {point(1, 100, 100), point(2, 300, 110), point(3, 120, 300)};
  CHECK_FALSE(pipeline::supports_servoing(s));  // three points
  s.markers.push_back(point(4, 310, 320));
  CHECK(pipeline::supports_servoing(s));
  s.markers = {point(1, 100, 100), point(2, 200, 101), point(3, 300, 99), point(4, 400, 100)};
  CHECK_FALSE(pipeline::supports_servoing(s));  // collinear
  s.markers = {point(1, 100, 100), point(2, 104, 103), point(3, 98, 106), point(4, 103, 97)};
  CHECK_FALSE(pipeline::supports_servoing(s));  // bunched together
  pipeline::Marker rect;
  rect.kind = pipeline::MarkerKind::Rectangle;
  rect.state.tracked = true;
  s.markers = {rect};
  CHECK(pipeline::supports_servoing(s));
  s.markers[0].state.tracked = false;  // a lost marker does not count
  CHECK_FALSE(pipeline::supports_servoing(s));
}

TEST_CASE("scene events: markers appearing and disappearing") {
  pipeline::Marker a, b, c;
  a.id = 1, b.id = 2, c.id = 3;
  a.state.tracked = b.state.tracked = c.state.tracked = true;
  pipeline::Scene before, after;
  before.markers = {a, b};
  after.markers = {b, c};
  after.markers[0].state.tracked = true;
  const auto ev = pipeline::scene_events(before, after);
  REQUIRE(ev.size() == 2);
  CHECK(ev[0].kind == pipeline::SceneEvent::Appeared);
  CHECK(ev[0].marker_id == 3);
  CHECK(ev[1].kind == pipeline::SceneEvent::Disappeared);
  CHECK(ev[1].marker_id == 1);
  after.markers[0].state.tracked = false;  // b lost: it disappeared too
  CHECK(pipeline::scene_events(before, after).size() == 3);
}

TEST_CASE("scene equivalence: the same place from a nearby pose is equivalent, another place is not") {
  auto world = sim::load_world(kWorlds + "corridor.yaml");
  REQUIRE(world.ok());
  const pipeline::CameraModel cam;
  sim::Renderer r(*world, cam);
  auto scene_at = [&](double x, double y, double yaw) {
    cv::Mat bgr(cam.height, cam.width, CV_8UC3), grey;
    r.render(sim::camera_pose(cam, x, y, yaw), bgr);
    cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);
    pipeline::MarkerSearch search;
    search.set_calibration(cam.K, cam.dist, cv::Size(cam.width, cam.height));
    pipeline::Scene s;
    s.markers = search.search(grey, bgr);
    return s;
  };
  const pipeline::Scene here = scene_at(2.0, 0.0, 0.3);
  const pipeline::Scene nearby = scene_at(2.15, 0.05, 0.33);
  const pipeline::Scene elsewhere = scene_at(13.0, -0.3, -0.6);
  // Five metres on, the same view of the corridor: identical door windows
  // and signs, other posters and wall texture. Not the same place.
  const pipeline::Scene lookalike = scene_at(7.0, 0.0, 0.3);
  REQUIRE(here.markers.size() >= 6);
  CHECK(pipeline::supports_servoing(here));
  pipeline::EquivalenceConfig ec;
  const auto same = pipeline::equivalent(here, nearby, ec);
  const auto other = pipeline::equivalent(here, elsewhere, ec);
  MESSAGE("same place: " << same.matches.size() << " matches, score " << same.score << ", residual "
                         << same.layout_residual_px << " px; other place: score " << other.score);
  const auto alike = pipeline::equivalent(here, lookalike, ec);
  MESSAGE("look-alike place: " << alike.matches.size() << " matches, score " << alike.score);
  CHECK(same.equivalent);
  CHECK(same.score > other.score);
  CHECK(same.score > alike.score);
  CHECK_FALSE(other.equivalent);
  CHECK_FALSE(alike.equivalent);
}

TEST_CASE("a rectangle is tracked frame to frame, lost when covered, and re-found after it moved") {
  auto world = sim::load_world(kWorlds + "corridor.yaml");
  REQUIRE(world.ok());
  const pipeline::CameraModel cam;
  sim::Renderer r(*world, cam, 2);
  const sim::Overlay* door = nullptr;
  for (const auto& o : world->overlays)
    if (o.name == "door-window-1") door = &o;
  REQUIRE(door);
  const auto corners = world->inner_corners(*door);
  auto frame_at = [&](int f, cv::Mat& grey, std::array<cv::Point2d, 4>& truth) {
    const auto pose = sim::camera_pose(cam, 1.6 + 0.03 * f, 0.4, -0.75 + 0.01 * f);
    grey.create(cam.height, cam.width, CV_8UC1);
    r.render(pose, grey);
    for (int i = 0; i < 4; ++i) truth[static_cast<std::size_t>(i)] = *r.project(pose, corners[static_cast<std::size_t>(i)]);
  };
  pipeline::RectangleFinder finder;
  finder.set_calibration(cam.K, cam.dist, cv::Size(cam.width, cam.height));
  cv::Mat grey;
  std::array<cv::Point2d, 4> truth;
  frame_at(0, grey, truth);
  const pipeline::FoundRectangle* start = nullptr;
  for (const auto& f : finder.find(grey))
    if (worst_corner(truth, f.corners) < 1.0) start = &f;
  REQUIRE(start);
  pipeline::RectangleTracker tracker(finder);
  tracker.init(grey, *start);
  double worst = 0;
  for (int f = 1; f <= 10; ++f) {
    frame_at(f, grey, truth);
    const auto res = tracker.track(grey);
    REQUIRE_MESSAGE(res.ok, "frame " << f << ": " << res.failure);
    worst = std::max(worst, worst_corner(truth, res.rect.corners));
  }
  CHECK(worst < 1.0);
  const std::array<cv::Point2d, 4> last_seen = truth;
  // Covered for two frames: lost, and it says so.
  for (int f = 11; f <= 12; ++f) {
    frame_at(f, grey, truth);
    cv::Rect cover = cv::boundingRect(std::vector<cv::Point2f>{cv::Point2f(truth[0]), cv::Point2f(truth[2])});
    cv::rectangle(grey, cv::Rect(cover.x - 20, cover.y - 20, cover.width + 40, cover.height + 40), cv::Scalar(160), -1);
    const auto res = tracker.track(grey);
    CHECK_FALSE(res.ok);
    CHECK(tracker.lost());
  }
  // Meanwhile the robot moved on: it reappears six frames of motion after it
  // was last seen, its corners beyond the tracking bound from where they
  // were, and is re-found by its look.
  frame_at(16, grey, truth);
  double moved = 0;
  for (int i = 0; i < 4; ++i) moved = std::max(moved, cv::norm(truth[static_cast<std::size_t>(i)] - last_seen[static_cast<std::size_t>(i)]));
  CHECK(moved > pipeline::RectangleTrackerConfig{}.max_corner_motion_px);
  pipeline::RectangleTrackResult res;
  for (int attempt = 0; attempt < 4 && !res.ok; ++attempt) res = tracker.track(grey);
  REQUIRE(res.ok);
  CHECK(res.refound);
  CHECK(worst_corner(truth, res.rect.corners) < 1.0);
  CHECK_FALSE(tracker.lost());
}

namespace {

// Patch selection as MarkerSearch::patch_centres defines it, computed
// directly: each pixel's 7 x 7 sums of Sobel products, the smaller
// eigenvalue, peaks at 2% of the best or more, strongest first (ties by row
// then column), spaced greedily.
std::vector<cv::Point2f> direct_patch_centres(const cv::Mat& grey, cv::Rect roi, const pipeline::MarkerSearchConfig& c) {
  const int margin = c.patch / 2 + 3;
  roi &= cv::Rect(margin, margin, grey.cols - 2 * margin, grey.rows - 2 * margin);
  const auto sobel = [&grey](int x, int y, bool vertical) {
    const auto p = [&grey](int u, int v) { return static_cast<int>(grey.at<uchar>(v, u)); };
    return vertical ? (p(x - 1, y + 1) - p(x - 1, y - 1)) + 2 * (p(x, y + 1) - p(x, y - 1)) + (p(x + 1, y + 1) - p(x + 1, y - 1))
                    : (p(x + 1, y - 1) - p(x - 1, y - 1)) + 2 * (p(x + 1, y) - p(x - 1, y)) + (p(x + 1, y + 1) - p(x - 1, y + 1));
  };
  cv::Mat score(roi.size(), CV_32F);
  float best = 0.0f;
  for (int y = 0; y < roi.height; ++y)
    for (int x = 0; x < roi.width; ++x) {
      int64_t a = 0, b = 0, s = 0;
      for (int v = -3; v <= 3; ++v)
        for (int u = -3; u <= 3; ++u) {
          const int dx = sobel(roi.x + x + u, roi.y + y + v, false), dy = sobel(roi.x + x + u, roi.y + y + v, true);
          a += dx * dx, b += dy * dy, s += dx * dy;
        }
      const auto fa = static_cast<float>(a), fb = static_cast<float>(b), fs = static_cast<float>(s);
      const float e = 0.5f * (fa + fb) - std::sqrt(0.25f * (fa - fb) * (fa - fb) + fs * fs);
      score.at<float>(y, x) = e;
      best = std::max(best, e);
    }
  struct Peak {
    float e;
    int x, y;
  };
  std::vector<Peak> peaks;
  for (int y = 1; y + 1 < roi.height; ++y)
    for (int x = 1; x + 1 < roi.width; ++x) {
      const float e = score.at<float>(y, x);
      bool peak = e >= 0.02f * best;
      for (int v = -1; v <= 1; ++v)
        for (int u = -1; u <= 1; ++u) peak &= (u == 0 && v == 0) || !(score.at<float>(y + v, x + u) > e);
      if (peak) peaks.push_back({e, roi.x + x, roi.y + y});
    }
  std::sort(peaks.begin(), peaks.end(),
            [](const Peak& p, const Peak& q) { return p.e != q.e ? p.e > q.e : (p.y != q.y ? p.y < q.y : p.x < q.x); });
  std::vector<cv::Point2f> out;
  for (const Peak& p : peaks) {
    const cv::Point2f at(static_cast<float>(p.x), static_cast<float>(p.y));
    if (std::any_of(out.begin(), out.end(), [&](const cv::Point2f& q) { return cv::norm(at - q) < c.patch_spacing_px; }))
      continue;
    out.push_back(at);
    if (static_cast<int>(out.size()) == c.max_patches) break;
  }
  return out;
}

}  // namespace

TEST_CASE("patch selection finds the strongest corners as their direct definition does, in every cell") {
  sim::LabelledSetConfig lc;
  lc.frames_per_world = 2;
  std::string error;
  const auto set = sim::make_labelled_set({kWorlds + "corridor.yaml", kWorlds + "building_loop.yaml"},
                                          pipeline::CameraModel{}, lc, error);
  REQUIRE_MESSAGE(!set.empty(), error);
  pipeline::MarkerSearchConfig c;
  c.max_patches = 4;
  c.patch_spacing_px = 18.0;
  pipeline::MarkerSearch search(c);
  int centres = 0;
  for (const auto& f : set) {
    const cv::Mat& g = f.grey;
    // The Teacher's 3 x 3 cells, and windows reaching the image's border.
    std::vector<cv::Rect> windows{cv::Rect(g.cols - 90, g.rows - 70, 200, 200), cv::Rect(-20, 5, 120, 64)};
    for (int cy = 0; cy < 3; ++cy)
      for (int cx = 0; cx < 3; ++cx)
        windows.emplace_back(cx * g.cols / 3, cy * g.rows / 3, g.cols / 3, g.rows / 3);
    for (const cv::Rect& w : windows) {
      const auto found = search.patch_centres(g, w);
      const auto direct = direct_patch_centres(g, w, c);
      REQUIRE(found.size() == direct.size());
      for (std::size_t i = 0; i < direct.size(); ++i) CHECK(found[i] == direct[i]);
      centres += static_cast<int>(direct.size());
    }
  }
  MESSAGE(centres << " centres in " << set.size() << " frames");
  CHECK(centres >= 100);
}

TEST_CASE("patch selection sizes its row buffers by the image's width: a wider image of smaller area after a 640x480 one") {
  sim::LabelledSetConfig lc;
  lc.frames_per_world = 1;
  std::string error;
  const auto set = sim::make_labelled_set({kWorlds + "corridor.yaml"}, pipeline::CameraModel{}, lc, error);
  REQUIRE_MESSAGE(!set.empty(), error);
  const cv::Mat& g = set.front().grey;
  // 2W x H/2 has less area than W x H once padded, but rows twice as long:
  // buffers sized by area alone were overrun (review H6 #4 of 2550fac).
  cv::Mat wide;
  cv::hconcat(g.rowRange(0, g.rows / 2), g.rowRange(g.rows / 2, g.rows / 2 * 2), wide);
  pipeline::MarkerSearchConfig c;
  c.max_patches = 8;
  pipeline::MarkerSearch search(c);
  const cv::Rect all_g(0, 0, g.cols, g.rows), all_wide(0, 0, wide.cols, wide.rows);
  CHECK(search.patch_centres(g, all_g).size() == direct_patch_centres(g, all_g, c).size());
  const auto found = search.patch_centres(wide, all_wide);
  const auto direct = direct_patch_centres(wide, all_wide, c);
  REQUIRE(found.size() == direct.size());
  for (std::size_t i = 0; i < direct.size(); ++i) CHECK(found[i] == direct[i]);
  CHECK(direct.size() >= 4);
}
