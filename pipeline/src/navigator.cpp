// HoldStillNavigator: see pipeline/navigator.hpp.
#include "pipeline/navigator.hpp"

#include <opencv2/imgproc.hpp>

#include <cstdio>

namespace pipeline {

void Navigator::request(const ModeRequest& request, ModeReply& reply, int64_t) {
  reply.ok = request.kind == ModeRequest::Stop;  // stopping is always possible: nothing moves
  if (!reply.ok)
    std::snprintf(reply.reason, sizeof reply.reason,
                  "not available: this navd runs without a map (it can neither teach nor repeat)");
}

void Navigator::status(NavigatorStatus& out) const { out = NavigatorStatus{}; }

NavigatorOutput HoldStillNavigator::on_frame(const cv::Mat& frame, uint64_t frame_seq, const Prediction&,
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
