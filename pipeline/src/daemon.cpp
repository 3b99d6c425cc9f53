// Daemon: see pipeline/daemon.hpp. The RT bodies below never allocate, lock
// or log synchronously after start-up: they talk through rt rings and
// latest-value buffers and log through their own LogChannel.
#include "pipeline/daemon.hpp"

#include <spdlog/spdlog.h>

#include <cmath>
#include <sstream>

#include "rt/clock.hpp"
#include "rt/thread_policy.hpp"

namespace pipeline {
namespace {

int64_t period_of(const LoopConfig& c) { return static_cast<int64_t>(rt::kNsPerSec / c.rate_hz); }

std::size_t frame_bytes(const CameraConfig& c) { return static_cast<std::size_t>(c.width) * c.height * 3; }

spdlog::level::level_enum to_spdlog(rt::LogLevel l) {
  switch (l) {
    case rt::LogLevel::Debug: return spdlog::level::debug;
    case rt::LogLevel::Info: return spdlog::level::info;
    case rt::LogLevel::Warn: return spdlog::level::warn;
    case rt::LogLevel::Error: return spdlog::level::err;
  }
  return spdlog::level::info;
}

double clamp(double v, double limit) { return std::max(-limit, std::min(limit, v)); }

constexpr int64_t kLinkRecoveryNs = rt::kNsPerSec;

}  // namespace

Daemon::Daemon(NavdConfig config, std::unique_ptr<fio::CameraSource> camera, std::unique_ptr<Navigator> navigator,
               std::unique_ptr<fio::NomadDriver> robot)
    : config_(std::move(config)),
      camera_(std::move(camera)),
      navigator_(std::move(navigator)),
      robot_(std::move(robot)),
      pool_(static_cast<std::size_t>(config_.camera.pool_slots), frame_bytes(config_.camera)),
      odometry_(64),
      tracking_loop_(period_of(config_.tracking), 10, config_.tracking.spin_us * rt::kNsPerUs),
      predictor_loop_(period_of(config_.predictor), 10, config_.predictor.spin_us * rt::kNsPerUs),
      servo_loop_(period_of(config_.servo), 10, config_.servo.spin_us * rt::kNsPerUs) {
  supervisor_ = std::make_unique<rt::Supervisor>(
      notifier_, std::vector<const rt::Heartbeat*>{&capture_beat_, &tracking_beat_, &predictor_beat_, &servo_beat_},
      [this] { return status_line(); });
}

Daemon::~Daemon() { stop(); }

void Daemon::apply_policy(const char* name, const LoopConfig& loop, rt::LogChannel& log) {
  const rt::PolicyOutcome out = rt::apply_thread_policy({name, loop.cpu, loop.fifo_priority});
  if (!out.warning.empty() && rt::first_rt_warning())
    log.log(rt::LogLevel::Warn, "%s (further threads likewise)", out.warning.c_str());
}

rt::Status Daemon::start() {
  rt::Status opened = camera_->open();
  const std::string file = config_.file.empty() ? "(defaults)" : config_.file;
  if (!opened) return rt::make_error(file + ": key 'camera.device': " + opened.error().message);
  spdlog::info("camera: {}", camera_->describe());
  if (robot_) {
    rt::Status linked = robot_->connect(config_.robot.port);
    if (!linked) return rt::make_error(file + ": key 'robot.port': " + linked.error().message);
    spdlog::info("robot: connected on {} at {} baud, motion timeout {} s", config_.robot.port, config_.robot.baud,
                 config_.robot.motion_timeout_s);
  } else {
    spdlog::info("robot: none (dry run; the servo stage dead-reckons its commands)");
  }
  if (config_.lock_memory) {
    const std::string err = rt::lock_memory();
    if (!err.empty()) spdlog::warn("{}", err);
  }
  logger_ = std::thread([this] { logger_thread(); });
  servo_ = std::thread([this] { servo_thread(); });
  predictor_ = std::thread([this] { predictor_thread(); });
  tracking_ = std::thread([this] { tracking_thread(); });
  capture_ = std::thread([this] { capture_thread(); });
  started_ = true;
  notifier_.ready();
  return rt::Ok{};
}

void Daemon::stop() {
  if (!started_) return;
  started_ = false;
  notifier_.stopping();
  stop_servo_ = true;
  servo_.join();
  stop_tracking_ = true;
  tracking_.join();
  stop_predictor_ = true;
  predictor_.join();
  stop_capture_ = true;
  capture_.join();
  stop_logger_ = true;
  logger_.join();
}

void Daemon::capture_thread() {
  apply_policy("navd-camera", LoopConfig{0, -1, 0}, capture_log_);
  CaptureStats stats;
  // A frame still has to be consumed from the source when the tracking loop
  // holds every slot; it lands here and is dropped.
  std::vector<uint8_t> scratch(pool_.bytes_per_slot());
  rt::FrameSlot scratch_slot{{}, scratch.data(), scratch.size()};
  rt::FramePool::Handle held = 0;
  bool holding = false;
  int64_t last_frame_ns = rt::now_ns();
  const int64_t stall_ns = static_cast<int64_t>(config_.camera.stall_timeout_s * rt::kNsPerSec);
  const int wait_ms = std::max(1, static_cast<int>(config_.camera.stall_timeout_s * 1000 / 4));
  while (!stop_capture_.load(std::memory_order_relaxed)) {
    capture_beat_.beat();
    if (!holding) {
      if (const auto h = pool_.acquire()) {
        held = *h;
        holding = true;
      }
    }
    rt::FrameSlot& slot = holding ? pool_.slot(held) : scratch_slot;
    const fio::GrabStatus st = camera_->grab(slot, wait_ms);
    const int64_t now = rt::now_ns();
    if (st == fio::GrabStatus::Frame) {
      last_frame_ns = now;
      if (stats.stalled) capture_log_.log(rt::LogLevel::Info, "camera recovered");
      stats.stalled = false;
      ++stats.frames;
      if (holding) {
        holding = !pool_.submit(held);
      } else {
        ++stats.dropped_no_slot;
      }
    } else if (st == fio::GrabStatus::Failed || st == fio::GrabStatus::End) {
      if (!stats.stalled)
        capture_log_.log(rt::LogLevel::Error, "camera %s: %s", st == fio::GrabStatus::End ? "ended" : "failed",
                         camera_->last_error().c_str());
      stats.stalled = true;
      rt::sleep_until(now + 50 * rt::kNsPerMs);
    } else {
      ++stats.timeouts;
    }
    if (!stats.stalled && now - last_frame_ns > stall_ns) {
      stats.stalled = true;
      ++stats.stalls;
      capture_log_.log(rt::LogLevel::Error, "camera stalled: no frame for %.2f s",
                       static_cast<double>(now - last_frame_ns) / rt::kNsPerSec);
    }
    capture_stats_.publish(stats, now);
  }
}

void Daemon::tracking_thread() {
  apply_policy("navd-tracking", config_.tracking, tracking_log_);
  TrackingStats stats;
  OdometrySample odom;
  tracking_loop_.run(stop_tracking_, [&](int64_t deadline) {
    tracking_beat_.beat();
    while (odometry_.try_pop(odom)) {
    }
    // Use the newest frame; older ones are released unprocessed so the
    // loop always works on the present.
    std::optional<rt::FramePool::Handle> newest;
    while (const auto h = pool_.receive()) {
      if (newest) {
        pool_.release(*newest);
        ++stats.frames_skipped;
      }
      newest = h;
    }
    if (!newest) {
      ++stats.empty_cycles;
    } else {
      const rt::FrameSlot& slot = pool_.slot(*newest);
      const int type = slot.meta.format == rt::PixelFormat::Bgr8 ? CV_8UC3 : CV_8UC1;
      const cv::Mat frame(slot.meta.height, slot.meta.width, type, slot.data);
      const NavigatorOutput out =
          navigator_->on_frame(frame, slot.meta.seq, prediction_.read().item->value, odom, deadline);
      command_.publish(out.command, rt::now_ns());
      points_.publish(out.points, rt::now_ns());
      pool_.release(*newest);
      ++stats.frames_used;
    }
    tracking_stats_.publish(stats, rt::now_ns());
  });
}

void Daemon::predictor_thread() {
  apply_policy("navd-predictor", config_.predictor, predictor_log_);
  predictor_loop_.run(stop_predictor_, [&](int64_t) {
    predictor_beat_.beat();
    const auto in = points_.read();
    if (!in.fresh) return;
    Prediction p;
    p.count = in.item->value.count;
    for (int i = 0; i < p.count; ++i) {
      p.x[i] = in.item->value.x[i];
      p.y[i] = in.item->value.y[i];
      p.sigma_px[i] = 20.0f;
    }
    p.based_on_frame_seq = in.item->value.frame_seq;
    prediction_.publish(p, rt::now_ns());
  });
}

void Daemon::servo_dry(const VelocityCommand& c, double dt, OdometrySample& odom, ServoStats& stats) {
  const double v = clamp(c.trans_mps, config_.robot.max_trans_mps);
  odom.steer_rad += clamp(c.steer_radps, config_.robot.max_steer_radps) * dt;
  odom.turret_rad += clamp(c.turret_radps, config_.robot.max_turret_radps) * dt;
  odom.x_m += v * std::cos(odom.steer_rad) * dt;
  odom.y_m += v * std::sin(odom.steer_rad) * dt;
  ++stats.exchanges;
}

void Daemon::servo_robot(const VelocityCommand& c, int64_t now, OdometrySample& odom, ServoStats& stats) {
  if (robot_->reconnect_if_due(now)) servo_log_.log(rt::LogLevel::Warn, "robot link: reconnected");
  // After a failed exchange the robot is told to stop and held still for a
  // recovery period before any motion command is sent again.
  const bool hold = c.hold || now < link_hold_until_ns_;
  const fio::LinkStatus st = hold ? robot_->stop() : robot_->drive(c.trans_mps, c.steer_radps, c.turret_radps, now);
  const fio::DriverCounters& k = robot_->counters();
  stats.reconnects = k.reconnects;
  stats.rejected_frames = k.rejected_frames;
  if (st != fio::LinkStatus::Ok) {
    ++stats.link_failures;
    link_hold_until_ns_ = now + kLinkRecoveryNs;
    if (stats.link_up)
      servo_log_.log(rt::LogLevel::Error, "robot link: %s (%s)", fio::link_status_name(st), robot_->last_error());
    stats.link_up = false;
    return;
  }
  if (!stats.link_up) servo_log_.log(rt::LogLevel::Info, "robot link: exchanges succeed again");
  stats.link_up = true;
  ++stats.exchanges;
  const fio::RobotState& r = robot_->state();
  if (r.bumpers != 0 && odom.seq != 0 && stats.bumper_hits == 0)
    servo_log_.log(rt::LogLevel::Error, "bumper hit (bits 0x%06x): motors cut by the robot", r.bumpers);
  if (r.bumpers != 0) ++stats.bumper_hits;
  odom.x_m = r.x_m;
  odom.y_m = r.y_m;
  odom.steer_rad = r.steer_rad;
  odom.turret_rad = r.turret_rad;
}

void Daemon::servo_thread() {
  apply_policy("navd-servo", config_.servo, servo_log_);
  ServoStats stats;
  OdometrySample odom;
  const int64_t stale_ns = static_cast<int64_t>(config_.robot.command_stale_s * rt::kNsPerSec);
  const double dt = 1.0 / config_.servo.rate_hz;
  servo_loop_.run(stop_servo_, [&](int64_t deadline) {
    servo_beat_.beat();
    const auto cmd = command_.read();
    VelocityCommand c = cmd.item->value;
    if (cmd.item->seq == 0 || deadline - cmd.item->stamp_ns > stale_ns) {
      if (cmd.item->seq != 0 && !c.hold) ++stats.stale_commands;
      c = VelocityCommand{};
    }
    if (c.hold) c.trans_mps = c.steer_radps = c.turret_radps = 0.0;
    if (robot_) servo_robot(c, deadline, odom, stats);
    else servo_dry(c, dt, odom, stats);
    odom.seq = stats.exchanges;
    odom.stamp_ns = rt::now_ns();
    (void)odometry_.try_push(odom);
    servo_stats_.publish(stats, odom.stamp_ns);
  });
  // Shutdown: the motors stop before any other stage is asked to.
  if (robot_ && robot_->connected()) {
    const fio::LinkStatus st = robot_->stop();
    servo_log_.log(st == fio::LinkStatus::Ok ? rt::LogLevel::Info : rt::LogLevel::Error, "robot stopped for shutdown: %s",
                   fio::link_status_name(st));
  }
}

void Daemon::logger_thread() {
  rt::apply_thread_policy({"navd-log", -1, 0});
  rt::LogChannel* channels[] = {&capture_log_, &tracking_log_, &predictor_log_, &servo_log_};
  auto sink = [](const std::string& source, const rt::LogEvent& e) {
    spdlog::log(to_spdlog(e.level), "[{}] {}", source, e.text);
  };
  while (!stop_logger_.load(std::memory_order_relaxed)) {
    for (auto* ch : channels) ch->drain(sink);
    rt::sleep_until(rt::now_ns() + 20 * rt::kNsPerMs);
  }
  for (auto* ch : channels) {
    ch->drain(sink);
    if (ch->dropped() > 0) spdlog::warn("[{}] {} log events dropped (ring full)", ch->source(), ch->dropped());
  }
}

std::vector<std::string> Daemon::supervise() {
  auto stalled = supervisor_->tick();
  for (const auto& s : stalled) spdlog::warn("thread '{}' made no progress since the last check", s);
  return stalled;
}

std::string Daemon::status_line() {
  const auto& t = tracking_loop_.published().read().item->value;
  const auto& s = servo_loop_.published().read().item->value;
  const auto& p = predictor_loop_.published().read().item->value;
  const auto& c = capture_stats_.read().item->value;
  std::ostringstream o;
  o.setf(std::ios::fixed);
  o.precision(1);
  const auto& v = servo_stats_.read().item->value;
  o << "camera " << c.frames << " frames" << (c.stalled ? " STALLED" : "") << (v.link_up ? "" : ", ROBOT LINK DOWN")
    << ", tracking " << t.rate_hz()
    << " Hz, predictor " << p.rate_hz() << " Hz, servo " << s.rate_hz()
    << " Hz, overruns " << (t.overruns + p.overruns + s.overruns);
  return o.str();
}

std::string Daemon::stats_table() {
  std::ostringstream o;
  char line[512];
  std::snprintf(line, sizeof line, "%-10s %8s %9s %9s %9s %9s %9s %9s %8s %7s\n", "loop", "cycles", "rate_hz",
                "wake_p50", "wake_p99", "wake_max", "exec_avg", "exec_max", "overrun", "missed");
  o << line;
  auto row = [&](const char* name, const rt::LoopStats& s) {
    std::snprintf(line, sizeof line, "%-10s %8llu %9.2f %7.0fus %7.0fus %7.0fus %7.0fus %7.0fus %8llu %7llu\n", name,
                  static_cast<unsigned long long>(s.cycles), s.rate_hz(), s.wake_p50_ns / 1e3, s.wake_p99_ns / 1e3,
                  s.wake.max_ns / 1e3, s.exec.mean_ns / 1e3, s.exec.max_ns / 1e3,
                  static_cast<unsigned long long>(s.overruns), static_cast<unsigned long long>(s.missed_periods));
    o << line;
  };
  row("tracking", tracking_loop_.published().read().item->value);
  row("predictor", predictor_loop_.published().read().item->value);
  row("servo", servo_loop_.published().read().item->value);
  const auto& c = capture_stats_.read().item->value;
  const auto& t = tracking_stats_.read().item->value;
  const auto& v = servo_stats_.read().item->value;
  std::snprintf(line, sizeof line,
                "camera: %llu frames, %llu dropped (no free slot), %llu stalls; tracking: %llu frames used, %llu "
                "skipped as stale, %llu cycles without a new frame; servo: %llu exchanges, %llu stale commands, "
                "%llu link failures, %llu reconnects, %llu rejected frames\n",
                static_cast<unsigned long long>(c.frames), static_cast<unsigned long long>(c.dropped_no_slot),
                static_cast<unsigned long long>(c.stalls), static_cast<unsigned long long>(t.frames_used),
                static_cast<unsigned long long>(t.frames_skipped), static_cast<unsigned long long>(t.empty_cycles),
                static_cast<unsigned long long>(v.exchanges), static_cast<unsigned long long>(v.stale_commands),
                static_cast<unsigned long long>(v.link_failures), static_cast<unsigned long long>(v.reconnects),
                static_cast<unsigned long long>(v.rejected_frames));
  o << line;
  return o.str();
}

}  // namespace pipeline
