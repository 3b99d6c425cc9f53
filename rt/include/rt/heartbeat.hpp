// Liveness of real-time threads, and the systemd supervisor that vouches for
// them. Each RT thread beats its Heartbeat once per cycle; the Supervisor
// (on a non-RT thread) ticks every tick_period_ns(), sends WATCHDOG=1 only
// while every heartbeat advances, and reports for each thread how long it
// has been silent, so that the daemon can latch a fault when an RT thread
// (or the whole process) stopped for longer than the robot's motion timeout.
// Silent towards systemd when NOTIFY_SOCKET is unset.
//
// Judging against the supervisor's own last tick: a thread is "stalled" when
// its heartbeat did not move between two ticks of the supervisor. That is
// only evidence if the supervisor itself ran on time. A tick that comes much
// later than its period (the process was SIGSTOPped, the supervisor thread
// was starved) re-baselines instead of judging, so a thaw does not report
// every thread stalled; a tick that comes too early (a burst of catch-up
// ticks) waits for a fuller window. The silences are reported either way:
// they are measured on the clock, not in ticks, and a freeze shows in them.
//
// Using it for the "RT thread stalled longer than the motion timeout" fault:
//  - the servo thread checks its own beat: `if (servo_beat.beat() > timeout)`
//    it was not running for that long (a freeze of the process included)
//    and must latch before it sends anything: it runs again before the
//    supervisor's next tick does;
//  - the supervisor's thread, after each tick(), reads last_report():
//    `silences[i].silent_ns > timeout` latches for any thread, including a
//    stall that began and ended between two ticks, and `late` with `gap_ns`
//    says that navd itself was not running for that long.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "rt/clock.hpp"

namespace rt {

// Written by one thread (the one it watches), read by any.
class Heartbeat {
 public:
  explicit Heartbeat(std::string name, Clock& clock = Clock::real()) : name_(std::move(name)), clock_(&clock) {}
  Heartbeat(const Heartbeat&) = delete;
  Heartbeat& operator=(const Heartbeat&) = delete;

  // Once per cycle. Returns how long the thread was silent since its
  // previous beat (0 for the first). Lock-free; reads the clock once.
  int64_t beat() noexcept;

  uint64_t count() const noexcept { return count_.load(std::memory_order_acquire); }
  // Clock time of the latest beat; meaningful once count() > 0.
  int64_t last_beat_ns() const noexcept { return last_ns_.load(std::memory_order_relaxed); }
  // The longest gap between two consecutive beats so far: a stall that has
  // ended leaves its length here.
  int64_t longest_gap_ns() const noexcept { return longest_gap_ns_.load(std::memory_order_relaxed); }
  const std::string& name() const { return name_; }

 private:
  std::string name_;
  Clock* clock_;
  std::atomic<int64_t> last_ns_{0};
  std::atomic<int64_t> longest_gap_ns_{0};
  std::atomic<uint64_t> count_{0};  // stored last, with release: whoever sees a count sees its stamp
};

// The sd_notify side, separated so it can be inspected in tests.
class Notifier {
 public:
  Notifier();
  bool enabled() const { return enabled_; }
  // Watchdog interval from WATCHDOG_USEC (0 when the watchdog is off).
  uint64_t watchdog_usec() const { return watchdog_usec_; }
  void ready();
  void watchdog();
  void status(const std::string& line);
  void stopping();
  uint64_t sent() const { return sent_; }

 private:
  void send(const std::string& msg);
  bool enabled_ = false;
  uint64_t watchdog_usec_ = 0;
  uint64_t sent_ = 0;
};

struct SupervisorOptions {
  int64_t fallback_period_ns = kNsPerSec;  // tick period without a watchdog (STATUS= only)
  double late_after = 1.5;    // a tick more than this many periods after the last is late
  double early_before = 0.5;  // a tick less than this many periods after the last is early
};

// One heartbeat as the latest tick saw it.
struct BeatSilence {
  std::string name;
  bool started = false;  // has beaten at least once
  // The longest the thread has been silent as seen by this tick: the
  // current silence (now - its last beat) or a longer stall that ended since
  // the previous tick, whichever is longer. A stall is reported at each tick
  // while it lasts, and once more with its full length after it ended. 0 for a thread that never beat:
  // it has not started rather than stopped (a slow start-up is no stall),
  // and shows in `stalled` instead.
  int64_t silent_ns = 0;
};

struct TickReport {
  int64_t at_ns = 0;
  int64_t gap_ns = 0;   // since the previous tick that was not early
  bool late = false;    // gap_ns > late_after periods: the supervisor itself was held up
  bool judged = false;  // stalls were judged: not early, and not the first of a run of late ticks
  std::vector<std::string> stalled;
  std::vector<BeatSilence> silences;  // in the order of the constructor's heartbeats

  // The most silent heartbeat, or nullptr when there are none.
  const BeatSilence* longest_silence() const;
};

class Supervisor {
 public:
  using StatusFn = std::function<std::string()>;

  // `clock` must be the heartbeats' clock and outlive the supervisor.
  Supervisor(Notifier& notifier, std::vector<const Heartbeat*> beats, StatusFn status, SupervisorOptions options = {},
             Clock& clock = Clock::real());

  // How often tick() should run: half the watchdog interval, or the
  // fallback period when there is no watchdog.
  int64_t tick_period_ns() const;

  // One supervision step. On time: WATCHDOG=1 if every heartbeat moved since
  // the last judged tick. Late (and the previous tick was not): re-baselines
  // and sends WATCHDOG=1 (the process evidently runs again; the threads are
  // judged one period later, so a real stall costs one period more). Two
  // late ticks in a row are judged: a supervisor that is always late cannot
  // hide a stall. Early: neither judges nor pings. STATUS= always. Returns
  // the names of the stalled threads; last_report() has the rest.
  std::vector<std::string> tick();

  const TickReport& last_report() const { return report_; }
  uint64_t pings() const { return pings_; }
  uint64_t withheld() const { return withheld_; }

 private:
  Notifier& notifier_;
  std::vector<const Heartbeat*> beats_;
  StatusFn status_;
  SupervisorOptions options_;
  Clock& clock_;
  int64_t last_tick_ns_;
  bool last_was_late_ = false;
  std::vector<uint64_t> last_count_;
  std::vector<int64_t> seen_longest_gap_;
  TickReport report_;
  uint64_t pings_ = 0;
  uint64_t withheld_ = 0;
};

}  // namespace rt
