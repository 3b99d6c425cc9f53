// The shared camera model: projection and ray are inverse, level rectification
// removes the mount's tilt (a horizontal ray lands on level y = 0) and is
// undone by pixel_from_level, and calibration files with bad keys are errors
// that name the file and the key.
#include <doctest/doctest.h>

#include <unistd.h>

#include <cmath>
#include <fstream>
#include <numbers>
#include <string>

#include "pipeline/camera_model.hpp"

namespace {

pipeline::CameraModel tilted(double tilt_deg) {
  pipeline::CameraModel cam;
  cam.dist = cv::Vec<double, 5>(-0.12, 0.05, 0.001, -0.0015, 0.01);
  cam.tilt_rad = tilt_deg * std::numbers::pi / 180.0;
  return cam;
}

std::string error_of(const std::string& body) {
  static int n = 0;
  const std::string path = "/tmp/navd-test-camera-" + std::to_string(getpid()) + "-" + std::to_string(n++) + ".yaml";
  std::ofstream(path) << "%YAML:1.0\n" << body;
  auto r = pipeline::load_camera(path);
  unlink(path.c_str());
  return r.ok() ? std::string("(accepted)") : r.error().message;
}

const std::string kMatrix =
    "camera_matrix: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n  data: [ 500.0, 0.0, 320.0, 0.0, 510.0, 240.0, 0.0, "
    "0.0, 1.0 ]\n";
const std::string kDist = "distortion_coefficients: !!opencv-matrix\n  rows: 1\n  cols: 5\n  dt: d\n  data: [ -0.1, 0.01, "
                          "0.0, 0.0, 0.0 ]\n";

}  // namespace

TEST_CASE("camera model: ray and project_camera are inverse over the whole image, with distortion") {
  const auto cam = tilted(0.0);
  double worst = 0;
  for (double py = 0; py <= 479; py += 479.0 / 8)
    for (double px = 0; px <= 639; px += 639.0 / 10) {
      const cv::Vec3d r = cam.ray(px, py);
      CHECK(r[2] == doctest::Approx(1.0));
      const auto back = cam.project_camera(r * 3.7);
      REQUIRE(back);
      worst = std::max(worst, std::hypot(back->x - px, back->y - py));
    }
  CHECK(worst < 1e-6);
  CHECK_FALSE(cam.project_camera({0.1, 0.2, -1.0}));
}

TEST_CASE("camera model: level and pixel_from_level are inverse with a tilted mount") {
  for (double tilt : {-12.0, 0.0, 7.5, 25.0}) {
    CAPTURE(tilt);
    const auto cam = tilted(tilt);
    double worst = 0;
    for (double py = 0; py <= 479; py += 479.0 / 6)
      for (double px = 0; px <= 639; px += 639.0 / 8) {
        const cv::Point2d lv = cam.level({px, py});
        const auto back = cam.pixel_from_level(lv);
        REQUIRE(back);
        worst = std::max(worst, std::hypot(back->x - px, back->y - py));
      }
    CHECK(worst < 1e-6);
  }
  // Without tilt or distortion, level coordinates are the normalised pixel.
  pipeline::CameraModel plain;
  plain.dist = {};
  const cv::Point2d lv = plain.level({400.0, 100.0});
  CHECK(lv.x == doctest::Approx((400.0 - 319.5) / 520.0));
  CHECK(lv.y == doctest::Approx((100.0 - 239.5) / 520.0));
  CHECK(plain.focal_px() == doctest::Approx(520.0));
}

TEST_CASE("camera model: a tilted camera's horizon maps to level y = 0") {
  const auto cam = tilted(10.0);
  const double c = std::cos(cam.tilt_rad), s = std::sin(cam.tilt_rad);
  // Horizontal directions (level y = 0) in the tilted camera's frame: the
  // camera looks down, so the horizon lies above the image centre.
  for (double x : {-0.5, -0.2, 0.0, 0.3, 0.55}) {
    CAPTURE(x);
    const cv::Vec3d horizontal_in_camera(x, -s, c);
    const auto px = cam.project_camera(horizontal_in_camera);
    REQUIRE(px);
    CHECK(px->y < 239.5);
    const cv::Point2d lv = cam.level(*px);
    CHECK(std::abs(lv.y) < 1e-9);
    CHECK(lv.x == doctest::Approx(x));  // (x, -sin t, cos t) is a unit step forward in the level frame
  }
  // A point on the floor ahead of the camera is below the horizon: y > 0.
  const double h = 1.05, d = 4.0;
  const cv::Vec3d floor_point(0.0, c * h - s * d, s * h + c * d);
  const auto px = cam.project_camera(floor_point);
  REQUIRE(px);
  CHECK(cam.level(*px).y == doctest::Approx(h / d));
}

TEST_CASE("camera model: the shipped calibration loads; bad files are errors that name the file and the key") {
  auto shipped = pipeline::load_camera(std::string(NAVD_SOURCE_DIR) + "/tools/nomad-sim/cameras/nomad-camera.yaml");
  REQUIRE_MESSAGE(shipped.ok(), (shipped.ok() ? std::string() : shipped.error().message));
  CHECK(shipped->K(0, 0) == 520.0);
  CHECK(shipped->width == 640);
  CHECK(shipped->mount_height_m == doctest::Approx(1.05));

  const auto tilt = error_of(kMatrix + kDist + "tilt_deg: 12.0\n");
  CHECK(tilt == "(accepted)");
  auto missing = pipeline::load_camera("/nonexistent/cam.yaml");
  REQUIRE_FALSE(missing.ok());
  CHECK(missing.error().message.find("/nonexistent/cam.yaml") != std::string::npos);
  CHECK(error_of(kDist).find("key 'camera_matrix'") != std::string::npos);
  CHECK(error_of(kMatrix).find("key 'distortion_coefficients'") != std::string::npos);
  CHECK(error_of(kMatrix + kDist + "image_width: 8\n").find("image_width") != std::string::npos);
  CHECK(error_of(kMatrix + kDist + "tilt_deg: 95\n").find("key 'tilt_deg'") != std::string::npos);
  const auto e = error_of(kMatrix + kDist + "image_width: 8\n");
  CHECK(e.find("/tmp/navd-test-camera-") == 0);
}
