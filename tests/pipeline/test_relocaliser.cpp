// Relocalisation on rendered frames of the shipped corridor: a map of key
// scenes taken every 2 m down the corridor (markers found by MarkerSearch,
// point depths from the simulator's truth, as a teach run's odometry
// baseline would give them), then views near each key scene, moved a few
// centimetres and turned a degree or two: the nearest key scene is proposed
// and the offset (CONTRACTS.md, "Planar poses") matches the truth; views of
// places the map never saw propose nothing. navmap locate, run as the
// operator runs it, gives the same answers as JSON (CONTRACTS.md).
#include <doctest/doctest.h>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>

#include <unistd.h>

#include "pipeline/relocaliser.hpp"
#include "pipeline/teacher.hpp"
#include "map_store/map_file.hpp"
#include "renderer.hpp"
#include "test_paths.hpp"

namespace {

constexpr double kDeg = CV_PI / 180.0;

struct Rig {
  sim::World world;
  pipeline::CameraModel cam;
  std::unique_ptr<sim::Renderer> renderer;
  cv::Mat grey, bgr;

  explicit Rig(const std::string& world_name) {
    auto w = sim::load_world(std::string(NAVD_SOURCE_DIR) + "/tools/nomad-sim/worlds/" + world_name + ".yaml");
    REQUIRE(w.ok());
    world = std::move(*w);
    renderer = std::make_unique<sim::Renderer>(world, cam, 2);
  }
  sim::CameraPose pose(double x, double y, double heading) const { return sim::camera_pose(cam, x, y, heading); }
  void render(const sim::CameraPose& p) {
    bgr.create(cam.height, cam.width, CV_8UC3);
    renderer->render(p, bgr);
    cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);
  }
};

// A key scene of the view at `p`: MarkerSearch's markers, each point
// marker's depth along the optical axis and height above the camera from
// the renderer's truth (the camera is level: tilt 0).
mapstore::KeyScene key_scene_at(Rig& rig, const sim::CameraPose& p, uint32_t id, uint32_t& next_marker) {
  rig.render(p);
  pipeline::MarkerSearch search;
  search.set_calibration(rig.cam.K, rig.cam.dist, {rig.cam.width, rig.cam.height});
  mapstore::KeyScene k;
  k.id = id;
  k.sequence = 1;
  k.frame = {id * 10ull, id * 1.0, "key_" + std::to_string(id) + ".png"};
  k.reason = mapstore::Reason::Appeared;
  k.servoable = true;
  for (auto& m : search.search(rig.grey, rig.bgr)) {
    m.id = next_marker++;
    mapstore::Marker s = pipeline::to_stored(m);
    if (m.kind != pipeline::MarkerKind::Rectangle) {
      if (const auto w = rig.renderer->backproject(p, m.state.position)) {
        const cv::Vec3d pc = p.R_wc.t() * (cv::Vec3d(w->x, w->y, w->z) - p.position);
        s.depth = {true, static_cast<float>(pc[2]), 1e-4f, static_cast<float>(-pc[1]), 1e-4f};
      }
    }
    k.markers.push_back(std::move(s));
  }
  cv::Mat thumb;
  cv::resize(rig.grey, thumb, {64, 48}, 0, 0, cv::INTER_AREA);
  k.thumbnail = {64, 48, std::vector<uint8_t>(thumb.datastart, thumb.dataend), {}};  // stored raw
  return k;
}

// The view's camera in the key camera's frame (right, forward, yaw left).
cv::Vec3d truth_offset(const sim::CameraPose& key, double key_heading, const sim::CameraPose& view, double view_heading) {
  const cv::Vec3d d = key.R_wc.t() * (view.position - key.position);
  return {d[0], d[2], view_heading - key_heading};
}

struct CorridorMap {
  Rig rig{"corridor"};
  mapstore::Map map;
  std::vector<double> key_x;
  CorridorMap() {
    uint32_t next_marker = 1;
    for (uint32_t i = 0; i < 5; ++i) {
      key_x.push_back(1.0 + 2.0 * i);
      const auto k = key_scene_at(rig, rig.pose(key_x.back(), 0.0, 0.0), i + 1, next_marker);
      REQUIRE(map.add_key_scene(k, true, {}).empty());
    }
  }
};

}  // namespace

TEST_CASE("relocaliser: a view near a key scene proposes it, with the view's planar offset") {
  CorridorMap c;
  pipeline::Relocaliser reloc(c.map, c.rig.cam);
  struct Move {
    double forward, left, yaw_deg;
  };
  const Move moves[] = {{0.0, 0.0, 0.0}, {0.10, 0.05, 2.0}, {-0.10, -0.05, -1.5}, {0.05, -0.08, 1.0}, {0.15, 0.0, -2.5}};
  double worst_cm = 0.0, worst_deg = 0.0;
  std::vector<double> errors_cm;
  int located = 0, views = 0;
  for (std::size_t i = 0; i < c.key_x.size(); ++i) {
    const auto key_pose = c.rig.pose(c.key_x[i], 0.0, 0.0);
    for (const Move& m : moves) {
      const double heading = m.yaw_deg * kDeg;
      const auto view = c.rig.pose(c.key_x[i] + m.forward, m.left, heading);
      c.rig.render(view);
      const auto r = reloc.locate(c.rig.grey, c.rig.bgr);
      ++views;
      INFO("key scene " << i + 1 << ", view moved " << m.forward << " m forward, " << m.left << " m left, turned "
                        << m.yaw_deg << " deg");
      REQUIRE(r.key_scene.has_value());
      CHECK(*r.key_scene == i + 1);
      CHECK(r.score > 0.25f);
      REQUIRE(r.offset.has_value());
      REQUIRE(r.offset->method == "depth");
      REQUIRE(r.offset->right_m.has_value());
      const cv::Vec3d t = truth_offset(key_pose, 0.0, view, heading);
      const double err_cm = 100.0 * std::hypot(*r.offset->right_m - t[0], *r.offset->forward_m - t[1]);
      const double err_deg = std::abs(r.offset->yaw_rad - t[2]) / kDeg;
      INFO("offset (" << *r.offset->right_m << ", " << *r.offset->forward_m << ", " << r.offset->yaw_rad / kDeg
                      << " deg), truth (" << t[0] << ", " << t[1] << ", " << t[2] / kDeg << " deg), "
                      << r.offset->points << " points, rms " << r.offset->rms_px << " px");
      CHECK(err_cm < 3.0);
      CHECK(err_deg < 0.5);
      if (*r.key_scene == i + 1) ++located;
      errors_cm.push_back(err_cm);
      worst_cm = std::max(worst_cm, err_cm);
      worst_deg = std::max(worst_deg, err_deg);
    }
  }
  std::sort(errors_cm.begin(), errors_cm.end());
  MESSAGE(located << " of " << views << " views located; offset error median " << errors_cm[errors_cm.size() / 2]
                  << " cm, worst " << worst_cm << " cm, " << worst_deg << " deg");
}

TEST_CASE("relocaliser: without depths in the map, the offset is the yaw alone, from bearings, and says why") {
  CorridorMap c;
  for (auto& k : c.map.key_scenes)
    for (auto& m : k.markers) m.depth = {};
  pipeline::Relocaliser reloc(c.map, c.rig.cam);
  const auto key_pose = c.rig.pose(5.0, 0.0, 0.0);
  const auto view = c.rig.pose(5.0, 0.0, 3.0 * kDeg);
  c.rig.render(view);
  const auto r = reloc.locate(c.rig.grey, c.rig.bgr);
  REQUIRE(r.key_scene == std::optional<uint32_t>(3));
  REQUIRE(r.offset.has_value());
  CHECK(r.offset->method == "bearing");
  CHECK(!r.offset->right_m.has_value());
  CHECK(!r.offset->forward_m.has_value());
  CHECK(!r.offset->reason.empty());
  const cv::Vec3d t = truth_offset(key_pose, 0.0, view, 3.0 * kDeg);
  CHECK(std::abs(r.offset->yaw_rad - t[2]) < 0.3 * kDeg);
}

TEST_CASE("relocaliser: views of places the map never saw propose nothing") {
  CorridorMap c;
  pipeline::Relocaliser reloc(c.map, c.rig.cam);
  // Down the far half of the corridor, and back toward the start from it.
  const std::vector<std::array<double, 3>> elsewhere = {
      {14.0, 0.0, 0.0}, {17.0, 0.3, 0.1}, {12.0, 0.0, CV_PI}, {8.0, -0.4, 0.5 * CV_PI}, {4.0, 0.4, -0.5 * CV_PI}};
  for (const auto& [x, y, h] : elsewhere) {
    c.rig.render(c.rig.pose(x, y, h));
    const auto r = reloc.locate(c.rig.grey, c.rig.bgr);
    const std::string best = r.ranked.empty() ? std::string("no match")
                                              : "best key scene " + std::to_string(r.ranked.front().key_scene) +
                                                    ", score " + std::to_string(r.ranked.front().score) + ", " +
                                                    std::to_string(r.ranked.front().matched) + " of " +
                                                    std::to_string(r.ranked.front().markers) + " markers";
    INFO("view at (" << x << ", " << y << ") heading " << h / kDeg << " deg: " << best);
    CHECK(!r.key_scene.has_value());
    CHECK(!r.offset.has_value());
  }
  // An empty map proposes nothing either.
  const mapstore::Map empty;
  pipeline::Relocaliser none(empty, c.rig.cam);
  c.rig.render(c.rig.pose(1.0, 0.0, 0.0));
  CHECK(!none.locate(c.rig.grey, c.rig.bgr).key_scene.has_value());
}

TEST_CASE("navmap locate --json: each image's key scene, frame, score and offset; null where none is equivalent") {
  CorridorMap c;
  const auto dir = std::filesystem::temp_directory_path() / ("navd-locate-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string map_path = (dir / "corridor.navmap").string();
  REQUIRE(mapstore::write_snapshot(map_path, c.map).ok());
  // Near key scene 3 (x = 5 m): 0.1 m forward, 0.05 m left, turned 2 degrees; then elsewhere.
  const auto key_pose = c.rig.pose(5.0, 0.0, 0.0);
  const auto near = c.rig.pose(5.1, 0.05, 2.0 * kDeg);
  c.rig.render(near);
  const std::string near_png = (dir / "near.png").string(), far_png = (dir / "far.png").string();
  REQUIRE(cv::imwrite(near_png, c.rig.bgr));
  c.rig.render(c.rig.pose(14.0, 0.0, 0.0));
  REQUIRE(cv::imwrite(far_png, c.rig.bgr));
  const std::string camera = std::string(NAVD_SOURCE_DIR) + "/tools/nomad-sim/cameras/nomad-camera.yaml";

  testutil::ChildProcess p(testutil::bin("navmap"),
                           {"locate", map_path, "--camera", camera, "--images", near_png, far_png, "--json"});
  const int code = p.wait(30000);
  REQUIRE_MESSAGE(code == 0, p.err());
  const auto j = nlohmann::json::parse(p.out());
  REQUIRE(j["images"].size() == 2);
  const auto& a = j["images"][0];
  CHECK(a["path"] == near_png);
  CHECK(a["key_scene"] == 3);
  CHECK(a["frame"] == "key_3.png");
  CHECK(a["score"].get<double>() > 0.25);
  const cv::Vec3d t = truth_offset(key_pose, 0.0, near, 2.0 * kDeg);
  CHECK(std::abs(a["offset"]["right_m"].get<double>() - t[0]) < 0.03);
  CHECK(std::abs(a["offset"]["forward_m"].get<double>() - t[1]) < 0.03);
  CHECK(std::abs(a["offset"]["yaw_rad"].get<double>() - t[2]) < 0.5 * kDeg);
  CHECK(a["offset"]["method"] == "depth");
  CHECK(a["offset"]["sigma"]["right_m"].get<double>() > 0.0);
  const auto& b = j["images"][1];
  CHECK(b["path"] == far_png);
  CHECK(b["key_scene"].is_null());
  CHECK(b["frame"].is_null());
  CHECK(b["score"].is_null());
  CHECK(b["offset"].is_null());

  // The human form, and refusals naming what was wrong.
  testutil::ChildProcess h(testutil::bin("navmap"), {"locate", map_path, "--camera", camera, "--images", near_png});
  REQUIRE(h.wait(30000) == 0);
  CHECK(h.out().find("key scene 3 (key_3.png)") != std::string::npos);
  testutil::ChildProcess missing(testutil::bin("navmap"),
                                 {"locate", map_path, "--camera", camera, "--images", (dir / "none.png").string()});
  CHECK(missing.wait(30000) == 1);
  CHECK(missing.err().find("none.png") != std::string::npos);
  testutil::ChildProcess no_camera(testutil::bin("navmap"), {"locate", map_path, "--images", near_png});
  CHECK(no_camera.wait(30000) == 2);
  std::filesystem::remove_all(dir);
}
