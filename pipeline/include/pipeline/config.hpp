// navd's configuration: read from YAML through cv::FileStorage, every key
// checked against a schema, so a typo or a bad value is an error that names
// the key and the file instead of a silent default.
#pragma once

#include <string>

#include "fio/input_device.hpp"
#include "fio/nomad_driver.hpp"
#include "rt/result.hpp"

namespace pipeline {

struct LoopConfig {
  double rate_hz = 10.0;  // servo: 0 = chosen from the baud rate and sensor mask (servo_rate_for)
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
  int cpu = -1;            // the capture thread's scheduling, as a loop's
  int fifo_priority = 50;
  // The camera's calibration (OpenCV layout plus the turret mount); empty:
  // the Nomad camera's nominal values.
  std::string calibration;
};

// The robot: the driver's own settings (one struct, read straight from
// robot.*) plus what the servo stage does with them.
struct RobotConfig {
  std::string port;  // serial device or pty; empty = dry run, no robot
  fio::DriverConfig link;         // baud, motion timeout, limits, reply timeout, sensor mask
  double command_stale_s = 0.5;   // servo stops when the tracking loop's command is older than this
  // No good exchange for this long: the link is lost (latched). The robot
  // coasts on its last command meanwhile, as it would on single losses.
  double link_lost_s = 1.5;
  bool sonar_hold = true;         // hold while the sonars see an obstacle within the stopping distance
  double obstacle_margin_m = 0.35;
  double obstacle_clear_s = 1.0;  // resume only after the way has been clear this long
};

// The map store and how teaching fills it.
struct MapConfig {
  std::string file = "/var/lib/navd/map.navmap";  // systemd's StateDirectory
};

struct TeachKeys {
  int appear_frames = 3;     // consecutive tracked frames before a marker appears
  int disappear_frames = 3;  // consecutive lost frames before it disappears
  // A proposed convergence at or above this score merges without the
  // operator's confirmation; negative: never (the default).
  double auto_confirm_score = -1.0;
};

// Marker search while teaching (search.*).
struct SearchKeys {
  // Rectangles are also found on colour edges (each side on the channel
  // stepping most), for colour signs with little grey contrast; such a
  // marker is tracked and re-found on colour.
  bool colour_rectangles = false;
};

// Operator input (input.*): the button box and the gamepad as evdev paths
// (/dev/input/by-id/...-event-kbd, ...-event-joystick), both read through
// one key map, so a button may sit on either. No path: no input is read.
struct InputConfig {
  std::string device;   // buttons: TEACH, MARK, REPEAT, STOP
  std::string gamepad;  // teleop while the deadman is held
  fio::InputMap map;    // key codes, axes with scale and deadzone
  bool enabled() const { return !device.empty() || !gamepad.empty(); }
};

// Repeating (repeat.*).
struct RepeatKeys {
  // The robot is held (blocked, for good) when its odometry strays further
  // than this from the taught trail (0: never). The default is the
  // Repeater's, 0.75, not less: at 7.5 Hz the base still drives 0.62 m off
  // on some repeats (repeater.hpp).
  double max_off_trail_m = 0.75;
  // A marker set found by a search for the next leg is refused when the
  // odometry (or the trail frame, once frame_gap_min_views views placed it)
  // puts its key scene further than this from the robot: marker
  // sets on a repeating texture look right from the wrong place. The
  // default is the Repeater's, 0.75: a handoff while moving naturally
  // begins up to 0.51 m short (repeater.hpp).
  double refind_max_apart_m = 0.75;
  // A repeat servoing with the robot still by its odometry (within 5 cm and
  // 1 degree of turret) and no key scene passed for this long fails
  // (RouteNavigatorConfig::no_progress_s, whose default it is: the
  // Repeater's max_blocked_s, over its goal settle).
  double no_progress_s = 30.0;
};

struct NavdConfig {
  std::string file;  // where it came from, for messages
  CameraConfig camera;
  MapConfig map;
  TeachKeys teach;
  RepeatKeys repeat;
  SearchKeys search;
  LoopConfig tracking{30.0, -1, 60};
  // At the tracking loop's rate: a slower predictor's answers are frames
  // old when a frame uses them, and handoffs after gaps fail (navd.yaml).
  LoopConfig predictor{30.0, -1, 40};
  LoopConfig servo{0.0, -1, 70};
  RobotConfig robot;
  std::string control_socket = "/run/navd/control.sock";
  std::string log_level = "info";
  bool lock_memory = true;
  InputConfig input;
};

// Loads and validates `path`. Errors read "<file>: key '<a.b>': <what>".
rt::Result<NavdConfig> load_config(const std::string& path);

// The configuration with every default: what navd runs with when no file is
// given (dry run: synthetic camera, no robot).
NavdConfig default_config();

// The servo rate for a line: the fastest of 20, 15, 10 or 5 Hz at which one
// exchange (fio::exchange_wire_seconds) fills at most 65% of the period, so
// a robot's processing time and one retry still fit.
double servo_rate_for(const fio::DriverConfig& link);
// The reply timeout for a line: the wire time plus 20 ms (or 30%, if more)
// for the robot to answer.
int reply_timeout_for(const fio::DriverConfig& link);

}  // namespace pipeline
