// HoldStillNavigator: see pipeline/navigator.hpp.
#include "pipeline/navigator.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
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

void OdometryHistory::push(const OdometrySample& s) {
  ring_[next_] = s;
  next_ = (next_ + 1) % kSize;
  count_ = std::min(count_ + 1, kSize);
}

const OdometrySample& OdometryHistory::back(std::size_t i) const { return ring_[(next_ + kSize - 1 - i) % kSize]; }

const OdometrySample& OdometryHistory::newest() const { return back(0); }

OdometrySample OdometryHistory::at(int64_t stamp_ns, int64_t max_ahead_ns) const {
  if (count_ == 0) return {};
  auto blend = [stamp_ns](const OdometrySample& a, const OdometrySample& b, int64_t until_ns) {
    const double span = static_cast<double>(b.stamp_ns - a.stamp_ns);
    const double f = span > 0 ? static_cast<double>(std::min(stamp_ns, until_ns) - a.stamp_ns) / span : 1.0;
    OdometrySample o = b;
    o.x_m = a.x_m + f * (b.x_m - a.x_m);
    o.y_m = a.y_m + f * (b.y_m - a.y_m);
    o.steer_rad = a.steer_rad + f * (b.steer_rad - a.steer_rad);
    o.turret_rad = a.turret_rad + f * (b.turret_rad - a.turret_rad);
    o.stamp_ns = stamp_ns;
    return o;
  };
  const OdometrySample& last = back(0);
  if (stamp_ns >= last.stamp_ns) {
    if (count_ < 2) return blend(last, last, stamp_ns);
    return blend(back(1), last, last.stamp_ns + max_ahead_ns);
  }
  for (std::size_t i = 1; i < count_; ++i)
    if (back(i).stamp_ns <= stamp_ns) return blend(back(i), back(i - 1), stamp_ns);
  OdometrySample o = back(count_ - 1);
  o.stamp_ns = stamp_ns;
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
