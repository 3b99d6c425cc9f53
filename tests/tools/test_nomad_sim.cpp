// nomad-sim's world and camera: rendered markers land where the ground-truth
// projection says, visibility and occlusion, determinism, walls that stop the
// robot and set its bumpers, and world files whose errors name the entry.
#include <doctest/doctest.h>

#include <opencv2/imgproc.hpp>

#include <cmath>
#include <fstream>
#include <numbers>

#include <unistd.h>

#include "fio/nomad_protocol.hpp"
#include "renderer.hpp"
#include "robot_model.hpp"
#include "sensor_effects.hpp"

namespace {

const std::string kWorlds = NAVD_SOURCE_DIR "/tools/nomad-sim/worlds/";

const sim::Overlay& overlay(const sim::World& w, const std::string& name) {
  for (const auto& o : w.overlays)
    if (o.name == name) return o;
  FAIL("no overlay " << name);
  return w.overlays.front();
}

// Locates a marker corner in the image to sub-pixel precision, independently
// of the projection: starting 2 px off the predicted spot, cornerSubPix
// settles on the intensity corner.
cv::Point2f refine_corner(const cv::Mat& grey, cv::Point2d guess) {
  std::vector<cv::Point2f> pts{cv::Point2f(static_cast<float>(guess.x + 2.0), static_cast<float>(guess.y - 2.0))};
  cv::cornerSubPix(grey, pts, cv::Size(5, 5), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 100, 1e-4));
  return pts[0];
}

}  // namespace

TEST_CASE("every shipped world loads") {
  for (const char* name : {"corridor.yaml", "l_corner.yaml", "building_loop.yaml"}) {
    auto w = sim::load_world(kWorlds + name);
    REQUIRE_MESSAGE(w.ok(), (w.ok() ? std::string() : w.error().message));
    CHECK(w->walls.size() >= 4);
    CHECK(w->overlays.size() >= 5);
  }
}

TEST_CASE("rendered poster corners land where the ground-truth projection says, within 0.5 px") {
  auto world = sim::load_world(kWorlds + "corridor.yaml");
  REQUIRE(world.ok());
  const pipeline::CameraModel cam;  // the shipped calibration, with its distortion
  sim::Renderer renderer(*world, cam, 4);
  // The inner corners of door-window frames (a flat bright frame around flat
  // dark glass) from several places, each window off the image centre so the
  // calibrated distortion matters.
  struct View {
    double x, y, off_deg;
    std::string window;
  };
  const View views[] = {{1.8, 0.4, -15.0, "door-window-1"},
                        {8.0, 0.6, 12.0, "door-window-2"},
                        {11.8, 0.3, -8.0, "door-window-3"},
                        {10.2, 0.5, 18.0, "door-window-2"}};
  int checked = 0;
  double worst = 0.0;
  for (const View& v : views) {
    const sim::Overlay& o = overlay(*world, v.window);
    const auto corners = world->inner_corners(o);
    const cv::Point3d centre = (corners[0] + corners[2]) * 0.5;
    const double yaw = std::atan2(centre.y - v.y, centre.x - v.x) + v.off_deg * std::numbers::pi / 180.0;
    const sim::CameraPose pose = sim::camera_pose(cam, v.x, v.y, yaw);
    cv::Mat grey(cam.height, cam.width, CV_8UC1);
    renderer.render(pose, grey);
    for (const cv::Point3d& c : corners) {
      const auto px = renderer.project(pose, c);
      REQUIRE_MESSAGE(px.has_value(), v.window << " corner not visible");
      const cv::Point2f found = refine_corner(grey, *px);
      const double err = std::hypot(found.x - px->x, found.y - px->y);
      INFO(v.window << " from (" << v.x << ", " << v.y << "): projected " << *px << " found " << found);
      CHECK(err < 0.5);
      worst = std::max(worst, err);
      ++checked;
    }
  }
  CHECK(checked == 16);
  MESSAGE("worst corner disagreement: " << worst << " px");
}

TEST_CASE("projection says 'not visible' behind the camera, outside the image and behind walls") {
  auto world = sim::load_world(kWorlds + "l_corner.yaml");
  REQUIRE(world.ok());
  const pipeline::CameraModel cam;
  sim::Renderer r(*world, cam);
  const sim::CameraPose pose = sim::camera_pose(cam, 0.0, 0.0, 0.0);
  // The far-end notice is round the corner, hidden by the inner wall.
  for (const auto& c : world->corners(overlay(*world, "notice-end"))) CHECK_FALSE(r.project(pose, c).has_value());
  CHECK_FALSE(r.project(pose, cv::Point3d(-0.5, 0.0, 1.0)).has_value());  // behind
  CHECK_FALSE(r.project(pose, cv::Point3d(1.0, 5.0, 1.0)).has_value());   // far off to the side
  CHECK(r.project(pose, cv::Point3d(9.99, 0.0, 1.05)).has_value());       // the corner's end wall, ahead
  // Straight ahead of the lens, at lens height: the principal point.
  const auto centre = r.project(pose, cv::Point3d(9.99, 0.0, cam.mount_height_m));
  REQUIRE(centre.has_value());
  CHECK(centre->x == doctest::Approx(cam.K(0, 2)));
  CHECK(centre->y == doctest::Approx(cam.K(1, 2)));
}

TEST_CASE("rendering is deterministic, and so are the sensor effects for a seed") {
  auto world = sim::load_world(kWorlds + "building_loop.yaml");
  REQUIRE(world.ok());
  const pipeline::CameraModel cam;
  sim::Renderer r(*world, cam);
  const sim::CameraPose pose = sim::camera_pose(cam, 0.3, 0.1, 0.2);
  cv::Mat a(cam.height, cam.width, CV_8UC3), b(cam.height, cam.width, CV_8UC3);
  r.render(pose, a);
  r.render(pose, b);
  CHECK(cv::norm(a, b, cv::NORM_INF) == 0);
  cv::Scalar mean, sd;
  cv::meanStdDev(a, mean, sd);
  CHECK(sd[0] > 10);  // real structure, not a flat frame
  sim::SensorEffectsConfig ec;
  ec.noise_sigma = 4;
  ec.blur_sigma = 0.8;
  ec.exposure_drift = 0.2;
  ec.seed = 9;
  sim::SensorEffects e1(ec), e2(ec);
  cv::Mat a2 = a.clone(), b2 = b.clone();
  REQUIRE(e1.apply(a2, 1.0));
  REQUIRE(e2.apply(b2, 1.0));
  CHECK(cv::norm(a2, b2, cv::NORM_INF) == 0);
  CHECK(cv::norm(a2, a, cv::NORM_L1) > 0);
  ec.drop_probability = 1.0;
  sim::SensorEffects dropper(ec);
  CHECK_FALSE(dropper.apply(a2, 2.0));
}

TEST_CASE("a wall stops the robot and closes the bumper facing it; backing off releases it") {
  sim::RobotModel m({});
  m.set_walls({{1.0, -2.0, 1.0, 2.0}});  // a wall 1 m ahead
  fio::nomad::Packet cmd = fio::nomad::vm(150, 0, 0);  // 15 in/s forward
  m.handle(cmd, 0.0);
  m.step_to(6.0);
  const sim::Truth t = m.truth();
  CHECK(t.x_m == doctest::Approx(1.0 - 0.235).epsilon(0.01));
  CHECK(std::abs(t.v_trans_mps) < 1e-9);
  CHECK(m.bumpers() == 1u);  // bumper 0 faces straight ahead
  m.handle(fio::nomad::vm(-100, 0, 0), 6.0);
  m.step_to(7.0);
  CHECK(m.truth().x_m < 0.7);
  CHECK(m.bumpers() == 0u);
}

TEST_CASE("world files with errors name the file and the entry") {
  const std::string path = "/tmp/navd-test-world-" + std::to_string(::getpid()) + ".yaml";
  auto err = [&](const std::string& body) {
    std::ofstream(path) << "%YAML:1.0\n" << body;
    auto w = sim::load_world(path);
    return w.ok() ? std::string("(accepted)") : w.error().message;
  };
  CHECK(err("walls: []\n") == path + ": 'walls' must be a non-empty list");
  CHECK(err("walls:\n  - { from: [0, 0] }\n") == path + ": walls[0]: missing key 'to'");
  CHECK(err("walls:\n  - { from: [0, 0], to: [0, 0] }\n") == path + ": walls[0]: wall has zero length");
  CHECK(err("walls:\n  - { name: a, from: [0, 0], to: [4, 0] }\nrectangles:\n  - { wall: b, u: 1, z: 1, width: 1, "
            "height: 1 }\n") == path + ": rectangles[0].wall: no wall named 'b'");
  CHECK(err("walls:\n  - { name: a, from: [0, 0], to: [4, 0], surface: { pattern: plaid } }\n") ==
        path + ": walls[0].surface.pattern: must be noise, checker or stripes, not 'plaid'");
  CHECK(err("walls:\n  - { name: a, from: [0, 0], to: [4, 0] }\nrectangles:\n  - { wall: a, u: 1, z: 1, width: 1, "
            "height: 1, image: /nonexistent.png }\n") == path + ": rectangles[0].image: cannot read image '/nonexistent.png'");
  ::unlink(path.c_str());
}

TEST_CASE("sonars read the walls around the robot, in inches from the sensor ring") {
  sim::RobotModel m({});
  m.set_walls({{1.0, -2.0, 1.0, 2.0}, {-3.0, 0.5, 3.0, 0.5}});  // 1 m ahead, 0.5 m to the left
  m.handle(fio::nomad::ct(fio::nomad::SensorMask::everything()), 0.0);
  const fio::nomad::Packet p = m.reply(fio::nomad::kGs);
  fio::nomad::State s;
  REQUIRE(fio::nomad::decode_state(p.payload.data(), p.size, fio::nomad::SensorMask::everything(), s));
  CHECK(s.sonar[0] == static_cast<int>(std::lround((1.0 - 0.235) / 0.0254)));  // ahead
  CHECK(s.sonar[4] == static_cast<int>(std::lround((0.5 - 0.235) / 0.0254)));  // left (90 degrees)
  CHECK(s.sonar[8] == 255);                                                     // behind: open space
}
