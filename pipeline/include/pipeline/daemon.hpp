// navd's runtime: the four threads (camera capture, tracking loop, predictor,
// servo), the rt channels between them, the logger thread, and the
// supervisor that reports to systemd. Start-up order is consumers first;
// shutdown stops the servo stage first so the motors stop before anything else.
#pragma once

#include <atomic>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "fio/camera_source.hpp"
#include "fio/nomad_driver.hpp"
#include "pipeline/config.hpp"
#include "pipeline/messages.hpp"
#include "pipeline/navigator.hpp"
#include "rt/frame_pool.hpp"
#include "rt/heartbeat.hpp"
#include "rt/latest_value.hpp"
#include "rt/periodic_loop.hpp"
#include "rt/rt_log.hpp"
#include "rt/spsc_ring.hpp"

namespace pipeline {

// Counters of the capture thread, published for the reporter.
struct CaptureStats {
  uint64_t frames = 0;
  uint64_t dropped_no_slot = 0;  // the tracking loop held every slot
  uint64_t timeouts = 0;
  uint64_t stalls = 0;           // times the camera went silent past stall_timeout_s
  bool stalled = false;
};

// Counters of the tracking loop beyond its loop statistics.
struct TrackingStats {
  uint64_t frames_used = 0;
  uint64_t frames_skipped = 0;  // older frames released unprocessed to stay current
  uint64_t empty_cycles = 0;    // no new frame this cycle
};

struct ServoStats {
  uint64_t stale_commands = 0;  // commands older than command_stale_s, replaced by stop
  uint64_t exchanges = 0;       // cycles that reached the robot (or, dry, the dead-reckoner)
  uint64_t link_failures = 0;   // exchanges that failed (timeout, NAK, hang-up)
  uint64_t reconnects = 0;
  uint64_t rejected_frames = 0;
  uint64_t bumper_hits = 0;
  bool link_up = true;
};

class Daemon {
 public:
  // robot may be null: a dry run, where the servo stage dead-reckons its
  // commands instead of sending them.
  Daemon(NavdConfig config, std::unique_ptr<fio::CameraSource> camera, std::unique_ptr<Navigator> navigator,
         std::unique_ptr<fio::NomadDriver> robot = nullptr);
  ~Daemon();

  rt::Status start();
  // Orderly stop: servo first (motors stop), then tracking, predictor, camera.
  void stop();

  // One supervision step for the control thread: WATCHDOG/STATUS. Returns
  // the names of stalled threads.
  std::vector<std::string> supervise();
  int64_t supervise_period_ns() const { return supervisor_->tick_period_ns(); }

  std::string status_line();
  std::string stats_table();
  rt::Notifier& notifier() { return notifier_; }

 private:
  void capture_thread();
  void tracking_thread();
  void predictor_thread();
  void servo_thread();
  void servo_dry(const VelocityCommand& c, double dt, OdometrySample& odom, ServoStats& stats);
  void servo_robot(const VelocityCommand& c, int64_t now, OdometrySample& odom, ServoStats& stats);
  void logger_thread();
  void apply_policy(const char* name, const LoopConfig& loop, rt::LogChannel& log);

  NavdConfig config_;
  std::unique_ptr<fio::CameraSource> camera_;
  std::unique_ptr<Navigator> navigator_;
  std::unique_ptr<fio::NomadDriver> robot_;
  int64_t link_hold_until_ns_ = 0;  // servo thread only

  rt::FramePool pool_;
  rt::SpscRing<OdometrySample> odometry_;
  rt::LatestValue<VelocityCommand> command_;
  rt::LatestValue<TrackedPoints> points_;
  rt::LatestValue<Prediction> prediction_;
  rt::LatestValue<CaptureStats> capture_stats_;
  rt::LatestValue<TrackingStats> tracking_stats_;
  rt::LatestValue<ServoStats> servo_stats_;

  rt::PeriodicLoop tracking_loop_;
  rt::PeriodicLoop predictor_loop_;
  rt::PeriodicLoop servo_loop_;

  rt::Heartbeat capture_beat_{"camera"};
  rt::Heartbeat tracking_beat_{"tracking"};
  rt::Heartbeat predictor_beat_{"predictor"};
  rt::Heartbeat servo_beat_{"servo"};

  rt::LogChannel capture_log_{"camera", 256};
  rt::LogChannel tracking_log_{"tracking", 256};
  rt::LogChannel predictor_log_{"predictor", 256};
  rt::LogChannel servo_log_{"servo", 256};

  rt::Notifier notifier_;
  std::unique_ptr<rt::Supervisor> supervisor_;

  std::atomic<bool> stop_capture_{false};
  std::atomic<bool> stop_tracking_{false};
  std::atomic<bool> stop_predictor_{false};
  std::atomic<bool> stop_servo_{false};
  std::atomic<bool> stop_logger_{false};
  std::thread capture_, tracking_, predictor_, servo_, logger_;
  bool started_ = false;
};

}  // namespace pipeline
