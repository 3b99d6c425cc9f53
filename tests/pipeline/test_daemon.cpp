// The daemon's threads run end to end on the synthetic camera: frames flow
// through the pool into the tracking loop, every loop cycles, the servo
// holds still, and stop() returns with every thread joined.
#include <doctest/doctest.h>

#include <chrono>
#include <thread>

#include "pipeline/daemon.hpp"

TEST_CASE("dry run: all four threads cycle and frames reach the tracking loop") {
  pipeline::NavdConfig c = pipeline::default_config();
  c.camera.width = 160;
  c.camera.height = 120;
  c.camera.fps = 50;
  c.tracking.rate_hz = 50;
  c.lock_memory = false;
  c.tracking.fifo_priority = c.predictor.fifo_priority = c.servo.fifo_priority = 0;
  pipeline::Daemon d(c, fio::make_synthetic_source({160, 120, 50.0}),
                     std::make_unique<pipeline::HoldStillNavigator>());
  REQUIRE(d.start().ok());
  // On a loaded machine a thread may take a moment to start: allow a few
  // supervision periods for every heartbeat to have moved once, then every
  // heartbeat must keep moving.
  bool all_started = false;
  for (int i = 0; i < 25 && !all_started; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    all_started = d.supervise().empty();
  }
  CHECK(all_started);
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  CHECK(d.supervise().empty());
  d.stop();
  const std::string table = d.stats_table();
  INFO(table);
  CHECK(table.find("tracking") != std::string::npos);
  CHECK(table.find("camera: 0 frames") == std::string::npos);
  CHECK(table.find("0 frames used") == std::string::npos);
  CHECK(table.find("servo: 0 exchanges") == std::string::npos);
}
