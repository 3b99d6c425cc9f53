// The in-process closed loop: a World, its renderer, the Nomad 200 robot
// model with the world's walls (bumpers) and the camera's sensor effects,
// stepped on a fixed timeline of servo ticks and camera frames, so that a
// navigation run (teaching, repeat, a benchmark, the demo) reproduces
// exactly for a configuration and seed. Commands and odometry pass through
// the real protocol: the driver's shaping (clamps and slew), the vm
// encoding in the robot's units, the robot's state reply decoded and
// unwrapped as fio's driver does. Single-threaded; time is simulated.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <optional>
#include <vector>

#include "camera.hpp"
#include "fio/nomad_driver.hpp"
#include "fio/nomad_protocol.hpp"
#include "renderer.hpp"
#include "robot_model.hpp"
#include "sensor_effects.hpp"
#include "world.hpp"

namespace sim {

// A person walking across the view: a vertical panel (width x height,
// standing on the floor) that always faces the camera, walking in a straight
// line from `from` to `to` at speed_mps from start_s on; absent before it
// starts and once it arrives. Drawn only where it is nearer than the wall
// behind it.
struct Occluder {
  cv::Point2d from, to;
  double start_s = 0.0;
  double speed_mps = 1.2;
  double width_m = 0.5, height_m = 1.8;
  std::optional<cv::Point2d> position(double t) const;
};

struct SimLoopConfig {
  RobotModelConfig robot;       // start pose, odometry noise and slip, seed
  SensorEffectsConfig effects;  // sensor noise, blur, exposure drift, dropped frames (own seed)
  fio::DriverConfig driver;     // the limits and units every command passes through
  double camera_hz = 15.0;      // 0: no camera (guide-only runs, nothing is rendered)
  double servo_hz = 10.0;
  bool colour = false;          // also keep the BGR frame (grey() is then its conversion)
  int supersample = 1;
  std::vector<Occluder> occluders;
};

// Ground truth for scoring, never for navigation.
struct SimTruth {
  Truth robot;        // x, y, steer, turret (world frame), velocities, bumpers, odometry's belief
  CameraPose camera;  // the turret camera's pose at t
};

class SimLoop {
 public:
  // The start pose is config.robot's (copy the world's or a route's into it).
  // The world must outlive the loop.
  SimLoop(const World& world, const pipeline::CameraModel& camera, SimLoopConfig config);
  SimLoop(const SimLoop&) = delete;  // the shaper holds a reference into config_
  SimLoop& operator=(const SimLoop&) = delete;

  // A velocity command (m/s along the steering heading, rad/s steering,
  // rad/s turret), shaped as fio::NomadDriver::drive shapes it, encoded as
  // vm in 1/10 in and 1/10 deg, handled by the robot at t(); returns the
  // decoded state reply. Non-finite input stops the robot (st), as the
  // driver does. The command holds until the next one; the robot's motion
  // timeout (driver.motion_timeout_s) stops it if none comes.
  const fio::RobotState& command(double trans_mps, double steer_radps, double turret_radps);
  const fio::RobotState& stop();
  // A person from now on, e.g. placed where the robot is heading (its
  // start_s is on this loop's clock, like config.occluders').
  void add_occluder(const Occluder& o) { config_.occluders.push_back(o); }

  // Advances to the next event on the fixed timeline: a servo tick, a camera
  // frame, or both at once (tick k at k / servo_hz, frame k at k / camera_hz;
  // the first step lands on t = 0 with both). Odometry is refreshed from the
  // robot's state reply at every step.
  void step();
  // Steps until the next servo tick (frames on the way are rendered and lost
  // to the caller: for runs that only drive).
  void step_to_servo_tick();

  bool servo_tick() const { return servo_tick_; }  // this step is a servo tick: command now
  bool frame_ready() const { return frame_ready_; }  // a frame was rendered (and not dropped) this step
  const cv::Mat& grey() const { return grey_; }      // CV_8UC1, the latest frame
  const cv::Mat& bgr() const { return bgr_; }        // CV_8UC3 when config.colour, else empty
  uint64_t frame_seq() const { return frame_seq_; }  // 1, 2, ... per frame time; gaps are dropped frames
  int64_t frame_stamp_ns() const { return frame_stamp_ns_; }  // simulated time of the latest frame
  const SimTruth& frame_truth() const { return frame_truth_; }  // truth when the latest frame was taken

  const fio::RobotState& odometry() const { return state_; }  // what navd would see, SI, unwrapped
  SimTruth truth() const;
  double t() const { return static_cast<double>(t_ns_) * 1e-9; }
  int64_t t_ns() const { return t_ns_; }
  uint32_t bumpers() const { return state_.bumpers; }
  uint64_t contacts() const { return contacts_; }  // bumper closures since start (rising edges)
  uint64_t naks() const { return naks_; }
  uint64_t frames_rendered() const { return frames_rendered_; }

  const World& world() const { return world_; }
  const Renderer& renderer() const { return renderer_; }  // ground-truth projection
  const SimLoopConfig& config() const { return config_; }

 private:
  void exchange(const fio::nomad::Packet& command);
  void absorb(const fio::nomad::Packet& reply);
  void render_frame();
  void draw_occluder(const Occluder& o, cv::Point2d at, const CameraPose& pose, cv::Mat& frame);
  int64_t event_ns(uint64_t k, double hz) const;

  const World& world_;
  pipeline::CameraModel camera_;
  SimLoopConfig config_;
  RobotModel model_;
  Renderer renderer_;
  SensorEffects effects_;
  fio::CommandShaper shaper_;
  fio::nomad::Decoder robot_rx_, host_rx_;
  fio::StateAbsorber absorber_;
  fio::RobotState state_;
  uint32_t last_bumpers_ = 0;
  uint64_t contacts_ = 0, naks_ = 0, frames_rendered_ = 0;

  int64_t t_ns_ = 0;
  uint64_t servo_k_ = 0, frame_k_ = 0;
  bool servo_tick_ = false, frame_ready_ = false;

  cv::Mat frame_, grey_, bgr_;
  uint64_t frame_seq_ = 0;
  int64_t frame_stamp_ns_ = 0;
  SimTruth frame_truth_;
  std::vector<cv::Vec3f> rays_;  // per pixel, the undistorted ray (for occluders), built on first need
};

}  // namespace sim
