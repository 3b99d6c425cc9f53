// What navd's threads say to each other. Every message carries the sequence
// number and timestamp of the data it was computed from, so a consumer can
// tell stale from fresh. Plain, fixed-size, trivially copyable: they travel
// through rt rings and latest-value buffers without allocation.
#pragma once

#include <cstddef>
#include <cstdint>

namespace pipeline {

// camera thread -> tracking loop: frames travel as rt::FramePool handles
// (the pool's own ring); the slot's FrameMeta carries sequence and stamp.

// tracking loop -> servo thread (latest value): what to drive now.
struct VelocityCommand {
  double trans_mps = 0.0;
  double steer_radps = 0.0;
  double turret_radps = 0.0;
  bool hold = true;  // true: stop; the servo stops on any doubt
  uint64_t frame_seq = 0;
};

// tracking loop -> predictor (latest value): the tracked scene, reduced to
// what the predictor needs.
struct TrackedPoints {
  static constexpr int kMax = 16;
  int count = 0;
  float x[kMax] = {};
  float y[kMax] = {};
  uint64_t frame_seq = 0;
};

// tracking loop -> predictor (latest value): the key scene the view is
// servoed to, each of its markers' position there (level coordinates,
// CameraModel::level) with the map's depth and height, and where the view
// tracks it now, if it does. Everything the predictor needs: it looks
// nothing up in the map, which the tracking loop owns.
struct PredictorInput {
  static constexpr int kMax = 32;  // pipeline::kPredictMaxPoints
  uint32_t key_scene = 0;          // 0: nothing to predict
  int count = 0;
  uint32_t id[kMax] = {};
  float key_u[kMax] = {}, key_v[kMax] = {};
  bool depth_known[kMax] = {};
  float depth_m[kMax] = {}, depth_var[kMax] = {}, height_m[kMax] = {}, height_var[kMax] = {};
  bool seen[kMax] = {};
  float u[kMax] = {}, v[kMax] = {};
  uint64_t frame_seq = 0;
  // The robot's odometry at frame_seq (also across a gap, key_scene 0), by
  // which the predictor carries its last visual fix to a key scene none of
  // whose markers is tracked; and the key scene's taught pose in its
  // sequence's odometry (the robot's centre and the turret's heading).
  bool odometry_known = false;
  double odo_x_m = 0.0, odo_y_m = 0.0, odo_turret_rad = 0.0;
  uint32_t key_sequence = 0;  // 0: no taught pose
  double key_x_m = 0.0, key_y_m = 0.0, key_turret_rad = 0.0;
};

// predictor -> tracking loop (latest value): the view's offset from the key
// scene (CONTRACTS.md "Planar poses") by the markers tracked, and where each
// marker not tracked should appear, with a 1-sigma search radius in pixels.
struct MarkerPredictions {
  static constexpr int kMax = PredictorInput::kMax;
  uint32_t key_scene = 0;  // 0: none
  uint8_t failure = 0;     // pipeline::PredictFailure of the offset; 0: located
  int used_points = 0;     // markers the offset rests on
  // The offset is the last visual fix carried by the odometry (no two
  // markers tracked): predict_markers publishes only the markers whose
  // window fits the search limit, and says how many it refused.
  bool by_odometry = false;
  int refused_wide = 0;
  float right_m = 0.0f, forward_m = 0.0f, yaw_rad = 0.0f;
  int count = 0;
  uint32_t id[kMax] = {};
  float x[kMax] = {}, y[kMax] = {}, sigma_px[kMax] = {};
  uint64_t based_on_frame_seq = 0;
};

// servo thread -> tracking loop (ring): the robot's odometry, unwrapped, SI.
struct OdometrySample {
  double x_m = 0.0;
  double y_m = 0.0;
  double steer_rad = 0.0;
  double turret_rad = 0.0;
  uint64_t seq = 0;
  int64_t stamp_ns = 0;
};

}  // namespace pipeline

namespace pipeline {

inline constexpr std::size_t kNameChars = 64;  // place names (control::kMaxNameBytes)

// control thread -> tracking loop (ring): what the operator asks of the
// navigator. The tracking loop answers each with a ModeReply.
struct ModeRequest {
  // Where: relocalise against the map (a proposal the operator confirms
  // with JunctionAccept).
  enum Kind : uint8_t { TeachStart, TeachStop, Mark, JunctionAccept, JunctionReject, Repeat, Stop, Where };
  Kind kind = Stop;
  char name[kNameChars + 1] = {};  // Mark: the place (empty: place-N); Repeat: the goal (empty: the last route's end)
  char reason[96] = {};            // Stop: why (operator, fault ...), for the log and status
  uint64_t ticket = 0;
  // rt::now_ns() after which the asker no longer waits: an answer worked
  // out later is discarded, never applied (0: no limit).
  int64_t deadline_ns = 0;
};

// tracking loop -> control thread (latest value): the answer to one request.
struct ModeReply {
  uint64_t ticket = 0;
  bool ok = false;
  // The navigator works the answer out off the tracking loop; it comes later
  // from Navigator::poll, with the same ticket.
  bool pending = false;
  char reason[160] = {};  // refused: why, one line
  // Where: the proposed key scene (0: none equivalent), its score and the
  // view's planar offset from it (CONTRACTS.md "Planar poses"; NaN where
  // the depths did not make it observable).
  uint32_t key_scene = 0;
  float score = 0.0f;
  double right_m = 0.0, forward_m = 0.0, yaw_rad = 0.0;
};

// tracking loop -> control thread (latest value): what the navigator is doing.
struct NavigatorStatus {
  enum Mode : uint8_t { Idle, Teach, Repeat, Blocked } mode = Idle;
  bool has_map = false;
  uint32_t key_scenes = 0;  // in the map
  uint32_t durable_key_scenes = 0;
  // The map's templates and thumbnails are still being decoded after the
  // open (a big map): teach start, repeat and where wait for it.
  bool map_loading = false;
  uint32_t decoded_key_scenes = 0;  // while loading: how many so far
  uint32_t current_key_scene = 0;  // 0: none
  char place[kNameChars + 1] = {};  // the last place marked or reached
  char goal[kNameChars + 1] = {};   // repeat's goal
  bool proposal = false;            // a convergence waits for the operator
  uint32_t proposal_key_scene = 0;
  float proposal_score = 0.0f;
  int markers = 0;  // tracked now
  bool servoable = false;
  char note[160] = {};  // the last transition and its reason
  char recovery[160] = {};  // what opening the map recovered at start-up (a torn tail, an interrupted teach)
  uint64_t transitions = 0;
  uint64_t frame_seq = 0;
  // The predictor thread's latest word on the key scene servoed to (0: none).
  uint32_t prediction_key_scene = 0;
  uint8_t prediction_failure = 0;  // PredictFailure; 0: located
  int predicted = 0;               // markers not tracked, predicted
  float prediction_sigma_px = 0.0f;  // the largest 1-sigma radius among them
  float prediction_right_m = 0.0f, prediction_forward_m = 0.0f, prediction_yaw_rad = 0.0f;
};

}  // namespace pipeline
