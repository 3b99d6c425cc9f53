// Liveness of real-time threads, and the systemd supervisor that vouches for
// them. Each RT thread bumps its Heartbeat once per cycle; the Supervisor
// (on a non-RT thread) sends WATCHDOG=1 only while every heartbeat has
// advanced since the previous ping, so a stalled thread makes systemd restart
// the daemon. Silent when NOTIFY_SOCKET is unset.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

namespace rt {

class Heartbeat {
 public:
  explicit Heartbeat(std::string name) : name_(std::move(name)) {}
  void beat() noexcept { count_.fetch_add(1, std::memory_order_relaxed); }
  uint64_t count() const noexcept { return count_.load(std::memory_order_relaxed); }
  const std::string& name() const { return name_; }

 private:
  std::string name_;
  std::atomic<uint64_t> count_{0};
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

class Supervisor {
 public:
  using StatusFn = std::function<std::string()>;

  Supervisor(Notifier& notifier, std::vector<const Heartbeat*> beats, StatusFn status);

  // How often tick() should run: half the watchdog interval, or
  // `fallback_ms` when there is no watchdog (STATUS= only).
  int64_t tick_period_ns(int64_t fallback_ms = 1000) const;

  // One supervision step: WATCHDOG=1 if every heartbeat moved since the last
  // tick, STATUS= always. Returns the names of the stalled threads.
  std::vector<std::string> tick();

  uint64_t pings() const { return pings_; }
  uint64_t withheld() const { return withheld_; }

 private:
  Notifier& notifier_;
  std::vector<const Heartbeat*> beats_;
  std::vector<uint64_t> last_;
  StatusFn status_;
  uint64_t pings_ = 0;
  uint64_t withheld_ = 0;
};

}  // namespace rt
