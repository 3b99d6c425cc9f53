// HoldStillNavigator: see pipeline/navigator.hpp.
#include "pipeline/navigator.hpp"

#include <opencv2/imgproc.hpp>

#include <cstdio>

namespace pipeline {

OdometrySample odometry_sample(const fio::RobotState& r) {
  OdometrySample o;
  o.x_m = r.x_m;
  o.y_m = r.y_m;
  o.steer_rad = r.steer_rad;
  o.turret_rad = r.turret_rad;
  o.seq = r.seq;
  o.stamp_ns = r.stamp_ns;
  return o;
}

void Navigator::request(const ModeRequest& request, ModeReply& reply, int64_t) {
  reply.ok = request.kind == ModeRequest::Stop;  // stopping is always possible: nothing moves
  if (!reply.ok)
    std::snprintf(reply.reason, sizeof reply.reason,
                  "not available: this navd runs without a map (it can neither teach nor repeat)");
}

bool Navigator::poll(ModeReply&, int64_t) { return false; }

void Navigator::status(NavigatorStatus& out) const { out = NavigatorStatus{}; }

NavigatorOutput HoldStillNavigator::on_frame(const cv::Mat& frame, uint64_t frame_seq, const MarkerPredictions&,
                                             const OdometrySample&, int64_t) {
  NavigatorOutput out;
  out.command.hold = true;
  out.command.frame_seq = frame_seq;
  const cv::Mat* grey = &frame;
  if (frame.channels() == 3) {
    cv::cvtColor(frame, grey_, cv::COLOR_BGR2GRAY);
    grey = &grey_;
  }
  const cv::Moments m = cv::moments(*grey, false);
  if (m.m00 > 0) {
    out.points.count = 1;
    out.points.x[0] = static_cast<float>(m.m10 / m.m00);
    out.points.y[0] = static_cast<float>(m.m01 / m.m00);
  }
  out.points.frame_seq = frame_seq;
  return out;
}

}  // namespace pipeline
