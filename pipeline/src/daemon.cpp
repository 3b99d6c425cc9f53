// Daemon: see pipeline/daemon.hpp (the fault policy is written there). The
// real-time bodies below never allocate, lock or log synchronously after
// start-up: they talk through rt rings and latest-value buffers and log
// through their own LogChannel. Connecting to the robot, which blocks for
// seconds and builds strings, happens on the link thread.
#include "pipeline/daemon.hpp"

#include <spdlog/spdlog.h>

#include <bit>
#include <chrono>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <exception>
#include <numbers>
#include <sstream>

#include "pipeline/predictor.hpp"
#include "rt/clock.hpp"
#include "rt/thread_policy.hpp"

namespace pipeline {
namespace {

int64_t period_of(double rate_hz) { return static_cast<int64_t>(rt::kNsPerSec / rate_hz); }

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

double seconds(int64_t ns) { return static_cast<double>(ns) / rt::kNsPerSec; }
int64_t nanos(double s) { return static_cast<int64_t>(s * rt::kNsPerSec); }

bool finite(const fio::Velocity& v) {
  return std::isfinite(v.trans_mps) && std::isfinite(v.steer_radps) && std::isfinite(v.turret_radps);
}
bool asks_motion(const fio::Velocity& v) {
  return std::abs(v.trans_mps) > 1e-4 || std::abs(v.steer_radps) > 1e-4 || std::abs(v.turret_radps) > 1e-4;
}

// Angle difference wrapped to [-pi, pi].
double wrap_pi(double a) { return std::remainder(a, 2 * std::numbers::pi); }

constexpr int kLinkWindow = 32;         // exchanges the link quality is judged over
constexpr double kDegradedBelow = 0.8;  // quality under which the link is reported degraded
constexpr int kSonars = 16;
constexpr int kBumpers = 20;
constexpr double kInch = 0.0254;

// Log text for the hold bits whose start and end are worth a line each.
const char* hold_name(uint32_t bit) {
  switch (bit) {
    case kHoldNoCommand: return "stale command";
    case kHoldCameraStalled: return "camera stalled";
    case kHoldObstacle: return "obstacle";
    case kHoldBumperContact: return "motion into a closed bumper refused";
    case kHoldBadCommand: return "non-finite command";
    case kHoldStop: return "STOP";
    default: return nullptr;
  }
}

}  // namespace

const char* fault_name(Fault f) {
  switch (f) {
    case Fault::None: return "none";
    case Fault::LinkLost: return "link lost";
    case Fault::Bumper: return "bumper";
    case Fault::Stall: return "stall";
    case Fault::StageFailed: return "stage failed";
  }
  return "?";
}

// Everything the servo thread keeps between cycles; only it touches this.
struct Daemon::ServoState {
  explicit ServoState(const fio::DriverConfig& c) : dry_shaper(c) {}
  ServoStats stats;
  fio::CommandShaper dry_shaper;
  int64_t last_cycle_ns = 0;
  int64_t last_success_ns = 0;
  uint64_t window = 0;  // bit i: exchange i ago succeeded
  int window_n = 0;
  bool holding_link = false;
  uint64_t last_state_seq = 0;
  bool have_state = false;
  double last_x = 0.0, last_y = 0.0;
  int64_t bumper_since = 0;
  int64_t obstacle_seen_ns = 0;   // last cycle an obstacle was in the way
  bool obstacle_hold = false;
  int64_t obstacle_since = 0;
  bool degraded = false;
  int64_t degraded_since = 0;
  uint32_t logged_holds = 0;
  int64_t hold_since[8] = {};
  const rt::Heartbeat* watched[3] = {};
  uint64_t watched_count[3] = {};
  int64_t watched_changed_ns[3] = {};
  uint64_t clears_seen = 0;
  bool teleop_alive = false;
  bool tracking_behind = false;
};

Daemon::Daemon(NavdConfig config, std::unique_ptr<fio::CameraSource> camera, std::unique_ptr<Navigator> navigator,
               std::unique_ptr<fio::NomadDriver> robot)
    : config_(std::move(config)),
      camera_(std::move(camera)),
      navigator_(std::move(navigator)),
      robot_(std::move(robot)),
      pool_(static_cast<std::size_t>(config_.camera.pool_slots), frame_bytes(config_.camera)),
      odometry_(64),
      mode_requests_(16),
      tracking_loop_(period_of(config_.tracking.rate_hz), 10, config_.tracking.spin_us * rt::kNsPerUs),
      predictor_loop_(period_of(config_.predictor.rate_hz), 10, config_.predictor.spin_us * rt::kNsPerUs),
      servo_loop_(period_of(config_.servo.rate_hz > 0 ? config_.servo.rate_hz : servo_rate_for(config_.robot.link)),
                  10, config_.servo.spin_us * rt::kNsPerUs) {
  supervisor_ = std::make_unique<rt::Supervisor>(
      notifier_, std::vector<const rt::Heartbeat*>{&capture_beat_, &tracking_beat_, &predictor_beat_, &servo_beat_},
      [this] { return status_line(); });
}

Daemon::~Daemon() { stop(); }

void Daemon::apply_policy(const char* name, int cpu, int fifo_priority, rt::LogChannel& log) {
  const rt::PolicyOutcome out = rt::apply_thread_policy({name, cpu, fifo_priority});
  if (!out.warning.empty() && rt::first_rt_warning())
    log.log(rt::LogLevel::Warn, "%s (further threads likewise)", out.warning.c_str());
}

// No exception may leave a thread body: it is logged, the stage is marked
// failed (the servo latches a fault and stops the motors; the stage's
// heartbeat stops, so systemd's watchdog restarts navd).
template <typename Body>
bool Daemon::guarded(const char* stage, rt::LogChannel& log, Body&& body) {
  try {
    body();
    return true;
  } catch (const std::exception& e) {
    log.log(rt::LogLevel::Error, "%s thread failed: %s", stage, e.what());
  } catch (...) {
    log.log(rt::LogLevel::Error, "%s thread failed: unknown exception", stage);
  }
  failed_stage_.store(stage, std::memory_order_release);
  return false;
}

rt::Status Daemon::start() {
  rt::Status opened = camera_->open();
  const std::string file = config_.file.empty() ? "(defaults)" : config_.file;
  if (!opened) return rt::make_error(file + ": key 'camera.device': " + opened.error().message);
  spdlog::info("camera: {}", camera_->describe());
  const fio::DriverConfig& link = config_.robot.link;
  if (robot_) {
    const uint64_t watchdog_us = notifier_.watchdog_usec();
    if (watchdog_us > 0 && static_cast<uint64_t>(link.reply_timeout_ms) * 1000 * 2 >= watchdog_us)
      return rt::make_error(file + ": key 'robot.reply_timeout_ms' (" + std::to_string(link.reply_timeout_ms) +
                            " ms) must be under half the systemd watchdog interval (WatchdogSec, " +
                            std::to_string(watchdog_us / 1000) + " ms)");
    spdlog::info("robot: {} at {} baud; servo {} Hz, reply timeout {} ms, motion timeout {} s (conf_tm {}), "
                 "sonar hold {}; connecting in the background",
                 config_.robot.port, link.baud, 1e9 / servo_loop_.period_ns(), link.reply_timeout_ms,
                 link.motion_timeout_s, link.motion_timeout_s, config_.robot.sonar_hold ? "on" : "off");
  } else {
    spdlog::info("robot: none (dry run; the servo stage dead-reckons its commands)");
  }
  if (config_.lock_memory) {
    const std::string err = rt::lock_memory();
    if (!err.empty()) spdlog::warn("{}", err);
  }
  logger_ = std::thread([this] { logger_thread(); });
  if (robot_) link_ = std::thread([this] { link_thread(); });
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
  stop_link_ = true;
  if (link_.joinable()) link_.join();
  // The link thread may have connected after the servo's last cycle.
  if (robot_ && link_owner_.load(std::memory_order_acquire) == kLinkOwns && robot_->connected()) {
    const fio::LinkStatus st = robot_->stop();
    spdlog::info("robot stopped for shutdown: {}", fio::link_status_name(st));
  }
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
  apply_policy("navd-camera", config_.camera.cpu, config_.camera.fifo_priority, capture_log_);
  CaptureStats stats;
  const bool ok = guarded("camera", capture_log_, [&] {
    // A frame still has to be consumed from the source when the tracking loop
    // holds every slot; it lands here and is dropped.
    std::vector<uint8_t> scratch(pool_.bytes_per_slot());
    rt::FrameSlot scratch_slot{{}, scratch.data(), scratch.size()};
    rt::FramePool::Handle held = 0;
    bool holding = false;
    int64_t last_frame_ns = rt::now_ns();
    const int64_t stall_ns = nanos(config_.camera.stall_timeout_s);
    // Short waits keep the heartbeat (and so the watchdog) moving however
    // long the stall timeout is.
    const int wait_ms = std::clamp(static_cast<int>(config_.camera.stall_timeout_s * 1000 / 4), 1, 100);
    int64_t stalled_since = 0;
    int64_t previous_frame_ns = 0, period_ns = 0;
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
      auto set_stalled = [&](const char* why) {
        if (stats.stalled) return;
        stats.stalled = true;
        stalled_since = now;
        ++stats.stalls;
        capture_stalled_.store(true, std::memory_order_release);
        capture_log_.log(rt::LogLevel::Error, "camera stalled: %s", why);
      };
      if (st == fio::GrabStatus::Frame) {
        last_frame_ns = now;
        if (stats.stalled) {
          capture_log_.log(rt::LogLevel::Info, "camera recovered after %.2f s", seconds(now - stalled_since));
          capture_stalled_.store(false, std::memory_order_release);
        }
        stats.stalled = false;
        ++stats.frames;
        // Gaps of a stall are not the camera's rate.
        if (previous_frame_ns != 0 && now - previous_frame_ns < stall_ns) {
          const int64_t gap = now - previous_frame_ns;
          period_ns = period_ns == 0 ? gap : period_ns + (gap - period_ns) / 8;
          frame_period_ns_.store(period_ns, std::memory_order_relaxed);
        }
        previous_frame_ns = now;
        if (holding) {
          holding = !pool_.submit(held);
        } else {
          ++stats.dropped_no_slot;
        }
      } else if (st == fio::GrabStatus::Failed || st == fio::GrabStatus::End) {
        // A camera that delivers nothing is a stalled camera, whatever the reason.
        if (!stats.stalled)
          capture_log_.log(rt::LogLevel::Error, "camera %s: %s", st == fio::GrabStatus::End ? "ended" : "failed",
                           camera_->last_error().c_str());
        set_stalled(st == fio::GrabStatus::End ? "the sequence ended" : "the source failed");
        rt::sleep_until(now + 50 * rt::kNsPerMs);
      } else {
        ++stats.timeouts;
      }
      if (now - last_frame_ns > stall_ns) set_stalled("no frame within camera.stall_timeout_s");
      capture_stats_.publish(stats, now);
    }
  });
  if (!ok) {
    stats.failed = true;
    capture_stalled_.store(true, std::memory_order_release);
    capture_stats_.publish(stats, rt::now_ns());
  }
}

void Daemon::tracking_thread() {
  apply_policy("navd-tracking", config_.tracking.cpu, config_.tracking.fifo_priority, tracking_log_);
  TrackingStats stats;
  OdometrySample odom;
  OdometryHistory history;
  // A frame newer than the last exchange is carried at the odometry's rate
  // for at most one servo period (the exchange it is waiting for).
  const int64_t max_ahead_ns = servo_loop_.period_ns();
  ModeRequest request;
  ModeReply reply;
  NavigatorStatus nav;
  const bool ok = guarded("tracking", tracking_log_, [&] {
    navigator_->status(nav);
    nav_status_.publish(nav, rt::now_ns());
    tracking_loop_.run(stop_tracking_, [&](int64_t deadline) {
      tracking_beat_.beat();
      while (odometry_.try_pop(odom)) history.push(odom);
      // Requests are answered even while no frame comes (a stalled camera
      // must not keep STOP from the navigator).
      while (mode_requests_.try_pop(request)) {
        reply = ModeReply{};
        reply.ticket = request.ticket;
        navigator_->request(request, reply, deadline);
        if (!reply.pending) mode_reply_.publish(reply, rt::now_ns());
        navigator_->status(nav);
        nav_status_.publish(nav, rt::now_ns());
      }
      if (navigator_->poll(reply, rt::now_ns())) {
        mode_reply_.publish(reply, rt::now_ns());
        navigator_->status(nav);
        nav_status_.publish(nav, rt::now_ns());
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
        // Released even when the navigator throws, so the pool stays whole.
        struct Release {
          rt::FramePool& pool;
          rt::FramePool::Handle h;
          ~Release() { pool.release(h); }
        } release{pool_, *newest};
        // The odometry where the robot was when the frame was taken (both
        // stamps on this host's monotonic clock), not the newest exchange:
        // the map pairs each key scene's image with that pose.
        const OdometrySample at_frame = history.empty() ? odom : history.at(slot.meta.stamp_ns, max_ahead_ns);
        const NavigatorOutput out =
            navigator_->on_frame(frame, slot.meta.seq, prediction_.read().item->value, at_frame, deadline);
        command_.publish(out.command, rt::now_ns());
        predictor_input_.publish(out.predictor_input, rt::now_ns());
        navigator_->status(nav);
        nav_status_.publish(nav, rt::now_ns());
        ++stats.frames_used;
      }
      tracking_stats_.publish(stats, rt::now_ns());
    });
  });
  if (!ok) {
    stats.failed = true;
    tracking_stats_.publish(stats, rt::now_ns());
  }
}

void Daemon::predictor_thread() {
  apply_policy("navd-predictor", config_.predictor.cpu, config_.predictor.fifo_priority, predictor_log_);
  guarded("predictor", predictor_log_, [&] {
    // Made before the loop: predict_markers allocates nothing.
    const std::optional<CameraModel> camera = navigator_->camera_model();
    PredictorConfig pc;
    if (camera) pc.focal_px = camera->focal_px();
    KeyScenePredictor predictor(pc);
    KnownScene scene;
    LastFix fix;  // carried across gaps by the odometry in each input
    MarkerPredictions p;
    predictor_loop_.run(stop_predictor_, [&](int64_t) {
      predictor_beat_.beat();
      const auto in = predictor_input_.read();
      if (!in.fresh) return;
      if (camera) {
        predict_markers(in.item->value, *camera, predictor, scene, fix, p);
      } else {
        p = MarkerPredictions{};
        p.based_on_frame_seq = in.item->value.frame_seq;
      }
      prediction_.publish(p, rt::now_ns());
    });
  });
}

void Daemon::latch(ServoState& s, Fault f, int64_t now, const char* fmt, ...) {
  if (s.stats.fault != Fault::None) return;  // the first cause is the one reported
  s.stats.fault = f;
  s.stats.fault_since_ns = now;
  ++s.stats.faults;
  va_list args;
  va_start(args, fmt);
  std::vsnprintf(s.stats.fault_reason, sizeof s.stats.fault_reason, fmt, args);
  va_end(args);
  servo_log_.log(rt::LogLevel::Error, "FAULT (%s): %s", fault_name(f), s.stats.fault_reason);
  servo_log_.log(rt::LogLevel::Error, "robot stopped; it stays stopped until the fault is cleared or STOP");
}

void Daemon::exchange_with_robot(const fio::Velocity& want, int64_t now, ServoState& s) {
  ServoStats& stats = s.stats;
  if (link_owner_.load(std::memory_order_acquire) != kServoOwns) {
    s.holding_link = false;
    stats.link_up = false;
    stats.holds |= kHoldLinkDown;
    return;
  }
  if (!s.holding_link) {
    // Freshly handed over by the link thread: judge the new link afresh.
    s.holding_link = true;
    s.last_success_ns = now;
    s.window = 0;
    s.window_n = 0;
    s.have_state = false;
    stats.reconnects = reconnects_.load(std::memory_order_relaxed);
  }
  const fio::DriverConfig& link = config_.robot.link;
  const int64_t period = servo_loop_.period_ns();
  const int64_t wire_ns = nanos(fio::exchange_wire_seconds(link));
  // Any safety hold stops at once (st); otherwise vm, slewed by the driver
  // (also down to zero when the operator lets go).
  fio::LinkStatus st = fio::LinkStatus::Ok;
  for (int attempt = 0; attempt < 2; ++attempt) {
    st = stats.holds != 0 ? robot_->stop() : robot_->drive(want.trans_mps, want.steer_radps, want.turret_radps, now);
    const bool ok = !fio::link_failed(st);
    s.window = (s.window << 1) | (ok ? 1u : 0u);
    s.window_n = std::min(kLinkWindow, s.window_n + 1);
    if (ok) break;
    ++stats.link_failures;
    // One retry when the period still has room for a whole exchange.
    const int64_t left = now + period - rt::now_ns();
    if (st == fio::LinkStatus::HangUp || left < wire_ns + wire_ns / 2 + 5 * rt::kNsPerMs) break;
    ++stats.retries;
  }
  const uint64_t recent = s.window & ((1ull << s.window_n) - 1);
  stats.link_quality = static_cast<double>(std::popcount(recent)) / s.window_n;
  const fio::DriverCounters& k = robot_->counters();
  stats.rejected_frames = k.rejected_frames;
  const int64_t after = rt::now_ns();
  if (st == fio::LinkStatus::Rejected) stats.holds |= kHoldBadCommand;
  if (!fio::link_failed(st)) {
    s.last_success_ns = after;
    stats.link_up = true;
    ++stats.exchanges;
  } else if (st == fio::LinkStatus::HangUp || after - s.last_success_ns > nanos(config_.robot.link_lost_s)) {
    latch(s, Fault::LinkLost, after, "robot link lost: %s for %.2f s (%s)", fio::link_status_name(st),
          seconds(after - s.last_success_ns), robot_->last_error());
    stats.link_up = false;
    s.holding_link = false;
    link_owner_.store(kLinkOwns, std::memory_order_release);
    return;
  }
  const bool degraded = s.window_n >= 8 && stats.link_quality < kDegradedBelow;
  if (degraded != s.degraded) {
    if (degraded)
      servo_log_.log(rt::LogLevel::Warn, "robot link degraded: %.0f%% of the last %d exchanges succeeded (last: %s)",
                     stats.link_quality * 100, std::min(s.window_n, kLinkWindow), robot_->last_error());
    else
      servo_log_.log(rt::LogLevel::Info, "robot link recovered after %.1f s degraded (%.0f%% good)",
                     seconds(after - s.degraded_since), stats.link_quality * 100);
    s.degraded = degraded;
    s.degraded_since = after;
  }
  const fio::RobotState& r = robot_->state();
  if (fio::link_failed(st) || r.seq == s.last_state_seq) return;
  s.last_state_seq = r.seq;
  // Odometry that jumps further than the robot can drive between two
  // states is a corrupt or reset counter, not motion.
  if (s.have_state) {
    const double jump = std::hypot(r.x_m - s.last_x, r.y_m - s.last_y);
    if (jump > 0.2 + 3.0 * link.max_trans_mps * seconds(period))
      servo_log_.log(rt::LogLevel::Warn, "odometry jumped by %.2f m between two states (raw x %d, y %d)", jump, r.raw.x,
                     r.raw.y);
  }
  s.have_state = true;
  s.last_x = r.x_m;
  s.last_y = r.y_m;
  if (r.bumpers != 0 && stats.bumpers == 0) {
    ++stats.bumper_hits;
    s.bumper_since = after;
    servo_log_.log(rt::LogLevel::Error, "bumper contact (bits 0x%05x)", static_cast<unsigned>(r.bumpers));
    latch(s, Fault::Bumper, after, "bumper contact (bits 0x%05x)", static_cast<unsigned>(r.bumpers));
  } else if (r.bumpers == 0 && stats.bumpers != 0) {
    servo_log_.log(rt::LogLevel::Info, "bumper released after %.2f s", seconds(after - s.bumper_since));
  }
  const bool new_contact = r.bumpers != 0 && stats.bumpers == 0;
  stats.bumpers = r.bumpers;
  stats.odometry = odometry_sample(r);
  (void)odometry_.try_push(stats.odometry);
  // A new contact stops the robot in this cycle when the period has room for
  // another exchange, not a period later: the stop then reaches the robot
  // within one servo period of the contact (the reply that showed it came at
  // most a period after it).
  if (new_contact && rt::now_ns() + wire_ns + wire_ns / 2 + 5 * rt::kNsPerMs < now + period) (void)robot_->stop();
}

void Daemon::servo_cycle(ServoState& s) {
  ServoStats& stats = s.stats;
  const int64_t now = rt::now_ns();
  const RobotConfig& rc = config_.robot;
  const int64_t timeout_ns = static_cast<int64_t>(rc.link.motion_timeout_s) * rt::kNsPerSec;
  stats.holds = 0;

  // navd's own stall: the servo loop itself, or another real-time thread,
  // silent for longer than the robot's motion timeout. The robot has stopped
  // by itself meanwhile; it must not drive on as if nothing happened.
  if (s.last_cycle_ns != 0 && now - s.last_cycle_ns > timeout_ns)
    latch(s, Fault::Stall, now, "the servo loop did not run for %.1f s (over the %d s motion timeout): navd was "
          "frozen or starved", seconds(now - s.last_cycle_ns), rc.link.motion_timeout_s);
  s.last_cycle_ns = now;
  for (int i = 0; i < 3; ++i) {
    const uint64_t c = s.watched[i]->count();
    if (c != s.watched_count[i]) {
      s.watched_count[i] = c;
      s.watched_changed_ns[i] = now;
    } else if (now - s.watched_changed_ns[i] > timeout_ns) {
      latch(s, Fault::Stall, now, "the %s thread made no progress for %.1f s", s.watched[i]->name().c_str(),
            seconds(now - s.watched_changed_ns[i]));
    }
  }
  if (const char* stage = failed_stage_.load(std::memory_order_acquire))
    latch(s, Fault::StageFailed, now, "the %s thread failed (see the log); restart navd", stage);

  const uint64_t clear_req = clear_requests_.load(std::memory_order_acquire);
  if (clear_req != s.clears_seen) {
    s.clears_seen = clear_req;
    const bool cause_lasts = (stats.fault == Fault::LinkLost && !s.holding_link) || stats.fault == Fault::StageFailed;
    if (stats.fault != Fault::None && !cause_lasts) {
      servo_log_.log(rt::LogLevel::Info, "fault (%s) cleared by the operator after %.1f s", fault_name(stats.fault),
                     seconds(now - stats.fault_since_ns));
      stats.fault = Fault::None;
      stats.fault_reason[0] = '\0';
    }
    stats.clears = clear_req;
  }

  // The command source: the operator's hand while a drive is alive (the
  // deadman), else the tracking loop's command while it is fresh.
  fio::Velocity want;
  const auto tele = teleop_.read();
  const bool teleop_alive = tele.item->seq != 0 && now - tele.item->stamp_ns <= nanos(kTeleopDeadmanS);
  const fio::Velocity last_teleop{tele.item->value.trans_mps, tele.item->value.steer_radps,
                                  tele.item->value.turret_radps};
  if (s.teleop_alive && !teleop_alive && !tele.item->value.hold && asks_motion(last_teleop)) {
    ++stats.stale_commands;
    servo_log_.log(rt::LogLevel::Info, "teleop: drive not renewed within %.1f s (deadman): stopping", kTeleopDeadmanS);
  }
  s.teleop_alive = teleop_alive;
  stats.teleop = teleop_alive;
  const auto nav = command_.read();
  // The tracking loop renews its command with every frame it takes: one
  // older than a few frame periods is from a stalled or starved loop, however
  // long robot.command_stale_s is.
  const int64_t renew_ns = std::max(frame_period_ns_.load(std::memory_order_relaxed), tracking_loop_.period_ns());
  const int64_t late_ns =
      std::max(static_cast<int64_t>(kTrackingLatePeriods * static_cast<double>(renew_ns)), nanos(kTrackingLateMinS));
  // From now, not the cycle's nominal wake-up: a servo thread that woke late
  // must not take its own lateness off the command's age.
  const int64_t age_ns = now - nav.item->stamp_ns;
  // Only a command that moves the robot can be too old: a late hold (the
  // repeater searching, idle) stops nothing and is not worth a log line.
  const bool behind = nav.item->seq != 0 && !nav.item->value.hold &&
                      frame_period_ns_.load(std::memory_order_relaxed) > 0 && age_ns > late_ns;
  if (behind && !s.tracking_behind && !teleop_alive)
    servo_log_.log(rt::LogLevel::Warn, "tracking loop late: its command is %.0f ms old (%.0f ms a frame)",
                   age_ns / 1e6, renew_ns / 1e6);
  s.tracking_behind = behind;
  if (teleop_alive) {
    if (!tele.item->value.hold)
      want = {tele.item->value.trans_mps, tele.item->value.steer_radps, tele.item->value.turret_radps};
  } else if (nav.item->seq != 0 && (behind || age_ns > nanos(rc.command_stale_s))) {
    ++stats.stale_commands;
    stats.holds |= kHoldNoCommand;
  } else if (nav.item->seq != 0 && !nav.item->value.hold) {
    want = {nav.item->value.trans_mps, nav.item->value.steer_radps, nav.item->value.turret_radps};
  }
  if (!finite(want)) {
    stats.holds |= kHoldBadCommand;
    want = {};
  }
  const bool asked = asks_motion(want);
  if (asked && capture_stalled_.load(std::memory_order_acquire)) stats.holds |= kHoldCameraStalled;
  if (stats.fault != Fault::None) stats.holds |= kHoldFault;

  // Direction-dependent holds need the robot's last state (odometry frame:
  // the base never rotates, steering is the direction of travel).
  stats.nearest_obstacle_m = -1.0;
  if (robot_ && s.have_state && std::abs(want.trans_mps) > 1e-4) {
    const fio::RobotState& r = robot_->state();
    const double travel = r.steer_rad + (want.trans_mps < 0 ? std::numbers::pi : 0.0);
    for (int b = 0; b < kBumpers; ++b)
      if ((r.bumpers >> b & 1u) && std::cos(wrap_pi(travel - (b + 0.5) * 2 * std::numbers::pi / kBumpers)) > 0.0)
        stats.holds |= kHoldBumperContact;
    if (rc.sonar_hold) {
      double nearest = 1e9;
      for (int k = 0; k < kSonars; ++k) {
        const double off = wrap_pi(r.turret_rad + k * 2 * std::numbers::pi / kSonars - travel);
        if (std::abs(off) > 0.7) continue;  // sonars within about 40 degrees of the way ahead
        const uint8_t inches = r.raw.sonar[static_cast<std::size_t>(k)];
        if (inches >= 255) continue;
        nearest = std::min(nearest, inches * kInch * std::cos(off));
      }
      const double v = std::max(std::abs(want.trans_mps), std::abs(r.v_trans_mps));
      const double stopping = rc.obstacle_margin_m + v * v / (2 * rc.link.max_trans_accel);
      if (nearest < 1e9) stats.nearest_obstacle_m = nearest;
      if (nearest <= stopping) s.obstacle_seen_ns = now;
      const bool hold = s.obstacle_seen_ns != 0 && now - s.obstacle_seen_ns < nanos(rc.obstacle_clear_s) + 1;
      if (hold && !s.obstacle_hold) ++stats.obstacle_holds;
      s.obstacle_hold = hold;
      if (hold) stats.holds |= kHoldObstacle;
    }
  }
  if (now < halt_until_ns_.load(std::memory_order_acquire)) stats.holds |= kHoldStop;
  if (stats.holds & (kHoldCameraStalled | kHoldFault | kHoldBumperContact | kHoldObstacle | kHoldNoCommand | kHoldStop))
    want = {};

  if (robot_) {
    exchange_with_robot(want, now, s);
  } else {
    const fio::Velocity& v = s.dry_shaper.shape(stats.holds ? fio::Velocity{} : want, now);
    const double dt = seconds(servo_loop_.period_ns());
    OdometrySample& o = stats.odometry;
    o.steer_rad += v.steer_radps * dt;
    o.turret_rad += v.turret_radps * dt;
    o.x_m += v.trans_mps * std::cos(o.steer_rad) * dt;
    o.y_m += v.trans_mps * std::sin(o.steer_rad) * dt;
    o.seq = ++stats.exchanges;
    o.stamp_ns = now;
    stats.link_up = true;
    stats.link_quality = 1.0;
    (void)odometry_.try_push(o);
  }
  stats.moving = asks_motion(want) && stats.holds == 0;

  // One line when a hold starts, one when it ends, with its duration.
  const uint32_t changed = (stats.holds ^ s.logged_holds);
  for (uint32_t bit = 1, i = 0; i < 8; bit <<= 1, ++i) {
    const char* name = hold_name(bit);
    if (!(changed & bit) || !name) continue;
    if (stats.holds & bit) {
      s.hold_since[i] = now;
      servo_log_.log(rt::LogLevel::Warn, "hold: %s%s", name,
                     bit == kHoldObstacle ? " (within the stopping distance ahead)" : "; robot stopped");
    } else {
      servo_log_.log(rt::LogLevel::Info, "hold ended after %.2f s: %s", seconds(now - s.hold_since[i]), name);
    }
  }
  s.logged_holds = stats.holds;
  servo_stats_.publish(stats, now);
}

void Daemon::servo_thread() {
  apply_policy("navd-servo", config_.servo.cpu, config_.servo.fifo_priority, servo_log_);
  ServoState s(config_.robot.link);
  s.watched[0] = &capture_beat_;
  s.watched[1] = &tracking_beat_;
  s.watched[2] = &predictor_beat_;
  const int64_t start = rt::now_ns();
  for (int i = 0; i < 3; ++i) {
    s.watched_count[i] = s.watched[i]->count();
    s.watched_changed_ns[i] = start;
  }
  const bool ok = guarded("servo", servo_log_, [&] {
    servo_loop_.run(stop_servo_, [&](int64_t) {
      servo_beat_.beat();
      servo_cycle(s);
    });
  });
  // Shutdown (or a failed servo body): the motors stop before any other
  // stage is asked to.
  if (robot_ && link_owner_.load(std::memory_order_acquire) == kServoOwns && robot_->connected()) {
    const fio::LinkStatus st = robot_->stop();
    servo_log_.log(st == fio::LinkStatus::Ok ? rt::LogLevel::Info : rt::LogLevel::Error,
                   "robot stopped for shutdown: %s", fio::link_status_name(st));
  } else if (robot_) {
    servo_log_.log(rt::LogLevel::Warn,
                   "robot stop for shutdown not sent: the link is down (the robot's own %d s motion timeout stops it)",
                   config_.robot.link.motion_timeout_s);
  }
  s.stats.failed = !ok;
  servo_stats_.publish(s.stats, rt::now_ns());
}

// Not real-time: connects (and reconnects after a loss) with backoff,
// logging every attempt and its outcome, then hands the driver to the servo.
void Daemon::link_thread() {
  rt::apply_thread_policy({"navd-link", -1, 0});
  fio::ReconnectBackoff backoff;
  int attempt = 0;
  bool ever = false;
  bool holding = true;  // the link thread owns the driver at start
  int64_t down_since = rt::now_ns();
  while (!stop_link_.load(std::memory_order_relaxed)) {
    if (link_owner_.load(std::memory_order_acquire) != kLinkOwns) {
      rt::sleep_until(rt::now_ns() + 20 * rt::kNsPerMs);
      continue;
    }
    const int64_t now = rt::now_ns();
    if (!holding) {
      // Handed back by the servo thread: the link was lost.
      holding = true;
      down_since = now;
      attempt = 0;
      spdlog::warn("robot link: lost ({}); reconnecting", robot_->last_error());
      robot_->disconnect();
    }
    if (!backoff.due(now)) {
      rt::sleep_until(now + 20 * rt::kNsPerMs);
      continue;
    }
    ++attempt;
    const rt::Status st = robot_->connect(config_.robot.port);
    if (st) {
      backoff.succeeded();
      if (ever) reconnects_.fetch_add(1, std::memory_order_relaxed);
      spdlog::info("robot link: connected on {} at {} baud (attempt {}, {:.1f} s after {}); motion timeout {} s "
                   "sent with conf_tm",
                   config_.robot.port, config_.robot.link.baud, attempt, seconds(rt::now_ns() - down_since),
                   ever ? "the loss" : "start", config_.robot.link.motion_timeout_s);
      ever = true;
      holding = false;
      link_owner_.store(kServoOwns, std::memory_order_release);
    } else {
      const int64_t wait = backoff.failed(rt::now_ns());
      spdlog::warn("robot link: connect attempt {} failed: {}; next attempt in {:.1f} s", attempt, st.error().message,
                   seconds(wait));
    }
  }
}

void Daemon::logger_thread() {
  rt::apply_thread_policy({"navd-log", -1, 0});
  rt::LogChannel* channels[] = {&capture_log_, &tracking_log_, &predictor_log_, &servo_log_};
  // Lines carry the time the event happened, not the time it was drained.
  auto sink = [](const std::string& source, const rt::LogEvent& e) {
    spdlog::default_logger_raw()->log(rt::to_wall_clock(e.stamp_ns), spdlog::source_loc{}, to_spdlog(e.level),
                                      fmt::format("[{}] {}", source, e.text));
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

void Daemon::refresh_published() {
  last_servo_ = servo_stats_.read().item->value;
  last_nav_ = nav_status_.read().item->value;
  last_capture_ = capture_stats_.read().item->value;
  last_tracking_ = tracking_stats_.read().item->value;
  last_loops_[0] = tracking_loop_.published().read().item->value;
  last_loops_[1] = predictor_loop_.published().read().item->value;
  last_loops_[2] = servo_loop_.published().read().item->value;
}

std::vector<std::string> Daemon::supervise() {
  auto stalled = supervisor_->tick();
  // A latched fault ends teaching or repeating (ARCHITECTURE.md: any state
  // -> fault -> idle only by clear or STOP); the servo has already stopped
  // the robot.
  refresh_published();
  if (last_servo_.fault != Fault::None && last_nav_.mode != NavigatorStatus::Idle) {
    ModeRequest q;
    q.kind = ModeRequest::Stop;
    std::snprintf(q.reason, sizeof q.reason, "fault: %s", fault_name(last_servo_.fault));
    const std::string r = navigate(q);
    if (!r.empty()) spdlog::error("navigator did not stop on the fault: {}", r);
  }
  for (const auto& s : stalled) spdlog::warn("thread '{}' made no progress since the last check", s);
  // A servo loop well under its rate (replies slower than the period) is
  // said once when it starts and once when it ends.
  const rt::LoopStats& sl = last_loops_[2];
  const double want = 1e9 / servo_loop_.period_ns();
  const bool slow = sl.cycles > 20 && sl.rate_hz() < 0.8 * want;
  if (slow != servo_slow_logged_) {
    if (slow) spdlog::warn("servo loop at {:.1f} Hz, under its {:.0f} Hz (exchanges slower than the period?)",
                           sl.rate_hz(), want);
    else spdlog::info("servo loop back at {:.1f} Hz", sl.rate_hz());
    servo_slow_logged_ = slow;
  }
  return stalled;
}

std::string Daemon::drive(double trans_mps, double steer_radps, double turret_radps) {
  const fio::DriverConfig& l = config_.robot.link;
  if (!std::isfinite(trans_mps) || !std::isfinite(steer_radps) || !std::isfinite(turret_radps))
    return "drive: speeds must be finite numbers";
  auto over = [](const char* what, double v, double limit) -> std::string {
    if (std::abs(v) <= limit) return {};
    return fmt::format("drive: {} {:g} is beyond the limit {:g}", what, v, limit);
  };
  for (const std::string& e : {over("trans", trans_mps, l.max_trans_mps), over("steer", steer_radps, l.max_steer_radps),
                               over("turret", turret_radps, l.max_turret_radps)})
    if (!e.empty()) return e;
  refresh_published();
  if (last_servo_.fault != Fault::None)
    return fmt::format("refused: a fault is latched ({}: {}); `clear` it first", fault_name(last_servo_.fault),
                       last_servo_.fault_reason);
  if (last_servo_.failed) return "refused: the servo stage has failed; restart navd";
  if (last_nav_.mode == NavigatorStatus::Repeat || last_nav_.mode == NavigatorStatus::Blocked)
    return "refused: repeating a route (the servo law drives); `stop` first";
  teleop_.publish(VelocityCommand{trans_mps, steer_radps, turret_radps, false, 0}, rt::now_ns());
  return {};
}

std::string Daemon::wait_for_clear(uint64_t request) {
  const int64_t until = rt::now_ns() + 10 * servo_loop_.period_ns() + 200 * rt::kNsPerMs;
  while (rt::now_ns() < until) {
    refresh_published();
    if (last_servo_.clears >= request) break;
    rt::sleep_until(rt::now_ns() + 5 * rt::kNsPerMs);
  }
  if (last_servo_.clears < request) return "refused: the servo stage did not answer";
  if (last_servo_.fault != Fault::None)
    return fmt::format("refused: the fault's cause lasts ({}: {})", fault_name(last_servo_.fault),
                       last_servo_.fault_reason);
  return {};
}

void Daemon::halt() noexcept { halt_until_ns_.store(rt::now_ns() + nanos(kStopHoldS), std::memory_order_release); }

std::string Daemon::stop_motion() {
  halt();
  teleop_.publish(VelocityCommand{}, rt::now_ns());
  refresh_published();
  if (last_nav_.mode != NavigatorStatus::Idle) {
    ModeRequest q;
    q.kind = ModeRequest::Stop;
    std::snprintf(q.reason, sizeof q.reason, "operator STOP");
    const std::string r = navigate(q);
    if (!r.empty()) spdlog::error("STOP: the navigator did not answer: {}", r);
  }
  if (last_servo_.fault == Fault::None) return {};
  // STOP always stops; it also acknowledges the fault when its cause is
  // gone (a fault whose cause lasts stays latched and shows in status).
  (void)wait_for_clear(clear_requests_.fetch_add(1, std::memory_order_acq_rel) + 1);
  return {};
}

std::string Daemon::clear() {
  refresh_published();
  if (last_servo_.fault == Fault::None) return {};
  if (last_servo_.fault == Fault::LinkLost && !last_servo_.link_up)
    return fmt::format("refused: the robot link is still down ({}); it cannot be cleared until it is back",
                       last_servo_.fault_reason);
  const uint64_t req = clear_requests_.fetch_add(1, std::memory_order_acq_rel) + 1;
  return wait_for_clear(req);
}

std::string Daemon::navigate(const ModeRequest& request) {
  const ModeReply r = ask(request);
  return r.ok ? std::string() : std::string(r.reason);
}

ModeReply Daemon::ask(const ModeRequest& request) {
  ModeReply refused;
  auto refuse = [&](const std::string& why) {
    std::snprintf(refused.reason, sizeof refused.reason, "%s", why.c_str());
    return refused;
  };
  refresh_published();
  if (request.kind != ModeRequest::Stop) {
    if (last_servo_.fault != Fault::None)
      return refuse(fmt::format("refused: a fault is latched ({}: {}); `clear` it first", fault_name(last_servo_.fault),
                                last_servo_.fault_reason));
    if (last_servo_.failed || last_tracking_.failed) return refuse("refused: a stage has failed; restart navd");
  }
  ModeRequest q = request;
  q.ticket = ++next_ticket_;
  // A request waits for at most a few tracking periods plus a second and a
  // half (a relocalisation searches the whole map, off the loop); an answer
  // the navigator works out later than a few periods before that is
  // discarded, so nothing changes after a refusal for lateness.
  const int64_t wait_ns = 20 * tracking_loop_.period_ns() + 1500 * rt::kNsPerMs;
  const int64_t until = rt::now_ns() + wait_ns;
  q.deadline_ns = until - 4 * tracking_loop_.period_ns();
  if (!mode_requests_.try_push(q)) return refuse("refused: the tracking loop is not taking requests (busy or stalled)");
  while (rt::now_ns() < until) {
    const auto r = mode_reply_.read();
    if (r.item->value.ticket >= q.ticket) {
      refresh_published();
      return r.item->value;
    }
    rt::sleep_until(rt::now_ns() + 2 * rt::kNsPerMs);
  }
  return refuse(fmt::format("refused: the tracking loop did not answer within {} ms", wait_ns / rt::kNsPerMs));
}

DaemonStatus Daemon::status() {
  refresh_published();
  DaemonStatus d;
  d.servo = last_servo_;
  d.camera = last_capture_;
  d.tracking = last_tracking_;
  d.navigator = last_nav_;
  d.map_name = map_name_;
  static constexpr const char* kModes[] = {"idle", "teach", "repeat", "blocked"};
  d.state = last_servo_.fault != Fault::None ? "fault" : kModes[last_nav_.mode];
  d.tracking_hz = last_loops_[0].rate_hz();
  d.predictor_hz = last_loops_[1].rate_hz();
  d.servo_hz = last_loops_[2].rate_hz();
  d.servo_configured_hz = 1e9 / servo_loop_.period_ns();
  d.overruns = last_loops_[0].overruns + last_loops_[1].overruns + last_loops_[2].overruns;
  d.dry_run = robot_ == nullptr;
  return d;
}

std::string Daemon::status_line() {
  const DaemonStatus d = status();
  const ServoStats& v = d.servo;
  std::ostringstream o;
  o.setf(std::ios::fixed);
  o.precision(1);
  o << d.state;
  if (v.fault != Fault::None) o << " (" << fault_name(v.fault) << ": " << v.fault_reason << ")";
  o << "; camera " << d.camera.frames << " frames" << (d.camera.stalled ? " STALLED" : "");
  if (!d.dry_run) {
    o << ", robot link " << (v.link_up ? "up" : "DOWN");
    o.precision(0);
    o << " " << v.link_quality * 100 << "%";
    o.precision(1);
  }
  if (v.holds & kHoldObstacle) o << ", OBSTACLE HOLD";
  if (v.bumpers) o << ", BUMPER";
  o << ", tracking " << d.tracking_hz << " Hz, predictor " << d.predictor_hz << " Hz, servo " << d.servo_hz
    << " Hz, overruns " << d.overruns;
  return o.str();
}

std::string Daemon::stats_table() {
  refresh_published();
  std::ostringstream o;
  char line[600];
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
  row("tracking", last_loops_[0]);
  row("predictor", last_loops_[1]);
  row("servo", last_loops_[2]);
  const CaptureStats& c = last_capture_;
  const TrackingStats& t = last_tracking_;
  const ServoStats& v = last_servo_;
  std::snprintf(line, sizeof line,
                "camera: %llu frames, %llu dropped (no free slot), %llu stalls; tracking: %llu frames used, %llu "
                "skipped as stale, %llu cycles without a new frame; servo: %llu exchanges, %llu stale commands, "
                "%llu link failures, %llu retries, %llu reconnects, %llu rejected frames, %llu bumper hits, %llu "
                "obstacle holds, %llu faults\n",
                static_cast<unsigned long long>(c.frames), static_cast<unsigned long long>(c.dropped_no_slot),
                static_cast<unsigned long long>(c.stalls), static_cast<unsigned long long>(t.frames_used),
                static_cast<unsigned long long>(t.frames_skipped), static_cast<unsigned long long>(t.empty_cycles),
                static_cast<unsigned long long>(v.exchanges), static_cast<unsigned long long>(v.stale_commands),
                static_cast<unsigned long long>(v.link_failures), static_cast<unsigned long long>(v.retries),
                static_cast<unsigned long long>(v.reconnects), static_cast<unsigned long long>(v.rejected_frames),
                static_cast<unsigned long long>(v.bumper_hits), static_cast<unsigned long long>(v.obstacle_holds),
                static_cast<unsigned long long>(v.faults));
  o << line;
  return o.str();
}

}  // namespace pipeline
