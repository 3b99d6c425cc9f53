// The daemon's threads, in process, dry (the servo dead-reckons): frames flow
// through the pool into the tracking loop, every loop cycles, and the fault
// policy is seen to stop a moving robot: a stale command, a stalled camera,
// an expired teleop deadman, a non-finite command, a thread that throws, a
// colour frame. A command navigator makes the robot move in the first place.
#include <doctest/doctest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <functional>
#include <limits>
#include <stdexcept>
#include <thread>

#include "daemon_config.hpp"
#include "pipeline/daemon.hpp"
#include "rt/clock.hpp"

namespace {

using namespace std::chrono_literals;


// Drives forward at `speed` on every frame; can be told to dawdle (its
// command then goes stale), to answer NaN, or to throw.
class CommandNavigator final : public pipeline::Navigator {
 public:
  std::atomic<double> speed{0.3};
  std::atomic<int> dawdle_ms{0};
  std::atomic<bool> nan{false};
  std::atomic<bool> fail{false};
  std::atomic<int> channels{0};

  pipeline::NavigatorOutput on_frame(const cv::Mat& frame, uint64_t seq, const pipeline::MarkerPredictions&,
                                     const pipeline::OdometrySample&, int64_t) override {
    channels = frame.channels();
    if (fail) throw std::runtime_error("navigator failure injected by the test");
    if (const int ms = dawdle_ms.exchange(0)) std::this_thread::sleep_for(std::chrono::milliseconds(ms));
    pipeline::NavigatorOutput out;
    out.command.hold = false;
    out.command.trans_mps = nan ? std::numeric_limits<double>::quiet_NaN() : speed.load();
    out.command.frame_seq = seq;
    return out;
  }
};

// A camera that can be made to go silent.
class SwitchableCamera final : public fio::CameraSource {
 public:
  explicit SwitchableCamera(rt::PixelFormat format) : inner_(fio::make_synthetic_source({160, 120, 50.0, format})) {}
  std::atomic<bool> silent{false};
  rt::Status open() override { return inner_->open(); }
  fio::GrabStatus grab(rt::FrameSlot& slot, int timeout_ms) override {
    if (silent) {
      std::this_thread::sleep_for(std::chrono::milliseconds(timeout_ms));
      return fio::GrabStatus::Timeout;
    }
    return inner_->grab(slot, timeout_ms);
  }
  std::string describe() const override { return "switchable " + inner_->describe(); }
  const std::string& last_error() const override { return inner_->last_error(); }

 private:
  std::unique_ptr<fio::CameraSource> inner_;
};

using testutil::eventually;

double odometry_x(pipeline::Daemon& d) { return d.status().servo.odometry.x_m; }

struct Rig {
  CommandNavigator* nav;
  SwitchableCamera* cam;
  std::unique_ptr<pipeline::Daemon> daemon;
  explicit Rig(pipeline::NavdConfig c = testutil::small_daemon_config(), rt::PixelFormat f = rt::PixelFormat::Gray8) {
    auto n = std::make_unique<CommandNavigator>();
    auto k = std::make_unique<SwitchableCamera>(f);
    nav = n.get();
    cam = k.get();
    c.camera.format = f == rt::PixelFormat::Bgr8 ? "bgr" : "gray";
    daemon = std::make_unique<pipeline::Daemon>(c, std::move(k), std::move(n));
    REQUIRE(daemon->start().ok());
  }
};

bool moving(const pipeline::DaemonStatus& s) { return s.servo.moving; }

}  // namespace

TEST_CASE("dry run: all four threads cycle and frames reach the tracking loop") {
  pipeline::Daemon d(testutil::small_daemon_config(), fio::make_synthetic_source({160, 120, 50.0}),
                     std::make_unique<pipeline::HoldStillNavigator>());
  REQUIRE(d.start().ok());
  // On a loaded machine a thread may take a moment to start: allow a few
  // supervision periods for every heartbeat to have moved once, then every
  // heartbeat must keep moving.
  // Ticks at the supervisor's own period: earlier ones are not judged.
  const auto period = std::chrono::nanoseconds(d.supervise_period_ns());
  bool all_started = false;
  for (int i = 0; i < 6 && !all_started; ++i) {
    std::this_thread::sleep_for(period);
    all_started = d.supervise().empty();
  }
  CHECK(all_started);
  std::this_thread::sleep_for(period);
  CHECK(d.supervise().empty());
  d.stop();
  const pipeline::DaemonStatus s = d.status();
  INFO(d.stats_table());
  CHECK(s.camera.frames > 0);
  CHECK(s.tracking.frames_used > 0);
  CHECK(s.servo.exchanges > 0);
  CHECK_FALSE(s.servo.moving);
  CHECK(s.state == "idle");
}

TEST_CASE("a command navigator moves the robot; a stale command stops it, and fresh commands move it again") {
  Rig rig;
  pipeline::Daemon& d = *rig.daemon;
  REQUIRE(eventually(d, moving, 3000ms));
  const double x0 = odometry_x(d);
  // Moving on, within a bound, not by a fixed time: on a loaded machine
  // the tracking loop itself can be late and its command held as stale.
  CHECK(eventually(d, [&](const auto& s) { return s.servo.odometry.x_m > x0 + 0.02; }, 3000ms));
  // The tracking loop stalls in its navigator for 1.2 s: its last command
  // ages past command_stale_s (0.5 s) and the servo stops.
  rig.nav->dawdle_ms = 1200;
  REQUIRE(eventually(d, [](const auto& s) { return (s.servo.holds & pipeline::kHoldNoCommand) != 0; }, 2000ms));
  const pipeline::DaemonStatus held = d.status();
  CHECK_FALSE(held.servo.moving);
  CHECK(held.servo.stale_commands > 0);
  const double x_held = held.servo.odometry.x_m;
  std::this_thread::sleep_for(200ms);
  // Dead-reckoned through the driver's slew: it decelerates no faster than
  // the acceleration limit would allow a real robot, but it does stop.
  CHECK(odometry_x(d) < x_held + 0.1);
  CHECK(eventually(d, moving, 3000ms));
  CHECK(d.status().state == "idle");  // a stale command holds; it does not latch
}

TEST_CASE("a stalled camera stops a moving robot until frames come back") {
  Rig rig;
  pipeline::Daemon& d = *rig.daemon;
  REQUIRE(eventually(d, moving, 3000ms));
  rig.cam->silent = true;
  REQUIRE(eventually(d, [](const auto& s) { return s.camera.stalled; }, 2000ms));
  CHECK(eventually(d, [](const auto& s) { return !s.servo.moving; }, 1000ms));
  rig.cam->silent = false;
  CHECK(eventually(d, [](const auto& s) { return !s.camera.stalled && s.servo.moving; }, 3000ms));
  CHECK(d.status().camera.stalls >= 1);
}

TEST_CASE("a non-finite command is refused and holds the robot; finite commands move it again") {
  Rig rig;
  pipeline::Daemon& d = *rig.daemon;
  REQUIRE(eventually(d, moving, 3000ms));
  rig.nav->nan = true;
  CHECK(eventually(d, [](const auto& s) { return (s.servo.holds & pipeline::kHoldBadCommand) != 0; }, 2000ms));
  CHECK_FALSE(d.status().servo.moving);
  CHECK(std::isfinite(odometry_x(d)));
  rig.nav->nan = false;
  CHECK(eventually(d, moving, 3000ms));
  CHECK(std::isfinite(odometry_x(d)));
}

TEST_CASE("a thread that throws is caught at its boundary: the stage fails visibly and the fault latches") {
  Rig rig;
  pipeline::Daemon& d = *rig.daemon;
  REQUIRE(eventually(d, moving, 3000ms));
  rig.nav->fail = true;
  REQUIRE(eventually(d, [](const auto& s) { return s.state == "fault"; }, 3000ms));
  const pipeline::DaemonStatus s = d.status();
  CHECK(s.servo.fault == pipeline::Fault::StageFailed);
  CHECK(std::string(s.servo.fault_reason).find("tracking") != std::string::npos);
  CHECK(s.tracking.failed);
  CHECK_FALSE(s.servo.moving);
  // A dead stage cannot be cleared: only a restart brings it back.
  CHECK(d.clear().find("refused") == 0);
  CHECK(d.drive(0.1, 0, 0).find("refused") == 0);
}

TEST_CASE("BGR frames reach the navigator as three-channel images, and the hold-still navigator takes them") {
  {
    Rig rig(testutil::small_daemon_config(), rt::PixelFormat::Bgr8);
    REQUIRE(eventually(*rig.daemon, moving, 3000ms));
    CHECK(rig.nav->channels == 3);
  }
  pipeline::NavdConfig c = testutil::small_daemon_config();
  c.camera.format = "bgr";
  pipeline::Daemon d(c, fio::make_synthetic_source({160, 120, 50.0, rt::PixelFormat::Bgr8}),
                     std::make_unique<pipeline::HoldStillNavigator>());
  REQUIRE(d.start().ok());
  CHECK(eventually(d, [](const auto& s) { return s.tracking.frames_used > 20; }, 3000ms));
  CHECK(d.status().state == "idle");
  CHECK_FALSE(d.status().tracking.failed);
}

TEST_CASE("teleop: a drive moves the robot, the 0.5 s deadman stops it, and bad drives are refused") {
  pipeline::Daemon d(testutil::small_daemon_config(), fio::make_synthetic_source({160, 120, 50.0}),
                     std::make_unique<pipeline::HoldStillNavigator>());
  REQUIRE(d.start().ok());
  CHECK(d.drive(0.3, 0.0, 0.0).empty());
  REQUIRE(eventually(d, [](const auto& s) { return s.servo.teleop && s.servo.moving; }, 1000ms));
  // Not renewed: within the deadman plus a servo period or two it stops.
  CHECK(eventually(d, [](const auto& s) { return !s.servo.teleop && !s.servo.moving; }, 1000ms));
  CHECK(d.status().servo.stale_commands >= 1);
  CHECK(d.drive(std::numeric_limits<double>::quiet_NaN(), 0, 0) == "drive: speeds must be finite numbers");
  CHECK(d.drive(5.0, 0, 0).find("beyond the limit") != std::string::npos);
  // Renewed every 0.2 s it keeps moving for longer than the deadman.
  for (int i = 0; i < 6; ++i) {
    CHECK(d.drive(0.2, 0.0, 0.0).empty());
    std::this_thread::sleep_for(200ms);
    if (i > 1) CHECK(d.status().servo.moving);
  }
  CHECK(d.stop_motion().empty());
  CHECK(eventually(d, [](const auto& s) { return !s.servo.moving; }, 500ms));
}

TEST_CASE("a real-time thread silent for longer than the motion timeout latches a stall fault") {
  pipeline::NavdConfig c = testutil::small_daemon_config();
  c.robot.link.motion_timeout_s = 1;
  Rig rig(c);
  pipeline::Daemon& d = *rig.daemon;
  REQUIRE(eventually(d, moving, 3000ms));
  rig.nav->dawdle_ms = 1600;  // the tracking loop stalls inside its navigator
  REQUIRE(eventually(d, [](const auto& s) { return s.state == "fault"; }, 3000ms));
  const pipeline::DaemonStatus s = d.status();
  CHECK(s.servo.fault == pipeline::Fault::Stall);
  CHECK(std::string(s.servo.fault_reason).find("the tracking thread made no progress") != std::string::npos);
  CHECK_FALSE(s.servo.moving);
  // Back to normal, the fault stays until the operator clears it.
  std::this_thread::sleep_for(800ms);
  CHECK(d.status().state == "fault");
  CHECK_FALSE(d.status().servo.moving);
  CHECK(d.clear().empty());
  CHECK(eventually(d, moving, 3000ms));
}

TEST_CASE("odometry history: a frame gets the odometry at its own stamp, between exchanges or a little after") {
  pipeline::OdometryHistory h;
  CHECK(h.empty());
  constexpr int64_t ms = 1'000'000;
  {
    // One exchange so far: its pose, at the frame's stamp.
    pipeline::OdometryHistory one;
    pipeline::OdometrySample s;
    s.x_m = 0.3;
    s.stamp_ns = 10 * ms;
    one.push(s);
    const auto later = one.at(30 * ms, 50 * ms);
    CHECK(later.x_m == doctest::Approx(0.3));
    CHECK(later.stamp_ns == 30 * ms);
  }
  for (int i = 0; i <= 2; ++i) {
    pipeline::OdometrySample s;
    s.x_m = 0.05 * i;
    s.turret_rad = 0.1 * i;
    s.seq = static_cast<uint64_t>(i + 1);
    s.stamp_ns = 50 * ms * i;
    h.push(s);
  }
  const auto between = h.at(75 * ms, 50 * ms);
  CHECK(between.x_m == doctest::Approx(0.075));
  CHECK(between.turret_rad == doctest::Approx(0.15));
  CHECK(between.seq == 3);
  CHECK(between.stamp_ns == 75 * ms);
  CHECK(h.at(50 * ms, 50 * ms).x_m == doctest::Approx(0.05));
  // After the last exchange: carried on at the last rate, at most max_ahead.
  CHECK(h.at(120 * ms, 50 * ms).x_m == doctest::Approx(0.12));
  CHECK(h.at(400 * ms, 50 * ms).x_m == doctest::Approx(0.15));
  CHECK(h.at(-10 * ms, 50 * ms).x_m == doctest::Approx(0.0));
  // The ring keeps the newest samples: a stamp older than those kept gets the oldest kept.
  for (int i = 3; i < 40; ++i) {
    pipeline::OdometrySample s;
    s.x_m = 0.05 * i;
    s.stamp_ns = 50 * ms * i;
    h.push(s);
  }
  CHECK(h.newest().x_m == doctest::Approx(1.95));
  CHECK(h.at(0, 50 * ms).x_m == doctest::Approx(0.05 * 24));
  CHECK(h.at(1625 * ms, 50 * ms).x_m == doctest::Approx(1.625));
}
