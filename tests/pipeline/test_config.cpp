// Configuration: the shipped navd.yaml loads; every kind of bad input is an
// error that names the key and the file.
#include <doctest/doctest.h>

#include <unistd.h>

#include <fstream>
#include <string>

#include "pipeline/config.hpp"
#include "pipeline/repeater.hpp"
#include "pipeline/route_navigator.hpp"

namespace {

std::string write_yaml(const std::string& body) {
  static int n = 0;
  const std::string path = "/tmp/navd-test-config-" + std::to_string(getpid()) + "-" + std::to_string(n++) + ".yaml";
  std::ofstream(path) << "%YAML:1.0\n" << body;
  return path;
}

std::string error_of(const std::string& body) {
  const std::string path = write_yaml(body);
  auto r = pipeline::load_config(path);
  unlink(path.c_str());
  return r.ok() ? std::string("(accepted)") : r.error().message;
}

// Loads a configuration that must be valid.
pipeline::NavdConfig loaded(const std::string& body) {
  const std::string path = write_yaml(body);
  auto r = pipeline::load_config(path);
  unlink(path.c_str());
  REQUIRE_MESSAGE(r.ok(), (r.ok() ? std::string() : r.error().message));
  return *r;
}

}  // namespace

TEST_CASE("the shipped systemd/navd.yaml is valid and matches the defaults") {
  auto r = pipeline::load_config(std::string(NAVD_SOURCE_DIR) + "/systemd/navd.yaml");
  REQUIRE_MESSAGE(r.ok(), (r.ok() ? std::string() : r.error().message));
  const auto d = pipeline::default_config();
  CHECK(r->camera.source == d.camera.source);
  CHECK(r->tracking.rate_hz == d.tracking.rate_hz);
  CHECK(r->servo.fifo_priority == d.servo.fifo_priority);
  CHECK(r->robot.link.baud == d.robot.link.baud);
  CHECK(r->robot.link.motion_timeout_s == d.robot.link.motion_timeout_s);
  CHECK(r->servo.rate_hz == d.servo.rate_hz);
  CHECK(r->robot.link.reply_timeout_ms == d.robot.link.reply_timeout_ms);
  CHECK(r->control_socket == d.control_socket);
  CHECK(r->repeat.max_off_trail_m == d.repeat.max_off_trail_m);
  CHECK(r->repeat.refind_max_apart_m == d.repeat.refind_max_apart_m);
  CHECK(r->repeat.no_progress_s == d.repeat.no_progress_s);
  CHECK(r->predictor.rate_hz == d.predictor.rate_hz);
}

TEST_CASE("values in range are read") {
  const std::string path = write_yaml("tracking:\n  rate_hz: 15.5\nrobot:\n  baud: 38400\nlock_memory: false\n");
  auto r = pipeline::load_config(path);
  unlink(path.c_str());
  REQUIRE(r.ok());
  CHECK(r->tracking.rate_hz == 15.5);
  CHECK(r->robot.link.baud == 38400);
  CHECK_FALSE(r->lock_memory);
}

TEST_CASE("errors name the key and the file") {
  const std::string path = write_yaml("tracking:\n  rte_hz: 10\n");
  auto r = pipeline::load_config(path);
  REQUIRE_FALSE(r.ok());
  CHECK(r.error().message == path + ": unknown key 'tracking.rte_hz'");
  unlink(path.c_str());

  CHECK(error_of("tracking:\n  rate_hz: fast\n").find("key 'tracking.rate_hz' must be a number, got string 'fast'") !=
        std::string::npos);
  CHECK(error_of("servo:\n  rate_hz: 0\n").find("key 'servo.rate_hz' must be in [0.1, 1000], got 0") !=
        std::string::npos);
  CHECK(error_of("robot:\n  baud: 9601\n").find("key 'robot.baud' must be 4800, 9600, 19200 or 38400, got 9601") !=
        std::string::npos);
  CHECK(error_of("camera:\n  source: webcam\n").find("key 'camera.source' must be one of synthetic, v4l2, sequence, "
                                                     "sim, got 'webcam'") != std::string::npos);
  CHECK(error_of("camera:\n  width: 64.5\n").find("key 'camera.width' must be an integer") != std::string::npos);
  CHECK(error_of("lock_memory: maybe\n").find("key 'lock_memory' must be true or false") != std::string::npos);
  CHECK(error_of("camera: 3\n").find("key 'camera' must be a section of keys, got integer") != std::string::npos);
  CHECK(error_of("robot: fast\n").find("key 'robot' must be a section of keys, got string 'fast'") !=
        std::string::npos);
  CHECK(error_of("bogus: 3\n").find("unknown key 'bogus'") != std::string::npos);
}

TEST_CASE("the motion timeout is whole seconds of at least 1: a fraction would switch the robot's own stop off") {
  CHECK(error_of("robot:\n  motion_timeout_s: 0.4\n")
            .find("key 'robot.motion_timeout_s' must be a whole number of seconds (conf_tm has no fractions), got "
                  "number 0.4") != std::string::npos);
  CHECK(error_of("robot:\n  motion_timeout_s: 0\n").find("key 'robot.motion_timeout_s' must be in [1, 255] seconds") !=
        std::string::npos);
  CHECK(loaded("robot:\n  motion_timeout_s: 2.0\n").robot.link.motion_timeout_s == 2);
  CHECK(loaded("robot:\n  motion_timeout_s: 3\n").robot.link.motion_timeout_s == 3);
}

TEST_CASE("the servo rate and reply timeout follow the baud rate and the state packet's sensors") {
  const auto d = pipeline::default_config();
  // 9600 baud with the sonars: one exchange is about 60 ms on the wire.
  CHECK(d.robot.link.baud == 9600);
  CHECK(d.robot.link.mask.sonar == 0xffff);
  const double wire = fio::exchange_wire_seconds(d.robot.link);
  CHECK(wire == doctest::Approx(0.0604).epsilon(0.02));
  CHECK(d.servo.rate_hz == 10.0);
  CHECK(wire <= 0.65 / d.servo.rate_hz);
  CHECK(d.robot.link.reply_timeout_ms > wire * 1000);
  CHECK(loaded("robot:\n  baud: 38400\n").servo.rate_hz == 20.0);
  CHECK(loaded("robot:\n  sonar_hold: false\n").servo.rate_hz == 10.0);
  CHECK(loaded("robot:\n  baud: 4800\n").servo.rate_hz == 5.0);
  CHECK(loaded("servo:\n  rate_hz: 12\nrobot:\n  baud: 9600\n").servo.rate_hz == 12.0);
  CHECK(loaded("robot:\n  reply_timeout_ms: 150\n").robot.link.reply_timeout_ms == 150);
  // A rate the line cannot carry is refused, naming both keys.
  const std::string e = error_of("servo:\n  rate_hz: 20\nrobot:\n  baud: 9600\n");
  CHECK(e.find("key 'servo.rate_hz' (20 Hz) is too fast for key 'robot.baud' (9600)") != std::string::npos);
  CHECK(error_of("robot:\n  reply_timeout_ms: 30\n").find("key 'robot.reply_timeout_ms' (30 ms) is shorter than one "
                                                           "exchange on the wire at key 'robot.baud'") !=
        std::string::npos);
}

TEST_CASE("unsafe combinations are refused with both keys named") {
  CHECK(error_of("robot:\n  command_stale_s: 10\n  motion_timeout_s: 2\n")
            .find("key 'robot.command_stale_s' (10 s) must be shorter than key 'robot.motion_timeout_s' (2 s)") !=
        std::string::npos);
  CHECK(error_of("robot:\n  link_lost_s: 3\n  motion_timeout_s: 2\n")
            .find("key 'robot.link_lost_s' (3 s) must be shorter than key 'robot.motion_timeout_s' (2 s)") !=
        std::string::npos);
  CHECK(error_of("robot:\n  link_lost_s: 0.1\n  reply_timeout_ms: 200\n")
            .find("key 'robot.reply_timeout_ms' (200 ms) must be shorter than key 'robot.link_lost_s' (0.1 s)") !=
        std::string::npos);
}

TEST_CASE("bad input the YAML reader would let through is refused, naming the file, the line and the key") {
  CHECK(error_of("camera:\n  width: 99999999999\n").find(":3: key 'camera.width': 99999999999 is out of range") !=
        std::string::npos);
  CHECK(error_of("camera:\n  width: 320\n  width: 640\n").find(":4: duplicate key 'camera.width'") !=
        std::string::npos);
  CHECK(error_of("camera:\n  width: 320\ncamera:\n  height: 240\n").find(":4: duplicate key 'camera'") !=
        std::string::npos);
  // The same key name in different sections is no duplicate.
  CHECK(error_of("tracking:\n  rate_hz: 30\npredictor:\n  rate_hz: 10\n") == "(accepted)");
  {
    // A trailing comment is a comment, not part of the value.
    const auto c = loaded("robot:\n  port: /dev/ttyS0 # the robot\ncamera:\n  device: \"a # b\"\n");
    CHECK(c.robot.port == "/dev/ttyS0");
    CHECK(c.camera.device == "a # b");
  }
  for (const std::string& body : {std::string(""), std::string("\n# only a comment\n")}) {
    const std::string path = "/tmp/navd-test-empty-" + std::to_string(getpid()) + ".yaml";
    std::ofstream(path) << body;
    auto r = pipeline::load_config(path);
    unlink(path.c_str());
    REQUIRE_FALSE(r.ok());
    CHECK(r.error().message == path + ": is empty (no keys)");
  }
  {
    const std::string path = "/tmp/navd-test-binary-" + std::to_string(getpid()) + ".yaml";
    std::ofstream(path, std::ios::binary) << std::string("\x7f" "ELF\x02\x01\x01\x00\x00", 9);
    auto r = pipeline::load_config(path);
    unlink(path.c_str());
    REQUIRE_FALSE(r.ok());
    CHECK(r.error().message == path + ": not a YAML text file (byte 0x7f at offset 0)");
  }
}

TEST_CASE("a missing or unparsable file is an error naming it") {
  auto missing = pipeline::load_config("/nonexistent/navd.yaml");
  REQUIRE_FALSE(missing.ok());
  CHECK(missing.error().message == "/nonexistent/navd.yaml: no such configuration file");
  const std::string path = write_yaml("tracking: [1, 2\n  rate_hz: {\n");
  auto bad = pipeline::load_config(path);
  REQUIRE_FALSE(bad.ok());
  CHECK(bad.error().message.rfind(path + ":", 0) == 0);
  unlink(path.c_str());
}

TEST_CASE("the map file and teaching keys are read, and bad values refused by name") {
  const auto c = loaded("map:\n  file: /tmp/x.navmap\nteach:\n  appear_frames: 5\n  auto_confirm_score: 0.9\n");
  CHECK(c.map.file == "/tmp/x.navmap");
  CHECK(c.teach.appear_frames == 5);
  CHECK(c.teach.disappear_frames == 3);
  CHECK(c.teach.auto_confirm_score == doctest::Approx(0.9));
  CHECK(loaded("teach:\n  auto_confirm_score: off\n").teach.auto_confirm_score < 0);
  CHECK(pipeline::default_config().teach.auto_confirm_score < 0);  // the operator confirms, by default
  CHECK(error_of("teach:\n  auto_confirm_score: 1.5\n").find("key 'teach.auto_confirm_score' must be a score") !=
        std::string::npos);
  CHECK(error_of("teach:\n  auto_confirm_score: maybe\n").find("key 'teach.auto_confirm_score'") != std::string::npos);
  CHECK(error_of("teach:\n  appear_frames: 0\n").find("key 'teach.appear_frames' must be in [1, 100]") !=
        std::string::npos);
  CHECK(error_of("map:\n  file: 3\n").find("key 'map.file' must be a string") != std::string::npos);
}

TEST_CASE("operator input: paths, key codes by number or name, axes; conflicts refused naming both keys") {
  const auto d = pipeline::default_config();
  CHECK_FALSE(d.input.enabled());  // no device configured: no input is read
  auto shipped = pipeline::load_config(std::string(NAVD_SOURCE_DIR) + "/systemd/navd.yaml");
  REQUIRE_MESSAGE(shipped.ok(), (shipped.ok() ? std::string() : shipped.error().message));
  CHECK(shipped->input.map.stop == d.input.map.stop);
  CHECK(shipped->input.map.deadman == d.input.map.deadman);
  CHECK(shipped->input.map.trans.code == d.input.map.trans.code);
  CHECK(shipped->input.map.turret.scale == d.input.map.turret.scale);

  const auto c = loaded(
      "input:\n  device: /dev/input/by-id/usb-box-event-kbd\n  keys:\n    stop: BTN_EAST\n    teach: 59\n"
      "    mark: none\n  axes:\n    steer:\n      code: ABS_RX\n      scale: 0.8\n      deadzone: 0.2\n"
      "    turret:\n      code: none\n      min: 0\n      max: 255\n");
  CHECK(c.input.enabled());
  CHECK(c.input.device == "/dev/input/by-id/usb-box-event-kbd");
  CHECK(c.input.map.stop == BTN_EAST);
  CHECK(c.input.map.teach == KEY_F1);
  CHECK(c.input.map.mark == -1);
  CHECK(c.input.map.steer.code == ABS_RX);
  CHECK(c.input.map.steer.scale == doctest::Approx(0.8));
  CHECK(c.input.map.steer.deadzone == doctest::Approx(0.2));
  CHECK(c.input.map.turret.code == -1);
  CHECK(c.input.map.turret.max == 255);

  CHECK(error_of("input:\n  keys:\n    stop: KEY_NOPE\n").find("key 'input.keys.stop' must be a code, a KEY_ or BTN_ name or none; 'KEY_NOPE' is not one navd knows") != std::string::npos);
  CHECK(error_of("input:\n  keys:\n    stop: ABS_X\n").find("key 'input.keys.stop'") != std::string::npos);
  CHECK(error_of("input:\n  keys:\n    teach: 2000\n").find("key 'input.keys.teach' must be a code in [0, 767]") != std::string::npos);
  CHECK(error_of("input:\n  axes:\n    trans:\n      code: KEY_T\n").find("key 'input.axes.trans.code'") != std::string::npos);
  CHECK(error_of("input:\n  axes:\n    trans:\n      scale: 2.0\n").find("key 'input.axes.trans.scale' must be in [-0.6, 0.6]") != std::string::npos);
  CHECK(error_of("input:\n  keys:\n    mark: KEY_SPACE\n").find("key 'input.keys.stop' has the same code (57) as key 'input.keys.mark'") != std::string::npos);
  CHECK(error_of("input:\n  axes:\n    turret:\n      code: ABS_Y\n").find("key 'input.axes.turret.code' has the same axis (1) as key 'input.axes.trans.code'") != std::string::npos);
  CHECK(error_of("input:\n  axes:\n    trans:\n      min: 5\n      max: 5\n").find("key 'input.axes.trans.min' (5) must be below key 'input.axes.trans.max' (5)") != std::string::npos);
  CHECK(error_of("input:\n  device: event3\n").find("key 'input.device' must be an absolute path") != std::string::npos);
  CHECK(error_of("input:\n  device: /dev/input/x\n  gamepad: /dev/input/x\n").find("key 'input.gamepad' names the same device as key 'input.device'") != std::string::npos);
  CHECK(error_of("input:\n  keys: 3\n").find("key 'input.keys' must be a section of keys") != std::string::npos);
}

TEST_CASE("repeat.max_off_trail_m is read and bounded, and its default is the Repeater's") {
  CHECK(pipeline::default_config().repeat.max_off_trail_m == pipeline::RepeatConfig{}.max_off_trail_m);
  CHECK(loaded("repeat:\n  max_off_trail_m: 0.5\n").repeat.max_off_trail_m == 0.5);
  CHECK(loaded("repeat:\n  max_off_trail_m: 0\n").repeat.max_off_trail_m == 0.0);
  CHECK(error_of("repeat:\n  max_off_trail_m: -0.1\n").find("key 'repeat.max_off_trail_m' must be in [0, 5], got -0.1") !=
        std::string::npos);
  CHECK(error_of("repeat:\n  max_off_trail_m: far\n").find("key 'repeat.max_off_trail_m' must be a number") !=
        std::string::npos);
}

TEST_CASE("repeat.refind_max_apart_m is read and bounded, and its default is the Repeater's") {
  CHECK(pipeline::default_config().repeat.refind_max_apart_m == pipeline::RepeatConfig{}.refind_max_apart_m);
  CHECK(loaded("repeat:\n  refind_max_apart_m: 1.5\n").repeat.refind_max_apart_m == 1.5);
  CHECK(error_of("repeat:\n  refind_max_apart_m: 0\n").find("key 'repeat.refind_max_apart_m' must be in [0.1, 10], got 0") !=
        std::string::npos);
  CHECK(error_of("repeat:\n  refind_max_apart_m: 11\n").find("key 'repeat.refind_max_apart_m' must be in [0.1, 10], got 11") !=
        std::string::npos);
  CHECK(error_of("repeat:\n  refind_max_apart_m: near\n").find("key 'repeat.refind_max_apart_m' must be a number") !=
        std::string::npos);
}

TEST_CASE("repeat.no_progress_s is read and bounded, and its default is the route navigator's") {
  CHECK(pipeline::default_config().repeat.no_progress_s == pipeline::RouteNavigatorConfig{}.no_progress_s);
  CHECK(loaded("repeat:\n  no_progress_s: 45\n").repeat.no_progress_s == 45.0);
  CHECK(error_of("repeat:\n  no_progress_s: 29\n").find("key 'repeat.no_progress_s' must be in [30, 600], got 29") !=
        std::string::npos);
  CHECK(error_of("repeat:\n  no_progress_s: 601\n").find("key 'repeat.no_progress_s' must be in [30, 600], got 601") !=
        std::string::npos);
  CHECK(error_of("repeat:\n  no_progress_s: forever\n").find("key 'repeat.no_progress_s' must be a number") !=
        std::string::npos);
}
