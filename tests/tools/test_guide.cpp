// The simulated guide and the worlds' routes: every route is driven to its
// end in simulated time through SimLoop (the driver's limits, the robot's
// walls) without touching a wall, pressing MARK at each named place while
// standing on it, with markers in view nearly all the way; route errors in a
// world file name the file and the entry.
#include <doctest/doctest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <numbers>
#include <string>
#include <vector>

#include <unistd.h>

#include "guide.hpp"
#include "plan_plot.hpp"
#include "renderer.hpp"
#include "sim_loop.hpp"
#include "test_paths.hpp"
#include "truth_log.hpp"

namespace {

const std::string kWorlds = NAVD_SOURCE_DIR "/tools/nomad-sim/worlds/";

double wall_clearance(const sim::World& w, double x, double y) {
  double best = 1e9;
  for (const sim::Wall& wall : w.walls) {
    const cv::Point2d p(x, y), e = wall.b - wall.a;
    const double f = std::clamp((p - wall.a).dot(e) / e.dot(e), 0.0, 1.0);
    best = std::min(best, cv::norm(p - (wall.a + f * e)));
  }
  return best;
}

struct Drive {
  std::vector<std::string> marks;
  std::vector<cv::Point2d> mark_at;
  std::vector<double> mark_turret;
  bool done = false;
  double t = 0.0;
  double min_clearance = 1e9;
  uint64_t contacts = 0;
  bool within_limits = true;
  cv::Point2d end;
};

Drive drive(const sim::World& world, const sim::Route& route) {
  sim::SimLoopConfig c;
  c.camera_hz = 0;
  c.servo_hz = 10;
  c.robot.start_x_m = route.start_x;
  c.robot.start_y_m = route.start_y;
  c.robot.start_heading_rad = route.start_heading_rad;
  sim::SimLoop loop(world, pipeline::CameraModel{}, c);
  sim::Guide guide(route, c.driver);
  Drive d;
  while (!d.done && loop.t() < 900.0) {
    loop.step();
    const sim::Truth t = loop.truth().robot;
    d.min_clearance = std::min(d.min_clearance, wall_clearance(world, t.x_m, t.y_m));
    if (!loop.servo_tick()) continue;
    const sim::GuideCommand g = guide.update(t.x_m, t.y_m, t.steer_rad, t.turret_rad, loop.t());
    d.within_limits = d.within_limits && std::abs(g.trans_mps) <= c.driver.max_trans_mps &&
                      std::abs(g.steer_radps) <= c.driver.max_steer_radps &&
                      std::abs(g.turret_radps) <= c.driver.max_turret_radps;
    loop.command(g.trans_mps, g.steer_radps, g.turret_radps);
    if (!g.mark.empty()) {
      d.marks.emplace_back(g.mark);
      d.mark_at.emplace_back(t.x_m, t.y_m);
      d.mark_turret.push_back(t.turret_rad);
    }
    d.done = g.done;
  }
  d.t = loop.t();
  d.contacts = loop.contacts();
  d.end = {loop.truth().robot.x_m, loop.truth().robot.y_m};
  return d;
}

void check_route(const std::string& file, const std::string& name) {
  auto w = sim::load_world(kWorlds + file);
  REQUIRE_MESSAGE(w.ok(), (w.ok() ? std::string() : w.error().message));
  const sim::Route* route = w->route(name);
  REQUIRE(route);
  const Drive d = drive(*w, *route);
  INFO(file << " route " << name << ": " << d.t << " s simulated");
  CHECK(d.done);
  CHECK(d.contacts == 0);
  CHECK(d.within_limits);
  CHECK(d.min_clearance > 0.235 + 0.5);  // corridors are 2.4 m wide: the guide keeps to the middle
  std::vector<std::string> want;
  std::vector<const sim::RouteWaypoint*> places;
  for (const auto& wp : route->waypoints)
    if (!wp.mark.empty()) {
      want.push_back(wp.mark);
      places.push_back(&wp);
    }
  CHECK(d.marks == want);
  for (std::size_t i = 0; i < std::min(d.marks.size(), places.size()); ++i) {
    INFO("place " << d.marks[i]);
    CHECK(cv::norm(d.mark_at[i] - places[i]->at) < 0.03);  // standing on the place when MARK is pressed
  }
  CHECK(cv::norm(d.end - route->waypoints.back().at) < 0.03);
}

}  // namespace

TEST_CASE("guide: the corridor's route, to its end without touching a wall, MARKs at its places") {
  check_route("corridor.yaml", "main");
}

TEST_CASE("guide: l_corner's route round the 90-degree corner") { check_route("l_corner.yaml", "main"); }

TEST_CASE("guide: building_loop's loop comes back over its own start, and the shortcut through the middle") {
  check_route("building_loop.yaml", "loop");
  check_route("building_loop.yaml", "shortcut");
  auto w = sim::load_world(kWorlds + "building_loop.yaml");
  REQUIRE(w.ok());
  const sim::Route& loop = *w->route("loop");
  const sim::Route& shortcut = *w->route("shortcut");
  // The loop ends on its own first segment, heading as it started.
  const auto& end = loop.waypoints.back().at;
  CHECK(end.y == doctest::Approx(loop.start_y));
  CHECK(end.x > loop.start_x);
  CHECK(loop.waypoints[loop.waypoints.size() - 2].at == cv::Point2d(loop.start_x, loop.start_y));
  // The shortcut starts on the loop and ends on it, beyond where it left.
  CHECK(shortcut.start_y == doctest::Approx(0.0));
  CHECK(shortcut.waypoints.back().at.y == doctest::Approx(12.0));
}

TEST_CASE("guide: from a start off the line and turned away, it turns first and still stops on every place") {
  auto w = sim::load_world(kWorlds + "corridor.yaml");
  REQUIRE(w.ok());
  sim::Route r = *w->route("main");
  r.start_y = -0.3;
  r.start_heading_rad = -0.3;
  const Drive d = drive(*w, r);
  CHECK(d.done);
  CHECK(d.contacts == 0);
  REQUIRE(d.marks.size() == 3);
  for (std::size_t i = 0; i < 3; ++i) CHECK(std::abs(d.mark_at[i].y) < 0.03);
}

TEST_CASE("guide: the turret looks along the travel by default, or where a waypoint says") {
  auto w = sim::load_world(kWorlds + "l_corner.yaml");
  REQUIRE(w.ok());
  sim::Route r = *w->route("main");
  const Drive plain = drive(*w, r);
  REQUIRE(plain.mark_turret.size() == 4);
  CHECK(plain.mark_turret[0] == doctest::Approx(0.0).epsilon(0.02));               // first leg: east
  CHECK(plain.mark_turret[3] == doctest::Approx(std::numbers::pi / 2).epsilon(0.02));  // second leg: north
  r.waypoints[0].turret_rad = 0.5;  // looking 29 degrees left on the way to door-a
  const Drive turned = drive(*w, r);
  REQUIRE(turned.mark_turret.size() == 4);
  CHECK(turned.mark_turret[0] == doctest::Approx(0.5).epsilon(0.02));
  CHECK(turned.done);
}

TEST_CASE("guide: route errors in a world file name the file and the entry") {
  char dir[] = "/tmp/navd-guide-XXXXXX";
  REQUIRE(mkdtemp(dir));
  const std::string path = std::string(dir) + "/w.yaml";
  auto load = [&](const std::string& routes) {
    std::ofstream(path) << "%YAML:1.0\nwalls:\n"
                           "  - { name: north, from: [-1, 1.2], to: [20, 1.2] }\n"
                           "  - { name: south, from: [-1, -1.2], to: [20, -1.2] }\n"
                        << routes;
    auto w = sim::load_world(path);
    return w.ok() ? std::string() : w.error().message;
  };
  CHECK(load("routes:\n  - { name: a, waypoints: [[5, 0], [10, 0]] }\n").empty());
  const std::string into_wall = load("routes:\n  - { name: a, waypoints: [[5, 0], [10, 1.0]] }\n");
  CHECK(into_wall.find(path + ": routes[0].waypoints[1]") != std::string::npos);
  CHECK(into_wall.find("north") != std::string::npos);
  const std::string bad_mark = load("routes:\n  - { name: a, waypoints: [[5, 0]], marks: [{ name: x, waypoint: 3 }] }\n");
  CHECK(bad_mark.find(path + ": routes[0].marks[0].waypoint") != std::string::npos);
  const std::string no_name = load("routes:\n  - { waypoints: [[5, 0]] }\n");
  CHECK(no_name.find("routes[0]") != std::string::npos);
  CHECK(no_name.find("name") != std::string::npos);
  const std::string bad_point = load("routes:\n  - { name: a, waypoints: [[5, 0, 1]] }\n");
  CHECK(bad_point.find("routes[0].waypoints[0]") != std::string::npos);
  const std::string twice = load("routes:\n  - { name: a, waypoints: [[5, 0]] }\n  - { name: a, waypoints: [[6, 0]] }\n");
  CHECK(twice.find("routes[1].name") != std::string::npos);
  std::remove(path.c_str());
  rmdir(dir);
}

// Ground truth only (no rendering): a marker counts when all four corners
// project into the image unoccluded.
TEST_CASE("guide: markers stay in the camera's view along every route") {
  for (const auto& [file, name] : {std::pair{"corridor.yaml", "main"}, std::pair{"l_corner.yaml", "main"},
                                   std::pair{"building_loop.yaml", "loop"}, std::pair{"building_loop.yaml", "shortcut"}}) {
    auto w = sim::load_world(kWorlds + file);
    REQUIRE(w.ok());
    const sim::Route& route = *w->route(name);
    const pipeline::CameraModel camera;
    const sim::Renderer renderer(*w, camera);
    sim::SimLoopConfig c;
    c.camera_hz = 0;
    c.robot.start_x_m = route.start_x;
    c.robot.start_y_m = route.start_y;
    c.robot.start_heading_rad = route.start_heading_rad;
    sim::SimLoop loop(*w, camera, c);
    sim::Guide guide(route, c.driver);
    int ticks = 0, seen = 0, seen2 = 0, worst_gap = 0, gap = 0;
    while (!guide.done() && loop.t() < 900) {
      loop.step();
      const sim::SimTruth t = loop.truth();
      const sim::GuideCommand g = guide.update(t.robot.x_m, t.robot.y_m, t.robot.steer_rad, t.robot.turret_rad, loop.t());
      loop.command(g.trans_mps, g.steer_radps, g.turret_radps);
      int visible = 0;
      for (const sim::Overlay& o : w->overlays) {
        bool all = true;
        for (const auto& p : w->corners(o)) all = all && renderer.project(t.camera, p).has_value();
        visible += all;
      }
      ++ticks;
      seen += visible > 0;
      seen2 += visible > 1;
      gap = visible > 0 ? 0 : gap + 1;
      worst_gap = std::max(worst_gap, gap);
    }
    MESSAGE(std::string(file) << " " << std::string(name) << ": a marker wholly in view " << 100.0 * seen / ticks
                              << "% of the time, two " << 100.0 * seen2 / ticks << "%, longest without "
                              << worst_gap / c.servo_hz << " s");
    // l_corner's corner is the paper's hard case: standing at it, the
    // poster ahead is too near to be wholly in view while the turret turns.
    CHECK(seen >= 0.93 * ticks);
    CHECK(seen2 >= 0.6 * ticks);
    CHECK(worst_gap / c.servo_hz <= 3.5);
  }
}

TEST_CASE("nomad-sim --route --record: the guide's run recorded, MARK on the frames where it was pressed") {
  const std::string dir = "/tmp/navd-test-guide-record-" + std::to_string(getpid());
  std::filesystem::remove_all(dir);
  testutil::ChildProcess sim(testutil::bin("nomad-sim"), {"--world", kWorlds + "l_corner.yaml", "--route", "main",
                                                          "--record", dir, "--fps", "2", "--odom-noise", "0.01"});
  REQUIRE(sim.wait(30000) == 0);
  const auto poses = testutil::read_jsonl(dir + "/poses.jsonl");
  REQUIRE(poses.size() > 80);  // about 56 s simulated at 2 fps
  std::vector<std::string> marks;
  double last_t = -1;
  for (const auto& p : poses) {
    for (const char* key : {"frame", "file", "stamp_ns", "t", "x", "y", "steer", "turret", "camera_position", "R_wc",
                            "odom_x", "odom_y"})
      CHECK_MESSAGE(p.contains(key), "missing " << key << " in " << p.dump());
    CHECK(std::filesystem::exists(dir + "/" + p.at("file").get<std::string>()));
    CHECK(p.at("t").get<double>() > last_t);
    last_t = p.at("t").get<double>();
    if (p.contains("mark")) {
      marks.push_back(p.at("mark").get<std::string>());
      // Pressed standing on the place: the truth is at the waypoint, the
      // odometry (noisy) near it.
      const double x = p.at("x").get<double>(), y = p.at("y").get<double>();
      const std::map<std::string, cv::Point2d> places = {
          {"door-a", {4.0, 0.0}}, {"corner", {8.8, 0.0}}, {"door-b", {8.8, 5.0}}, {"far-end", {8.8, 10.5}}};
      REQUIRE(places.count(marks.back()));
      CHECK(cv::norm(cv::Point2d(x, y) - places.at(marks.back())) < 0.03);
      const double ox = p.at("odom_x").get<double>(), oy = p.at("odom_y").get<double>();
      CHECK(std::hypot(ox - x, oy - y) < 0.2);
    }
  }
  CHECK(marks == std::vector<std::string>{"door-a", "corner", "door-b", "far-end"});
  const auto& last = poses.back();
  CHECK(last.at("x").get<double>() == doctest::Approx(8.8).epsilon(0.01));
  CHECK(last.at("y").get<double>() == doctest::Approx(10.5).epsilon(0.01));
  // An unknown route is refused, naming the ones there are.
  testutil::ChildProcess bad(testutil::bin("nomad-sim"),
                             {"--world", kWorlds + "l_corner.yaml", "--route", "nowhere", "--record", dir + "-bad"});
  CHECK(bad.wait(10000) == 2);
  CHECK(bad.err().find("routes: main") != std::string::npos);
  std::filesystem::remove_all(dir);
  std::filesystem::remove_all(dir + "-bad");
}

TEST_CASE("plan: walls, places and a path where the floor coordinates say") {
  auto w = sim::load_world(kWorlds + "l_corner.yaml");
  REQUIRE(w.ok());
  const sim::Plan plan(*w, {});
  // The outer wall x = 10 (y -1.2 .. 12), a path up the second leg at x = 8.3.
  const sim::PlanPath path{{{8.3, 2.0}, {8.3, 9.0}}, cv::Scalar(0, 0, 255), 3, "test path"};
  const cv::Mat img = plan.draw({path});
  REQUIRE(img.type() == CV_8UC3);
  CHECK(img.cols == doctest::Approx((10.0 + 1.0 + 1.2) * 40).epsilon(0.01));  // x -1 .. 10 plus margins
  CHECK(img.rows == doctest::Approx((12.0 + 1.2 + 1.2) * 40).epsilon(0.01));  // y -1.2 .. 12 plus margins
  auto px = [&](cv::Point2d floor) {
    const cv::Point2d p = plan.pixel(floor);
    return img.at<cv::Vec3b>(static_cast<int>(std::lround(p.y)), static_cast<int>(std::lround(p.x)));
  };
  CHECK(px({10.0, 8.0})[1] < 100);                  // wall: dark
  CHECK(px({8.3, 5.5}) == cv::Vec3b(0, 0, 255));    // the path
  CHECK(px({9.4, 5.5}) == cv::Vec3b(255, 255, 255));  // open floor
  CHECK(plan.pixel({-1.0 - 0.6, 12.0 + 0.6}).x == doctest::Approx(0.0));
  CHECK(plan.pixel({-1.0 - 0.6, 12.0 + 0.6}).y == doctest::Approx(0.0));
}
