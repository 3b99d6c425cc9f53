// The closed loop in simulation, in process and deterministic: teach a
// world's route with the simulated guide (pipeline::Teacher fed by SimLoop's
// rendered frames and odometry, MARKs from the guide), then repeat to a named
// place with pipeline::Repeater from the route's start perturbed per seed,
// optionally with a person crossing the view and exposure drift. Scored
// against the true camera pose of the place's key scene while teaching.
// repeat_chain: every place in turn, each from where the last ended.
// Shared by `navbench repeat` and tests/pipeline/test_repeat.cpp.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <cstdio>
#include <map>
#include <string>
#include <vector>

#include "map_store/model.hpp"
#include "pipeline/camera_model.hpp"
#include "pipeline/map_edit_sink.hpp"
#include "pipeline/repeater.hpp"
#include "pipeline/teacher.hpp"
#include "world.hpp"

namespace navbench {

struct LoopConfig {
  pipeline::CameraModel camera;
  double camera_hz = 15.0;
  double servo_hz = 10.0;
  double odom_noise = 0.005;   // metres per sqrt(metre)
  double odom_slip = 0.003;
  double sensor_noise = 1.5;   // grey levels
  pipeline::TeacherConfig teacher;
  // Teach on grey frames only (no colour markers or colour-edge rectangles),
  // as navd does when its camera streams grey.
  bool teach_grey = false;
  pipeline::RepeatConfig repeat;
  // The predictor carries its last fix by odometry across gaps (LastFix);
  // off: predictions from tracked markers only, as before.
  bool odometry_prior = true;
  // How late the loop's inputs are, to make the in-process run as hard as
  // navd's threads: the Repeater gets the predictions made this many frames
  // earlier (1: the last frame's, navd's best case; its predictor thread
  // at 30 Hz against 15 fps gives 1-3), and each servo command reaches the
  // robot this long after the servo tick that sends it, on top of the wait
  // from its frame to that tick (navd's whole delay is about 100 ms: the
  // servo thread's period and the serial exchange).
  int prediction_age_frames = 1;
  double command_latency_s = 0.0;
  // When set, the time of every tracking-loop step (Teacher::step or
  // Repeater::step, one frame each) is appended, in milliseconds
  // (navbench step).
  std::vector<double>* step_ms = nullptr;
  // Likewise the step's CPU time on its own thread (CLOCK_THREAD_CPUTIME_ID):
  // what one core does, without the waits of a loaded machine.
  std::vector<double>* step_cpu_ms = nullptr;
  // Likewise each teaching step's stage times (set teacher.time_stages).
  std::vector<pipeline::TeachStageTimes>* teach_stages = nullptr;
  // When set, the traversal is logged here: every handoff as it happens and,
  // each `trace_period_s` of simulated time, the key scene servoed to, the
  // markers tracked, the pixel error and what the repeater is doing.
  std::FILE* trace = nullptr;
  double trace_period_s = 1.0;
};

// The true camera pose on the floor.
struct FloorPose {
  double x_m = 0.0, y_m = 0.0, heading_rad = 0.0;
};

struct Taught {
  mapstore::Map map;
  std::map<std::string, FloorPose> places;  // the true camera pose at each place's key scene
  std::vector<cv::Point2d> path;            // the true camera positions while teaching
  uint32_t start_key_scene = 0;
  // Where the robot stands when repeat_chain begins: the route's start, or
  // for a map taught elsewhere (navd's) where its teaching ended.
  double start_x_m = 0.0, start_y_m = 0.0, start_heading_rad = 0.0;
  double route_m = 0.0;
  double odometry_m = 0.0;  // driven while teaching, by the odometry
  double seconds = 0.0;
  std::string error;  // empty when the route was taught to its end
};

// `sink`, when given, receives the map builder's edits as made (navbench
// map's journal).
Taught teach_route(const sim::World& world, const sim::Route& route, const LoopConfig& config,
                   pipeline::MapEditSink* sink = nullptr);

// A map taught elsewhere (navd's, `map_path`) with the true robot poses of
// its MARKs (nomad-sim --marks-out's JSON lines: place, x, y, steer, turret):
// each place's truth is the camera pose at its mark, and repeat_chain starts
// at the last mark (where the guide ends teaching) from that place's key
// scene, as navd's first repeat after teaching does. `error` says what was
// wrong with either file.
Taught taught_elsewhere(const std::string& map_path, const std::string& marks_path, const sim::Route& route,
                        const LoopConfig& config);

struct Faults {
  bool occluder = false;        // a person crosses the view mid-traversal
  double exposure_drift = 0.0;  // fraction of gain swing
};

struct GoalRun {
  std::string place;
  bool reached = false;
  bool heading_only = false;  // arrived by turning only (RepeatStatus::heading_only): the error says how far off
  double err_cm = 0.0, err_deg = 0.0;
  int handoffs = 0, handoff_failures = 0, turret_corrections = 0;
  int predicted_finds = 0, unpredicted_finds = 0, rejected = 0, stuck = 0, anchors = 0, gaps_anchored = 0;  // RepeatStatus's
  int leg_replays = 0, sets_refused = 0;                                                          // ... too
  int frame_views = 0, frame_views_refused = 0;                                                    // ... too
  // Of those finds, the ones from a gap's end to the handoff that followed it.
  int predicted_after_gap = 0, unpredicted_after_gap = 0;
  // Frames whose predictions were the last fix carried by odometry, and
  // frames where every such window exceeded the search limit.
  int odometry_predictions = 0, odometry_refused = 0;
  // Each marker found where the previous frame's odometry-carried prediction
  // placed it: its distance from the prediction and the prediction's 1-sigma.
  std::vector<double> odometry_find_err_px, odometry_find_sigma_px;
  double blocked_s = 0.0;
  double seconds = 0.0;  // simulated, from the start to arrival or failure
  double max_off_trail_m = 0.0;  // RepeatStatus's: the most the odometry strayed from the taught trail
  std::string reason;
  std::vector<cv::Point2d> path;  // the true camera positions
  std::vector<pipeline::HandoffEvent> events;
};

// From the route's start, moved `side_m` to the left of its heading and
// turned by `heading_rad`.
GoalRun repeat_to(const sim::World& world, const sim::Route& route, const Taught& taught, const std::string& place,
                  const LoopConfig& config, double side_m, double heading_rad, const Faults& faults, uint64_t seed);

// As navd's demo repeats: from taught.start_*, a repeat to every place in
// the order marked, each from where the last came to rest, on one SimLoop
// (no perturbation, no faults; `seed` for the odometry and sensor noise). A
// goal reached by turning only leaves the wheels where they were for the
// next repeat. (The demo starts where teaching ended, on west_loop 3 m on:
// taught_elsewhere's start.)
std::vector<GoalRun> repeat_chain(const sim::World& world, const sim::Route& route, const Taught& taught,
                                  const LoopConfig& config, uint64_t seed);

// The perturbation of seed k: uniform in +-0.2 m sideways, +-5 degrees.
void perturbation(uint64_t seed, double& side_m, double& heading_rad);

// Half the shipped camera's resolution, intrinsics scaled: quick tests.
pipeline::CameraModel half_camera(pipeline::CameraModel full);

}  // namespace navbench
