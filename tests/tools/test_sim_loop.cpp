// nomad-sim's in-process closed loop (SimLoop): the same configuration and
// seed give the same frames and truth; commands pass through the driver's
// clamps and the protocol's units; odometry noise is repeatable for a seed;
// walls close bumpers; a walking person hides the marker behind it and is
// itself hidden behind walls.
#include <doctest/doctest.h>

#include <cmath>
#include <cstdint>
#include <numbers>

#include "sim_loop.hpp"

namespace {

const std::string kWorlds = NAVD_SOURCE_DIR "/tools/nomad-sim/worlds/";

const sim::World& corridor() {
  static const sim::World w = [] {
    auto r = sim::load_world(kWorlds + "corridor.yaml");
    REQUIRE_MESSAGE(r.ok(), (r.ok() ? std::string() : r.error().message));
    return std::move(*r);
  }();
  return w;
}

struct Hash {
  uint64_t h = 1469598103934665603ull;  // FNV-1a
  void bytes(const void* p, std::size_t n) {
    const auto* b = static_cast<const uint8_t*>(p);
    for (std::size_t i = 0; i < n; ++i) h = (h ^ b[i]) * 1099511628211ull;
  }
  void real(double v) { bytes(&v, sizeof v); }
};

sim::SimLoopConfig noisy(uint64_t seed) {
  sim::SimLoopConfig c;
  c.robot.seed = seed;
  c.robot.odom_noise = 0.01;
  c.robot.odom_slip = 0.02;
  c.effects.seed = seed + 31;
  c.effects.noise_sigma = 2.0;
  c.effects.exposure_drift = 0.1;
  c.effects.drop_probability = 0.05;
  c.camera_hz = 15;
  c.servo_hz = 10;
  // The person crosses the corridor ahead of the robot at about t = 2 s.
  c.occluders.push_back({{3.0, -1.0}, {3.0, 1.0}, 1.2, 1.2});
  return c;
}

// A scripted drive: forward, a gentle weave, the turret swinging.
uint64_t run(const sim::SimLoopConfig& config, int ticks, uint64_t* frames = nullptr) {
  sim::SimLoop loop(corridor(), pipeline::CameraModel{}, config);
  Hash h;
  uint64_t n = 0;
  for (int i = 0; i < ticks; ++i) {
    loop.step();
    if (loop.servo_tick()) {
      const double s = std::sin(loop.t());
      loop.command(0.3, 0.2 * s, 0.3 * std::cos(loop.t()));
    }
    if (loop.frame_ready()) {
      ++n;
      const cv::Mat& g = loop.grey();
      h.bytes(g.data, g.total());
      h.real(static_cast<double>(loop.frame_seq()));
    }
    const sim::SimTruth t = loop.truth();
    for (double v : {t.robot.x_m, t.robot.y_m, t.robot.steer_rad, t.robot.turret_rad, t.camera.position[0],
                     loop.odometry().x_m, loop.odometry().y_m, loop.t()})
      h.real(v);
  }
  if (frames) *frames = n;
  return h.h;
}

}  // namespace

TEST_CASE("SimLoop: the same configuration and seed give the same frames and truth; another seed does not") {
  uint64_t frames = 0;
  const uint64_t a = run(noisy(5), 200, &frames);
  const uint64_t b = run(noisy(5), 200);
  CHECK(frames > 100);  // 200 events at 10 + 15 Hz (together every 0.2 s): 120 frames, 5% dropped
  CHECK(a == b);
  CHECK(run(noisy(6), 60) != run(noisy(5), 60));
}

TEST_CASE("SimLoop: the timeline interleaves servo ticks and camera frames at their rates") {
  sim::SimLoopConfig c;
  c.camera_hz = 30;
  c.servo_hz = 10;
  sim::SimLoop loop(corridor(), pipeline::CameraModel{}, c);
  int ticks = 0, frames = 0;
  loop.step();
  CHECK(loop.t() == 0.0);
  CHECK(loop.servo_tick());
  CHECK(loop.frame_ready());
  while (loop.t() < 0.999) {
    loop.step();
    ticks += loop.servo_tick();
    frames += loop.frame_ready();
  }
  CHECK(loop.t_ns() == 1'000'000'000);
  CHECK(ticks == 10);
  CHECK(frames == 30);
  CHECK(loop.frame_stamp_ns() == 1'000'000'000);
}

TEST_CASE("SimLoop: commands beyond the driver's limits are clamped as the driver clamps them, in protocol units") {
  sim::SimLoopConfig c;
  c.camera_hz = 0;  // nothing to see here
  c.servo_hz = 20;
  sim::SimLoop loop(corridor(), pipeline::CameraModel{}, c);
  double peak_v = 0, peak_steer = 0, peak_turret = 0;
  // Full ahead along the corridor first (the wheels still), then steering
  // and turret at once standing still, where neither can reach a wall.
  while (loop.t() < 5.0) {
    loop.step();
    if (loop.servo_tick()) loop.command(loop.t() < 2.0 ? 5.0 : 0.0, loop.t() < 2.0 ? 0.0 : 3.0, -3.0);
    const sim::Truth t = loop.truth().robot;
    peak_v = std::max(peak_v, std::abs(t.v_trans_mps));
    peak_steer = std::max(peak_steer, std::abs(t.v_steer_radps));
    peak_turret = std::max(peak_turret, std::abs(t.v_turret_radps));
  }
  // The driver's 0.508 m/s and 45 deg/s, not the robot's own 60 and 90 deg/s;
  // one wire unit (1/10 in/s, 1/10 deg/s) of rounding.
  CHECK(peak_v == doctest::Approx(c.driver.max_trans_mps).epsilon(0.006));
  CHECK(peak_steer == doctest::Approx(c.driver.max_steer_radps).epsilon(0.003));
  CHECK(peak_turret == doctest::Approx(c.driver.max_turret_radps).epsilon(0.003));
  CHECK(peak_steer < c.robot.max_steer_radps - 0.1);
  // The reply, decoded: tenths of an inch and of a degree, in SI.
  const sim::Truth t = loop.truth().robot;
  const fio::RobotState& s = loop.odometry();
  CHECK(std::abs(s.x_m - t.odom_x_m) <= 0.00254);
  CHECK(std::abs(s.y_m - t.odom_y_m) <= 0.00254);
  CHECK(std::abs(s.steer_rad - (t.steer_rad - c.robot.start_heading_rad)) <= std::numbers::pi / 1800);
  CHECK(std::abs(s.v_steer_radps - c.driver.max_steer_radps) <= std::numbers::pi / 1800);
  CHECK(loop.contacts() == 0);
  CHECK(loop.naks() == 0);
  // A non-finite command stops the robot, as the driver's refusal does.
  loop.command(std::nan(""), 0, 0);
  for (int i = 0; i < 40; ++i) loop.step();
  CHECK(std::abs(loop.truth().robot.v_trans_mps) < 1e-6);
}

TEST_CASE("SimLoop: odometry noise and slip are repeatable for a seed and differ across seeds") {
  auto drive = [](uint64_t seed, double noise) {
    sim::SimLoopConfig c;
    c.camera_hz = 0;
    c.robot.seed = seed;
    c.robot.odom_noise = noise;
    sim::SimLoop loop(corridor(), pipeline::CameraModel{}, c);
    while (loop.t() < 8.0) {
      loop.step();
      if (loop.servo_tick()) loop.command(0.4, 0.0, 0.0);
    }
    return std::pair{loop.odometry().x_m, loop.truth().robot.x_m};
  };
  const auto [odom_a, true_a] = drive(3, 0.02);
  const auto [odom_b, true_b] = drive(3, 0.02);
  const auto [odom_c, true_c] = drive(4, 0.02);
  const auto [odom_clean, true_clean] = drive(3, 0.0);
  CHECK(odom_a == odom_b);
  CHECK(true_a == true_b);
  CHECK(odom_a != odom_c);
  CHECK(true_a == true_c);  // noise is in the odometry only
  CHECK(std::abs(odom_clean - (true_clean - 0.0)) <= 0.00254);
  CHECK(std::abs(odom_a - true_a) > 0.00254);
}

TEST_CASE("SimLoop: driving into a wall closes a bumper and counts one contact") {
  sim::SimLoopConfig c;
  c.camera_hz = 0;
  c.robot.start_heading_rad = std::numbers::pi / 2;  // facing the north wall, 1.2 m away
  sim::SimLoop loop(corridor(), pipeline::CameraModel{}, c);
  while (loop.t() < 5.0) {
    loop.step();
    if (loop.servo_tick()) loop.command(0.3, 0.0, 0.0);
  }
  CHECK(loop.contacts() == 1);
  CHECK(loop.bumpers() != 0);
  CHECK(loop.truth().robot.y_m == doctest::Approx(1.2 - 0.235).epsilon(0.01));
}

TEST_CASE("SimLoop: a walking person hides the poster it passes in front of, and walls hide the person") {
  const sim::World& w = corridor();
  const sim::Overlay* poster = nullptr;
  for (const auto& o : w.overlays)
    if (o.name == "poster-building") poster = &o;
  REQUIRE(poster);
  const auto corners = w.corners(*poster);
  const cv::Point3d centre = (corners[0] + corners[2]) * 0.5;
  const sim::CameraPose pose = sim::camera_pose(pipeline::CameraModel{}, centre.x, -0.3, std::numbers::pi / 2);
  const auto px = sim::Renderer(w, pipeline::CameraModel{}).project(pose, centre);
  REQUIRE(px);
  const cv::Point at(static_cast<int>(std::lround(px->x)), static_cast<int>(std::lround(px->y)));
  // Walking along the corridor between robot and wall, in front of the poster at t = 2 s.
  const sim::Occluder person{{centre.x - 2.4, 0.6}, {centre.x + 3.0, 0.6}, 0.0, 1.2};
  auto at_time = [&](double t, std::vector<sim::Occluder> people) {
    sim::SimLoopConfig c;
    c.camera_hz = 10;
    c.robot.start_x_m = centre.x;
    c.robot.start_y_m = -0.3;
    c.robot.start_heading_rad = std::numbers::pi / 2;
    c.occluders = std::move(people);
    sim::SimLoop loop(w, pipeline::CameraModel{}, c);
    cv::Mat last;
    while (loop.t() < t - 1e-9) {
      loop.step();
      if (loop.frame_ready()) last = loop.grey().clone();
    }
    return last;
  };
  // Not started yet (it starts at 5 s): nothing drawn.
  CHECK(cv::norm(at_time(2.0, {{person.from, person.to, 5.0, 1.2}}), at_time(2.0, {}), cv::NORM_L1) == 0.0);
  const cv::Mat crossing = at_time(2.0, {person});
  {
    // The same person added while the loop runs.
    sim::SimLoopConfig c;
    c.camera_hz = 10;
    c.robot.start_x_m = centre.x;
    c.robot.start_y_m = -0.3;
    c.robot.start_heading_rad = std::numbers::pi / 2;
    sim::SimLoop loop(w, pipeline::CameraModel{}, c);
    cv::Mat last;
    while (loop.t() < 2.0 - 1e-9) {
      loop.step();
      if (loop.t() >= 1.0 && loop.config().occluders.empty()) loop.add_occluder(person);
      if (loop.frame_ready()) last = loop.grey().clone();
    }
    CHECK(cv::norm(last, crossing, cv::NORM_L1) == 0.0);
  }
  const cv::Mat reference = at_time(2.0, {});
  REQUIRE(!crossing.empty());
  // The poster's centre (z ~ 1.25 m) shows the person's jacket, not the poster.
  const int v = crossing.at<uchar>(at);
  CHECK(v != reference.at<uchar>(at));
  CHECK((v == 95 || v == 76));
  // A 0.5 m person at ~0.7 m covers a band of columns, not the whole frame.
  CHECK(crossing.at<uchar>(at.y, 5) == reference.at<uchar>(at.y, 5));
  CHECK(crossing.at<uchar>(at.y, crossing.cols - 5) == reference.at<uchar>(at.y, crossing.cols - 5));
  // The same walk beyond the north wall: never drawn.
  const cv::Mat beyond = at_time(2.0, {{{centre.x - 2.4, 1.8}, {centre.x + 3.0, 1.8}, 0.0, 1.2}});
  CHECK(cv::norm(beyond, reference, cv::NORM_L1) == 0.0);
}
