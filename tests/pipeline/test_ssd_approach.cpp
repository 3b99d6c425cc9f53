// SSD patches through a rendered 3 m approach toward a wall (a poster at the
// end of a short corridor, from 4.5 m to 1.5 m: its image grows 3x). With
// the drift-corrected template update a patch stays tracked while it is in
// view, where the simulator's truth says; with the template fixed it is lost
// once its scale leaves the tracker's reach. A one-frame scale jump is a
// wrong lock when the image insists on it, and is re-solved with the scale
// held when it does not.
#include <doctest/doctest.h>

#include <opencv2/imgproc.hpp>

#include <algorithm>

#include "pipeline/ssd_tracker.hpp"

#include "renderer.hpp"

namespace {

struct Approach {
  long in_view = 0;   // patch-frames whose window (scaled) lies inside the image
  long tracked = 0;   // of those, tracked
  std::vector<double> err;
  double max_scale = 0;
};

// A short corridor whose end wall, with a photograph on it, is driven at.
sim::World load() {
  auto world = sim::load_world(NAVD_SOURCE_DIR "/tools/nomad-sim/worlds/bench/approach.yaml");
  REQUIRE(world.ok());
  return *world;
}

// From 4.5 m to 4.5 m / `growth` from the wall, 2.5 cm a frame.
Approach approach(const pipeline::SsdTrackerConfig& config, double growth = 3.0) {
  const sim::World world = load();
  const pipeline::CameraModel cam;
  sim::Renderer r(world, cam, 2);
  // The camera 0.12 m ahead of the robot centre; the wall at x = 6.
  const double start_x = 6.0 - 4.5 - cam.mount_forward_m, step = 0.025;
  const int n = static_cast<int>(std::lround((4.5 - 4.5 / growth) / step)) + 1;
  const auto pose = [&](int f) { return sim::camera_pose(cam, start_x + step * f, 0.0, 0.0); };
  cv::Mat frame(cam.height, cam.width, CV_8UC1);
  r.render(pose(0), frame);
  const auto pts = pipeline::select_patches(frame, 12, config.patch, 15.0, cv::Rect(250, 170, 140, 120));
  REQUIRE(pts.size() >= 6);
  std::vector<cv::Point3d> world_pts;
  std::vector<pipeline::SsdPatchTracker> trackers(pts.size(), pipeline::SsdPatchTracker(config));
  std::vector<cv::Point2f> prev(pts), cur(pts);
  std::vector<char> alive(pts.size());
  pipeline::ImagePyramid pyr;
  pyr.build(frame, 3);
  for (std::size_t i = 0; i < pts.size(); ++i) {
    const auto w = r.backproject(pose(0), pts[i]);
    REQUIRE(w);
    world_pts.push_back(*w);
    alive[i] = trackers[i].init(pyr, pts[i]);
  }
  Approach out;
  for (int f = 1; f < n; ++f) {
    r.render(pose(f), frame);
    pyr.build(frame, 3);
    const double scale = 4.5 / (4.5 - step * f);
    const double half = scale * config.patch / 2.0;
    for (std::size_t i = 0; i < pts.size(); ++i) {
      const auto truth = r.project(pose(f), world_pts[i]);
      const bool in_view = truth && truth->x - half >= 0 && truth->y - half >= 0 && truth->x + half <= cam.width - 1 &&
                           truth->y + half <= cam.height - 1;
      out.in_view += in_view;
      if (!alive[i]) continue;
      // Seeded by constant image velocity, as the tracking loop seeds it.
      const auto res = trackers[i].track(pyr, cur[i] + (cur[i] - prev[i]));
      prev[i] = cur[i];
      cur[i] = res.centre;
      alive[i] = res.ok;
      if (!res.ok || !in_view) continue;
      ++out.tracked;
      out.max_scale = std::max(out.max_scale, static_cast<double>(res.scale));
      out.err.push_back(cv::norm(cv::Point2d(res.centre) - *truth));
    }
  }
  return out;
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? NAN : v[v.size() / 2];
}

}  // namespace

TEST_CASE("SSD patches stay tracked through a 3x approach with the drift-corrected template update") {
  const Approach a = approach({});
  REQUIRE(a.in_view > 0);
  const double fraction = static_cast<double>(a.tracked) / static_cast<double>(a.in_view);
  const double worst = a.err.empty() ? NAN : *std::max_element(a.err.begin(), a.err.end());
  MESSAGE("tracked a fraction " << fraction << " of " << a.in_view << " in-view patch-frames, up to scale " << a.max_scale
                     << "; median error " << median(a.err) << " px, worst " << worst << " px");
  CHECK(fraction >= 0.9);
  CHECK(a.max_scale > 2.5);
  CHECK(median(a.err) < 0.5);
  CHECK(worst < 3.0);
}

TEST_CASE("SSD patches are still where the truth says as they loom to 5x (the scale bound)") {
  // max_scale bounds the looming a patch is followed through; past 3x the
  // drift correction aligns the first template on the coarsest level.
  const Approach a = approach({}, 5.0);
  REQUIRE(a.in_view > 0);
  const double fraction = static_cast<double>(a.tracked) / static_cast<double>(a.in_view);
  const double worst = a.err.empty() ? NAN : *std::max_element(a.err.begin(), a.err.end());
  MESSAGE("to 5x: tracked a fraction " << fraction << " of " << a.in_view << " in-view patch-frames, up to scale "
                                       << a.max_scale << "; median error " << median(a.err) << " px, worst " << worst
                                       << " px");
  CHECK(fraction >= 0.9);
  CHECK(a.max_scale > 4.0);
  CHECK(median(a.err) < 0.5);
  CHECK(worst < 3.0);
}

TEST_CASE("without the template update the same patches are lost as they loom") {
  pipeline::SsdTrackerConfig fixed;
  fixed.update_scale = 0.0;
  fixed.max_scale = 1.6;
  const Approach a = approach(fixed);
  REQUIRE(a.in_view > 0);
  CHECK(static_cast<double>(a.tracked) / static_cast<double>(a.in_view) < 0.6);
}

TEST_CASE("a patch whose scale jumps between two frames is a wrong lock, not an approach") {
  const sim::World world = load();
  const pipeline::CameraModel cam;
  sim::Renderer r(world, cam, 2);
  cv::Mat near(cam.height, cam.width, CV_8UC1), far(cam.height, cam.width, CV_8UC1);
  r.render(sim::camera_pose(cam, 1.5 - cam.mount_forward_m, 0.0, 0.0), far);
  r.render(sim::camera_pose(cam, 2.1 - cam.mount_forward_m, 0.0, 0.0), near);  // 4.5 m, then 3.9 m: 1.15x
  pipeline::ImagePyramid pyr;
  pyr.build(far, 3);
  const cv::Point2f centre(319.5f, 239.5f);
  const auto pts = pipeline::select_patches(far, 1, 21, 10.0, cv::Rect(290, 210, 60, 60));
  REQUIRE(pts.size() == 1);
  pipeline::SsdTrackerConfig lenient;
  lenient.max_scale_step = 2.0;
  pipeline::SsdPatchTracker strict, loose(lenient);
  REQUIRE(strict.init(pyr, pts[0]));
  REQUIRE(loose.init(pyr, pts[0]));
  pyr.build(near, 3);
  const cv::Point2f seed = centre + (pts[0] - centre) * (4.5f / 3.9f);
  const auto a = loose.track(pyr, seed);
  INFO("scale " << a.scale << " ncc " << a.ncc << " " << a.failure);
  CHECK(a.ok);
  CHECK(a.scale == doctest::Approx(4.5 / 3.9).epsilon(0.02));
  const auto b = strict.track(pyr, seed);
  CHECK_FALSE(b.ok);
  CHECK(std::string(b.failure) == "scale out of bounds");
}

TEST_CASE("a scale jump the image does not insist on is re-solved with the scale held, not lost") {
  // The frame grown by 0.4% about the patch: the full fit finds about
  // 1.004, past a step bound of 1.002 set for the case. Held at 1.0 the fit
  // costs almost no correlation (0.4% across 21 px), so the patch is kept
  // where it is, its scale held; the 15% jump above costs 0.1 and is lost.
  const sim::World world = load();
  const pipeline::CameraModel cam;
  sim::Renderer r(world, cam, 2);
  cv::Mat far(cam.height, cam.width, CV_8UC1), grown;
  r.render(sim::camera_pose(cam, 1.5 - cam.mount_forward_m, 0.0, 0.0), far);
  const auto pts = pipeline::select_patches(far, 1, 21, 10.0, cv::Rect(290, 210, 60, 60));
  REQUIRE(pts.size() == 1);
  const double s = 1.004;
  const cv::Matx23d grow(s, 0, (1 - s) * pts[0].x, 0, s, (1 - s) * pts[0].y);
  cv::warpAffine(far, grown, grow, far.size(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  pipeline::SsdTrackerConfig tight;
  tight.max_scale_step = 1.002;
  pipeline::SsdTrackerConfig never = tight;
  never.held_ncc_loss = -1.0;  // holding the scale is never good enough: the jump stands
  pipeline::ImagePyramid pyr;
  pyr.build(far, 3);
  pipeline::SsdPatchTracker held(tight), strict(never);
  REQUIRE(held.init(pyr, pts[0]));
  REQUIRE(strict.init(pyr, pts[0]));
  pyr.build(grown, 3);
  const auto a = held.track(pyr);
  INFO("held: ok " << a.ok << " scale " << a.scale << " ncc " << a.ncc << " " << a.failure);
  CHECK(a.ok);
  CHECK(a.scale_held);
  CHECK(a.scale == doctest::Approx(1.0).epsilon(0.001));
  CHECK(cv::norm(a.centre - pts[0]) < 0.2);
  const auto b = strict.track(pyr);
  INFO("strict: ok " << b.ok << " scale " << b.scale << " " << b.failure);
  CHECK_FALSE(b.ok);
  CHECK(std::string(b.failure) == "scale out of bounds");
}
