// navd's runtime: the four real-time threads (camera capture, tracking loop,
// predictor, servo), the robot-link thread that (re)connects off the
// real-time path, the logger thread, the rt channels between them, the
// supervisor that reports to systemd, and the fault policy the servo stage
// enforces. Start-up order is consumers first; shutdown stops the servo stage
// first so the motors stop before anything else.
//
// Fault policy (also in the README). Every condition is logged once when it
// starts and once when it ends, with its duration, and shows in `status` and
// STATUS=.
//   Latched (the robot stays stopped until the operator clears it or STOPs):
//     link lost       no good exchange for robot.link_lost_s, or a hang-up
//                     (timeouts, NAKs and undecodable replies all count as
//                     failed exchanges; single losses are retried and ride on)
//     bumper          a bumper closed; motion into the contact stays refused
//                     while it is closed, even after clear
//     stall           the servo loop or another real-time thread made no
//                     progress for longer than robot.motion_timeout_s (navd
//                     frozen, SIGSTOP): the robot's own timeout stopped it
//     stage failed    a thread body threw; that stage is dead until restart
//   Held (the robot stops while the condition lasts, then may move again):
//     stale command   the command source (teleop deadman 0.5 s, or the
//                     tracking loop's command older than robot.command_stale_s,
//                     or older than two camera periods: a stalled or starved
//                     tracking loop stops the robot within about 200 ms at
//                     15 fps whatever robot.command_stale_s says)
//     camera stalled  no frame for camera.stall_timeout_s
//     obstacle        a sonar sees something within the stopping distance in
//                     the direction of travel; resumes after
//                     robot.obstacle_clear_s clear
//     bad command     a non-finite command (refused by the driver, robot stopped)
#pragma once

#include <atomic>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "fio/camera_source.hpp"
#include "fio/nomad_driver.hpp"
#include "pipeline/config.hpp"
#include "pipeline/control_protocol.hpp"
#include "pipeline/messages.hpp"
#include "pipeline/navigator.hpp"
#include "rt/frame_pool.hpp"
#include "rt/heartbeat.hpp"
#include "rt/latest_value.hpp"
#include "rt/periodic_loop.hpp"
#include "rt/rt_log.hpp"
#include "rt/spsc_ring.hpp"

namespace pipeline {

// The teleop deadman (control::kDriveDeadmanS): an operator's drive command
// expires this long after it was sent unless renewed.
constexpr double kTeleopDeadmanS = control::kDriveDeadmanS;

enum class Fault : uint8_t { None, LinkLost, Bumper, Stall, StageFailed };
const char* fault_name(Fault f);

// Conditions that hold the robot while they last (bit set in ServoStats::holds).
enum Hold : uint32_t {
  kHoldNoCommand = 1u << 0,     // no command source, or it went stale
  kHoldCameraStalled = 1u << 1,
  kHoldObstacle = 1u << 2,
  kHoldBumperContact = 1u << 3,  // motion into a closed bumper refused
  kHoldBadCommand = 1u << 4,
  kHoldFault = 1u << 5,          // a latched fault
  kHoldLinkDown = 1u << 6,
  kHoldStop = 1u << 7,           // STOP (button or navctl stop): held for kStopHoldS
};

// STOP holds the robot this long whatever the command sources say, so the
// navigator has time to go idle before its commands count again.
constexpr double kStopHoldS = 1.0;

// The tracking loop renews its command with every frame it takes, once per
// camera period (or its own period, when the camera is faster): a command
// older than this many of those periods means the loop is stalled or
// starved, and the servo holds, whatever robot.command_stale_s says. Two: at
// 15 fps the hold starts 133 ms after the loop's last command and the stop
// goes out in that servo cycle. Never under kTrackingLateMinS, so a fast
// camera does not make a loop one frame late stop the robot. A loop starved
// for longer (seen at 138-155 ms under a load of 14) does hold the robot: each
// such cycle counts in ServoStats::stale_commands, which status reports.
constexpr double kTrackingLatePeriods = 2.0;
constexpr double kTrackingLateMinS = 0.1;

// Counters of the capture thread, published for the reporter.
struct CaptureStats {
  uint64_t frames = 0;
  uint64_t dropped_no_slot = 0;  // the tracking loop held every slot
  uint64_t timeouts = 0;
  uint64_t stalls = 0;           // times the camera went silent or failed
  bool stalled = false;
  bool failed = false;           // the thread body ended by an exception
};

// Counters of the tracking loop beyond its loop statistics.
struct TrackingStats {
  uint64_t frames_used = 0;
  uint64_t frames_skipped = 0;  // older frames released unprocessed to stay current
  uint64_t empty_cycles = 0;    // no new frame this cycle
  bool failed = false;
};

struct ServoStats {
  uint64_t stale_commands = 0;  // cycles whose command had gone stale (plus teleop deadman expiries)
  uint64_t exchanges = 0;       // cycles that reached the robot (or, dry, the dead-reckoner)
  uint64_t link_failures = 0;   // exchanges that failed (timeout, NAK, bad reply, hang-up)
  uint64_t retries = 0;         // failed exchanges retried within the same period
  uint64_t reconnects = 0;
  uint64_t rejected_frames = 0;
  uint64_t bumper_hits = 0;     // contacts (a closed bumper after none), not cycles
  uint64_t obstacle_holds = 0;
  uint64_t faults = 0;          // faults latched since start
  bool link_up = false;
  double link_quality = 0.0;    // fraction of the last kLinkWindow exchanges that succeeded
  uint32_t holds = 0;           // Hold bits this cycle
  uint32_t bumpers = 0;
  double nearest_obstacle_m = -1.0;  // ahead in the direction of travel; -1: none seen
  Fault fault = Fault::None;
  int64_t fault_since_ns = 0;
  char fault_reason[160] = {};
  bool teleop = false;          // the operator's command is driving
  bool moving = false;          // the last command sent asked for motion
  OdometrySample odometry;
  uint64_t clears = 0;          // clear requests the servo thread has acted on
  bool failed = false;
};

// What the control thread tells an operator (navctl status, STATUS=).
struct DaemonStatus {
  std::string state;  // idle | teach | repeat | blocked | fault
  NavigatorStatus navigator;
  std::string map_name;  // the open map's file, or empty
  ServoStats servo;
  CaptureStats camera;
  TrackingStats tracking;
  double tracking_hz = 0.0, predictor_hz = 0.0, servo_hz = 0.0, servo_configured_hz = 0.0;
  uint64_t overruns = 0;
  bool dry_run = true;
};

class Daemon {
 public:
  // robot may be null: a dry run, where the servo stage dead-reckons its
  // commands instead of sending them.
  Daemon(NavdConfig config, std::unique_ptr<fio::CameraSource> camera, std::unique_ptr<Navigator> navigator,
         std::unique_ptr<fio::NomadDriver> robot = nullptr);
  ~Daemon();

  // Opens the camera and starts every thread. The robot need not be there:
  // the link thread keeps trying (with backoff, every attempt logged) and
  // the servo holds still until it answers.
  rt::Status start();
  // Orderly stop: servo first (motors stop), then the link, tracking,
  // predictor and camera.
  void stop();

  // One supervision step for the control thread: WATCHDOG/STATUS, plus the
  // log lines about slow loops. Returns the names of stalled threads.
  std::vector<std::string> supervise();
  int64_t supervise_period_ns() const { return supervisor_->tick_period_ns(); }

  // Operator commands, from the control thread. Each returns an empty string
  // when accepted, else a one-line reason (the state is then unchanged).
  std::string drive(double trans_mps, double steer_radps, double turret_radps);
  // Stops all motion and acknowledges a latched fault whose cause is gone;
  // also ends teaching or repeating.
  std::string stop_motion();
  // Any thread, at once: the servo holds the robot from its next cycle for
  // kStopHoldS (the first thing STOP does).
  void halt() noexcept;
  // Acknowledges a latched fault; refused while its cause lasts (link down).
  std::string clear();
  // Asks the navigator (on the tracking loop) to teach, mark, accept or
  // reject a junction, repeat or stop, and waits for its answer. A latched
  // fault refuses everything but Stop.
  std::string navigate(const ModeRequest& request);
  // The same, with the navigator's whole answer (where: its proposal).
  ModeReply ask(const ModeRequest& request);
  DaemonStatus status();
  // The map file the navigator works on (for status); empty: none.
  void set_map_name(std::string name) { map_name_ = std::move(name); }

  std::string status_line();
  std::string stats_table();
  rt::Notifier& notifier() { return notifier_; }

 private:
  struct ServoState;

  void capture_thread();
  void tracking_thread();
  void predictor_thread();
  void servo_thread();
  void link_thread();
  void logger_thread();
  void servo_cycle(ServoState& s);
  void exchange_with_robot(const fio::Velocity& want, int64_t now, ServoState& s);
  void latch(ServoState& s, Fault f, int64_t now, const char* fmt, ...) __attribute__((format(printf, 5, 6)));
  std::string wait_for_clear(uint64_t request);
  void apply_policy(const char* name, int cpu, int fifo_priority, rt::LogChannel& log);
  template <typename Body>
  bool guarded(const char* stage, rt::LogChannel& log, Body&& body);

  NavdConfig config_;
  std::unique_ptr<fio::CameraSource> camera_;
  std::unique_ptr<Navigator> navigator_;
  std::unique_ptr<fio::NomadDriver> robot_;

  // Who may touch robot_: the servo thread exchanges while it holds the
  // link; the link thread (re)connects while it does. Handed over with
  // release/acquire so the driver is never used by both.
  enum LinkOwner : int { kServoOwns, kLinkOwns };
  std::atomic<int> link_owner_{kLinkOwns};
  std::atomic<uint64_t> reconnects_{0};

  rt::FramePool pool_;
  rt::SpscRing<OdometrySample> odometry_;
  rt::LatestValue<VelocityCommand> command_;   // tracking loop -> servo
  rt::LatestValue<VelocityCommand> teleop_;    // control thread -> servo
  rt::LatestValue<PredictorInput> predictor_input_;
  rt::LatestValue<MarkerPredictions> prediction_;
  rt::LatestValue<CaptureStats> capture_stats_;
  rt::LatestValue<TrackingStats> tracking_stats_;
  rt::LatestValue<ServoStats> servo_stats_;
  std::atomic<uint64_t> clear_requests_{0};
  std::atomic<int64_t> halt_until_ns_{0};
  rt::SpscRing<ModeRequest> mode_requests_;      // control thread -> tracking loop
  rt::LatestValue<ModeReply> mode_reply_;        // tracking loop -> control thread
  rt::LatestValue<NavigatorStatus> nav_status_;  // tracking loop -> control thread
  uint64_t next_ticket_ = 0;                     // control thread only
  std::string map_name_;
  NavigatorStatus last_nav_;
  std::atomic<bool> capture_stalled_{false};
  // The camera's frame period as the capture thread measures it (0 until two
  // frames came): how often the tracking loop's command should be renewed.
  std::atomic<int64_t> frame_period_ns_{0};
  std::atomic<const char*> failed_stage_{nullptr};  // the first thread body that threw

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
  // Control thread only: the last published copies, so the status and stats
  // readers (one LatestValue reader each) see the same values.
  ServoStats last_servo_;
  CaptureStats last_capture_;
  TrackingStats last_tracking_;
  rt::LoopStats last_loops_[3];
  bool servo_slow_logged_ = false;
  void refresh_published();

  std::atomic<bool> stop_capture_{false};
  std::atomic<bool> stop_tracking_{false};
  std::atomic<bool> stop_predictor_{false};
  std::atomic<bool> stop_servo_{false};
  std::atomic<bool> stop_link_{false};
  std::atomic<bool> stop_logger_{false};
  std::thread capture_, tracking_, predictor_, servo_, link_, logger_;
  bool started_ = false;
};

}  // namespace pipeline
