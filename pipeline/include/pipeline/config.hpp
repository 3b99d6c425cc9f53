// navd's configuration: read from YAML through cv::FileStorage, every key
// checked against a schema, so a typo or a bad value is an error that names
// the key and the file instead of a silent default.
#pragma once

#include <string>

#include "rt/result.hpp"

namespace pipeline {

struct LoopConfig {
  double rate_hz = 10.0;
  int cpu = -1;           // -1: any CPU
  int fifo_priority = 0;  // 0: normal scheduling
  int spin_us = 0;        // spin this long before each deadline instead of sleeping (see rt::PeriodicLoop)
};

struct CameraConfig {
  std::string source = "synthetic";  // synthetic | v4l2 | sequence | sim
  std::string device;                // v4l2 device, sequence directory/video, or sim socket
  std::string fourcc;                // v4l2 pixel format, e.g. YUYV or MJPG; empty: the driver's
  std::string format = "gray";       // gray | bgr: what lands in the frame pool
  int width = 640;
  int height = 480;
  double fps = 30.0;
  int pool_slots = 8;
  double stall_timeout_s = 1.0;
};

struct RobotConfig {
  std::string port;  // serial device or pty; empty = dry run, no robot
  int baud = 9600;
  double motion_timeout_s = 2.0;
  double max_trans_mps = 0.508;   // 20 in/s
  double max_steer_radps = 0.785; // 45 deg/s
  double max_turret_radps = 0.785;
  double command_stale_s = 0.5;   // servo stops when the tracking loop's command is older than this
};

struct NavdConfig {
  std::string file;  // where it came from, for messages
  CameraConfig camera;
  LoopConfig tracking{30.0, -1, 60};
  LoopConfig predictor{10.0, -1, 40};
  LoopConfig servo{20.0, -1, 70};
  RobotConfig robot;
  std::string control_socket = "/run/navd/control.sock";
  std::string log_level = "info";
  bool lock_memory = true;
};

// Loads and validates `path`. Errors read "<file>: key '<a.b>': <what>".
rt::Result<NavdConfig> load_config(const std::string& path);

// The configuration with every default: what navd runs with when no file is
// given (dry run: synthetic camera, no robot).
NavdConfig default_config();

}  // namespace pipeline
