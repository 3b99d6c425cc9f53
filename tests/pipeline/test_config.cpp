// Configuration: the shipped navd.yaml loads; every kind of bad input is an
// error that names the key and the file.
#include <doctest/doctest.h>

#include <unistd.h>

#include <fstream>
#include <string>

#include "pipeline/config.hpp"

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

}  // namespace

TEST_CASE("the shipped systemd/navd.yaml is valid and matches the defaults") {
  auto r = pipeline::load_config(std::string(NAVD_SOURCE_DIR) + "/systemd/navd.yaml");
  REQUIRE_MESSAGE(r.ok(), r.error().message);
  const auto d = pipeline::default_config();
  CHECK(r->camera.source == d.camera.source);
  CHECK(r->tracking.rate_hz == d.tracking.rate_hz);
  CHECK(r->servo.fifo_priority == d.servo.fifo_priority);
  CHECK(r->robot.baud == d.robot.baud);
  CHECK(r->control_socket == d.control_socket);
}

TEST_CASE("values in range are read") {
  const std::string path = write_yaml("tracking:\n  rate_hz: 15.5\nrobot:\n  baud: 38400\nlock_memory: false\n");
  auto r = pipeline::load_config(path);
  unlink(path.c_str());
  REQUIRE(r.ok());
  CHECK(r->tracking.rate_hz == 15.5);
  CHECK(r->robot.baud == 38400);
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
  CHECK(error_of("camera: 3\n").find("unknown key 'camera'") != std::string::npos);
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
