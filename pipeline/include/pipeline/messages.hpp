// What navd's threads say to each other. Every message carries the sequence
// number and timestamp of the data it was computed from, so a consumer can
// tell stale from fresh. Plain, fixed-size, trivially copyable: they travel
// through rt rings and latest-value buffers without allocation.
#pragma once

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

// predictor -> tracking loop (latest value): where the next markers should
// appear, with a 1-sigma search radius in pixels.
struct Prediction {
  static constexpr int kMax = 16;
  int count = 0;
  float x[kMax] = {};
  float y[kMax] = {};
  float sigma_px[kMax] = {};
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
