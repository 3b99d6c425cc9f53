// Notifier and Supervisor: see rt/heartbeat.hpp.
#include "rt/heartbeat.hpp"

#include <systemd/sd-daemon.h>

#include <cstdlib>

#include "rt/clock.hpp"

namespace rt {

Notifier::Notifier() {
  const char* sock = std::getenv("NOTIFY_SOCKET");
  enabled_ = sock != nullptr && *sock != '\0';
  uint64_t usec = 0;
  if (enabled_ && sd_watchdog_enabled(0, &usec) > 0) watchdog_usec_ = usec;
}

void Notifier::send(const std::string& msg) {
  if (!enabled_) return;
  if (sd_notify(0, msg.c_str()) > 0) ++sent_;
}

void Notifier::ready() { send("READY=1"); }
void Notifier::watchdog() { send("WATCHDOG=1"); }
void Notifier::status(const std::string& line) { send("STATUS=" + line); }
void Notifier::stopping() { send("STOPPING=1"); }

Supervisor::Supervisor(Notifier& notifier, std::vector<const Heartbeat*> beats, StatusFn status)
    : notifier_(notifier), beats_(std::move(beats)), last_(beats_.size(), 0), status_(std::move(status)) {
  for (std::size_t i = 0; i < beats_.size(); ++i) last_[i] = beats_[i]->count();
}

int64_t Supervisor::tick_period_ns(int64_t fallback_ms) const {
  const uint64_t usec = notifier_.watchdog_usec();
  if (usec == 0) return fallback_ms * kNsPerMs;
  return static_cast<int64_t>(usec) * kNsPerUs / 2;
}

std::vector<std::string> Supervisor::tick() {
  std::vector<std::string> stalled;
  for (std::size_t i = 0; i < beats_.size(); ++i) {
    const uint64_t now = beats_[i]->count();
    if (now == last_[i]) stalled.push_back(beats_[i]->name());
    last_[i] = now;
  }
  if (stalled.empty()) {
    if (notifier_.watchdog_usec() > 0) {
      notifier_.watchdog();
      ++pings_;
    }
  } else {
    ++withheld_;
  }
  if (status_) {
    std::string line = status_();
    if (!stalled.empty()) {
      line += " | stalled:";
      for (const auto& s : stalled) line += " " + s;
    }
    notifier_.status(line);
  }
  return stalled;
}

}  // namespace rt
