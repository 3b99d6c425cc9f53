// SimLoop: see sim_loop.hpp.
#include "sim_loop.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

namespace sim {
namespace {

namespace nomad = fio::nomad;

constexpr double kTenthInchPerMeter = 1.0 / 0.00254;
constexpr double kTenthDegPerRad = 1800.0 / std::numbers::pi;
// The shaper reads a zero stamp as "no command yet": simulated time starts
// one second into its clock so that t = 0 is an ordinary stamp.
constexpr int64_t kShaperEpochNs = 1'000'000'000;

// As fio's driver: bounded to the protocol's 16-bit range, then rounded.
int to_wire(double v) { return static_cast<int>(std::lround(std::clamp(v, -32767.0, 32767.0))); }

}  // namespace

std::optional<cv::Point2d> Occluder::position(double t) const {
  const double length = std::hypot(to.x - from.x, to.y - from.y);
  const double walked = (t - start_s) * speed_mps;
  if (t < start_s || walked > length || speed_mps <= 0.0) return std::nullopt;
  const double f = length > 0.0 ? walked / length : 0.0;
  return from + f * (to - from);
}

SimLoop::SimLoop(const World& world, const pipeline::CameraModel& camera, SimLoopConfig config)
    : world_(world),
      camera_(camera),
      config_(std::move(config)),
      model_(config_.robot),
      renderer_(world, camera_, config_.supersample),
      effects_(config_.effects),
      shaper_(config_.driver) {
  std::vector<RobotModel::Segment> walls;
  for (const Wall& w : world.walls) walls.push_back({w.a.x, w.a.y, w.b.x, w.b.y});
  model_.set_walls(std::move(walls));
  // The driver's connect handshake, byte for byte: sensor mask, motion
  // timeout, accelerations.
  const fio::DriverConfig& d = config_.driver;
  exchange(nomad::ct(d.mask));
  exchange(nomad::conf_tm(static_cast<uint8_t>(std::clamp(d.motion_timeout_s, 1, 255))));
  exchange(nomad::ac(static_cast<unsigned>(to_wire(d.max_trans_accel * kTenthInchPerMeter)),
                     static_cast<unsigned>(to_wire(d.max_steer_accel * kTenthDegPerRad)),
                     static_cast<unsigned>(to_wire(d.max_turret_accel * kTenthDegPerRad))));
  const int type = config_.colour ? CV_8UC3 : CV_8UC1;
  if (config_.camera_hz > 0) {
    frame_.create(camera_.height, camera_.width, type);
    grey_.create(camera_.height, camera_.width, CV_8UC1);
    if (config_.colour) bgr_.create(camera_.height, camera_.width, CV_8UC3);
  }
  frame_truth_ = truth();
}

int64_t SimLoop::event_ns(uint64_t k, double hz) const {
  return static_cast<int64_t>(std::llround(static_cast<double>(k) * 1e9 / hz));
}

void SimLoop::exchange(const nomad::Packet& command) {
  uint8_t wire[nomad::kMaxFrame];
  // Host to robot.
  std::size_t n = nomad::encode(command, wire);
  nomad::Packet received;
  bool have = false;
  robot_rx_.feed(
      wire, n,
      [&](const nomad::Packet& p) {
        received = p;
        have = true;
      },
      [](nomad::Reject, std::size_t) {});
  if (!have) return;
  const Action act = model_.handle(received, t());
  if (act.nak) {
    ++naks_;
    return;
  }
  // Robot to host: the state reply, as the driver decodes it.
  n = nomad::encode(model_.reply(received.type), wire);
  host_rx_.feed(wire, n, [&](const nomad::Packet& p) { absorb(p); }, [](nomad::Reject, std::size_t) {});
}

void SimLoop::absorb(const nomad::Packet& reply) {
  nomad::State raw = state_.raw;
  if (!nomad::decode_state(reply.payload.data(), reply.size, config_.driver.mask, raw)) return;
  absorber_.absorb(raw, t_ns_, state_);
}

const fio::RobotState& SimLoop::command(double trans_mps, double steer_radps, double turret_radps) {
  if (!std::isfinite(trans_mps) || !std::isfinite(steer_radps) || !std::isfinite(turret_radps)) return stop();
  const fio::Velocity& v = shaper_.shape({trans_mps, steer_radps, turret_radps}, t_ns_ + kShaperEpochNs);
  exchange(nomad::vm(to_wire(v.trans_mps * kTenthInchPerMeter), to_wire(v.steer_radps * kTenthDegPerRad),
                     to_wire(v.turret_radps * kTenthDegPerRad)));
  return state_;
}

const fio::RobotState& SimLoop::stop() {
  shaper_.reset();
  exchange(nomad::st());
  return state_;
}

void SimLoop::step() {
  const int64_t next_servo = event_ns(servo_k_, config_.servo_hz);
  const int64_t next_frame =
      config_.camera_hz > 0 ? event_ns(frame_k_, config_.camera_hz) : std::numeric_limits<int64_t>::max();
  t_ns_ = std::min(next_servo, next_frame);
  model_.step_to(t());
  servo_tick_ = t_ns_ == next_servo;
  if (servo_tick_) ++servo_k_;
  const uint32_t bumpers = model_.bumpers();
  if (bumpers != 0 && last_bumpers_ == 0) ++contacts_;
  last_bumpers_ = bumpers;
  // Odometry as a state reply read off the wire (no command: the motion
  // timeout still counts from the last real one).
  uint8_t wire[nomad::kMaxFrame];
  const std::size_t n = nomad::encode(model_.reply(nomad::kGs), wire);
  host_rx_.feed(wire, n, [&](const nomad::Packet& p) { absorb(p); }, [](nomad::Reject, std::size_t) {});
  frame_ready_ = false;
  if (t_ns_ == next_frame) {
    ++frame_k_;
    render_frame();
  }
}

void SimLoop::step_to_servo_tick() {
  do step();
  while (!servo_tick_);
}

SimTruth SimLoop::truth() const {
  const Truth tr = model_.truth();
  return {tr, camera_pose(camera_, tr.x_m, tr.y_m, tr.turret_rad)};
}

void SimLoop::render_frame() {
  const SimTruth now = truth();
  const CameraPose& pose = now.camera;
  renderer_.render(pose, frame_);
  for (const Occluder& o : config_.occluders)
    if (const auto at = o.position(t())) draw_occluder(o, *at, pose, frame_);
  ++frame_seq_;
  ++frames_rendered_;
  if (!effects_.apply(frame_, t())) return;  // dropped: the sequence number shows the gap
  if (config_.colour) {
    frame_.copyTo(bgr_);
    cv::cvtColor(bgr_, grey_, cv::COLOR_BGR2GRAY);
  } else {
    frame_.copyTo(grey_);
  }
  frame_truth_ = now;
  frame_stamp_ns_ = t_ns_;
  frame_ready_ = true;
}

void SimLoop::draw_occluder(const Occluder& o, cv::Point2d at, const CameraPose& pose, cv::Mat& frame) {
  const cv::Vec3d& c = pose.position;
  cv::Point2d normal(c[0] - at.x, c[1] - at.y);  // the panel faces the camera
  const double dist = std::hypot(normal.x, normal.y);
  if (dist < 0.05) return;
  normal /= dist;
  const cv::Point2d along(-normal.y, normal.x);
  const double half = o.width_m / 2;
  const int w = frame.cols, h = frame.rows;
  // The panel's image extent from points along its outline (distortion
  // bends its edges); a panel partly behind the camera gets the whole image.
  int x0 = w, y0 = h, x1 = -1, y1 = -1;
  bool behind = false;
  constexpr int kSamples = 8;
  for (int i = 0; i <= kSamples && !behind; ++i)
    for (int j = 0; j <= kSamples; ++j) {
      if (i != 0 && i != kSamples && j != 0 && j != kSamples) continue;
      const double s = -half + o.width_m * i / kSamples, z = o.height_m * j / kSamples;
      const cv::Vec3d p(at.x + along.x * s - c[0], at.y + along.y * s - c[1], z - c[2]);
      const cv::Vec3d pc = pose.R_wc.t() * p;
      if (pc[2] <= 0.01) {
        behind = true;
        break;
      }
      if (const auto px = camera_.project_camera(pc)) {
        x0 = std::min(x0, static_cast<int>(std::floor(px->x)));
        y0 = std::min(y0, static_cast<int>(std::floor(px->y)));
        x1 = std::max(x1, static_cast<int>(std::ceil(px->x)));
        y1 = std::max(y1, static_cast<int>(std::ceil(px->y)));
      }
    }
  if (behind) x0 = 0, y0 = 0, x1 = w - 1, y1 = h - 1;
  x0 = std::max(0, x0 - 2), y0 = std::max(0, y0 - 2), x1 = std::min(w - 1, x1 + 2), y1 = std::min(h - 1, y1 + 2);
  if (x0 > x1 || y0 > y1) return;
  if (rays_.empty()) {
    rays_.resize(static_cast<std::size_t>(w) * h);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        const cv::Vec3d r = camera_.ray(x, y);
        rays_[static_cast<std::size_t>(y) * w + x] = cv::Vec3f(static_cast<float>(r[0]), static_cast<float>(r[1]), 1.0f);
      }
  }
  const double to_panel = -dist;  // normal . (panel - camera)
  for (int y = y0; y <= y1; ++y) {
    uchar* row = frame.ptr<uchar>(y);
    for (int x = x0; x <= x1; ++x) {
      const cv::Vec3f& r = rays_[static_cast<std::size_t>(y) * w + x];
      const cv::Vec3d d = pose.R_wc * cv::Vec3d(r[0], r[1], r[2]);
      const double facing = normal.x * d[0] + normal.y * d[1];
      if (facing >= -1e-9) continue;  // parallel to the panel or away from it
      const double lambda = to_panel / facing;
      const double hx = c[0] + lambda * d[0], hy = c[1] + lambda * d[1], z = c[2] + lambda * d[2];
      const double s = along.x * (hx - at.x) + along.y * (hy - at.y);
      if (std::abs(s) > half || z < 0.0 || z > o.height_m) continue;
      const double horizontal = lambda * std::hypot(d[0], d[1]);
      const Hit wall = renderer_.cast(c[0], c[1], std::atan2(d[1], d[0]));
      if (wall.wall >= 0 && wall.t < horizontal) continue;  // the wall is nearer: the person is behind it
      // Dark trousers, a banded jacket, a lighter head: enough structure for
      // a tracker to be fooled by, none of it a rectangle marker.
      const double band = std::fmod(z, 0.2) < 0.1 ? 1.0 : 0.8;
      const double v = z < 0.85 ? 45.0 : (z < 1.55 ? 95.0 * band : (std::abs(s) < 0.12 ? 160.0 : 70.0));
      if (frame.channels() == 1) {
        row[x] = static_cast<uchar>(v);
      } else {
        row[3 * x + 0] = static_cast<uchar>(std::min(255.0, v * 1.2));
        row[3 * x + 1] = static_cast<uchar>(v * 0.9);
        row[3 * x + 2] = static_cast<uchar>(v * 0.7);
      }
    }
  }
}

}  // namespace sim
