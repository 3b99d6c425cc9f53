// The tracking loop's per-frame work, kept single-threaded and deterministic
// (time is passed in): given a frame, the latest prediction and odometry, it
// produces the velocity command and the tracked points. The marker trackers,
// scenes, map building and servoing plug in here, and the operator's
// requests (teach, mark, repeat, stop) reach it between frames.
#pragma once

#include <opencv2/core/mat.hpp>

#include <array>
#include <cstddef>
#include <optional>

#include "fio/nomad_driver.hpp"
#include "pipeline/camera_model.hpp"
#include "pipeline/messages.hpp"

namespace pipeline {

struct NavigatorOutput {
  VelocityCommand command;
  TrackedPoints points;
  PredictorInput predictor_input;  // key_scene 0: nothing for the predictor
};

// The robot's state as the navigator sees it: odometry with the state's own
// sequence number and stamp.
OdometrySample odometry_sample(const fio::RobotState& state);

// The last odometry samples, newest last, kept without allocation so that
// each camera frame is paired with the odometry at its own capture stamp.
// navd's odometry comes from the servo thread's exchanges (every 50-100 ms)
// while frames come at 15 fps on their own clock: the newest sample is up
// to a servo period and a frame's wait away from the frame, which at the
// guide's 30 degrees/s is 2-3 degrees (20-30 px) between a key scene's
// image and the turret angle it is taught with.
class OdometryHistory {
 public:
  void push(const OdometrySample& s);
  bool empty() const { return count_ == 0; }
  const OdometrySample& newest() const;
  // Linear between the two samples around `stamp_ns`; before the oldest,
  // the oldest; after the newest, carried on at the last two samples' rate
  // for at most `max_ahead_ns` (a frame taken after the last exchange). The
  // sample's seq is the newest one used; its stamp is `stamp_ns`.
  OdometrySample at(int64_t stamp_ns, int64_t max_ahead_ns) const;

 private:
  static constexpr std::size_t kSize = 16;
  const OdometrySample& back(std::size_t i) const;  // 0: the newest
  std::array<OdometrySample, kSize> ring_{};
  std::size_t next_ = 0, count_ = 0;
};

class Navigator {
 public:
  virtual ~Navigator() = default;
  virtual NavigatorOutput on_frame(const cv::Mat& frame, uint64_t frame_seq, const MarkerPredictions& prediction,
                                   const OdometrySample& odometry, int64_t now_ns) = 0;
  // An operator's request, on the tracking loop between frames: fill
  // `reply` (ok, or a one-line reason with the state left unchanged).
  // The default navigator can neither teach nor repeat.
  virtual void request(const ModeRequest& request, ModeReply& reply, int64_t now_ns);
  // The answer to a request left pending, once it is ready (true, and
  // `reply` filled); called on the tracking loop every cycle.
  virtual bool poll(ModeReply& reply, int64_t now_ns);
  // What it is doing, for status; called on the tracking loop after each
  // frame and request.
  virtual void status(NavigatorStatus& out) const;
  // The camera model the navigator's PredictorInput is in, for the
  // predictor thread; none: nothing to predict.
  virtual std::optional<CameraModel> camera_model() const { return std::nullopt; }
};

// Dry-run navigator: keeps the robot still and reports the brightness
// centroid as its single tracked point. Stands in until the marker trackers
// exist; it never commands motion. Takes grey or BGR frames.
class HoldStillNavigator final : public Navigator {
 public:
  NavigatorOutput on_frame(const cv::Mat& frame, uint64_t frame_seq, const MarkerPredictions& prediction,
                           const OdometrySample& odometry, int64_t now_ns) override;

 private:
  cv::Mat grey_;  // reused: no allocation per frame once warm
};

}  // namespace pipeline
