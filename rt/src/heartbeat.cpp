// Heartbeat, Notifier and Supervisor: see rt/heartbeat.hpp.
#include "rt/heartbeat.hpp"

#include <systemd/sd-daemon.h>

#include <algorithm>
#include <cstdlib>

namespace rt {

int64_t Heartbeat::beat() noexcept {
  const int64_t now = clock_->now_ns();
  const uint64_t n = count_.load(std::memory_order_relaxed);  // only this thread writes it
  const int64_t gap = n == 0 ? 0 : now - last_ns_.load(std::memory_order_relaxed);
  last_ns_.store(now, std::memory_order_relaxed);
  if (gap > longest_gap_ns_.load(std::memory_order_relaxed)) longest_gap_ns_.store(gap, std::memory_order_relaxed);
  count_.store(n + 1, std::memory_order_release);
  return gap;
}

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

const BeatSilence* TickReport::longest_silence() const {
  const auto it = std::max_element(silences.begin(), silences.end(),
                                   [](const BeatSilence& a, const BeatSilence& b) { return a.silent_ns < b.silent_ns; });
  return it == silences.end() ? nullptr : &*it;
}

Supervisor::Supervisor(Notifier& notifier, std::vector<const Heartbeat*> beats, StatusFn status,
                       SupervisorOptions options, Clock& clock)
    : notifier_(notifier),
      beats_(std::move(beats)),
      status_(std::move(status)),
      options_(options),
      clock_(clock),
      last_tick_ns_(clock.now_ns()),
      last_count_(beats_.size(), 0),
      seen_longest_gap_(beats_.size(), 0) {
  for (std::size_t i = 0; i < beats_.size(); ++i) {
    last_count_[i] = beats_[i]->count();
    seen_longest_gap_[i] = beats_[i]->longest_gap_ns();
  }
}

int64_t Supervisor::tick_period_ns() const {
  const uint64_t usec = notifier_.watchdog_usec();
  if (usec == 0) return options_.fallback_period_ns;
  return static_cast<int64_t>(usec) * kNsPerUs / 2;
}

std::vector<std::string> Supervisor::tick() {
  const int64_t now = clock_.now_ns();
  const auto period = static_cast<double>(tick_period_ns());
  TickReport r;
  r.at_ns = now;
  r.gap_ns = now - last_tick_ns_;
  r.late = static_cast<double>(r.gap_ns) > options_.late_after * period;
  const bool rebaseline = r.late && !last_was_late_;
  const bool early = static_cast<double>(r.gap_ns) < options_.early_before * period;
  r.judged = !rebaseline && !early;

  r.silences.reserve(beats_.size());
  for (std::size_t i = 0; i < beats_.size(); ++i) {
    const Heartbeat& hb = *beats_[i];
    const uint64_t count = hb.count();  // acquire: the stamps read below are at least this recent
    BeatSilence s;
    s.name = hb.name();
    s.started = count > 0;
    if (s.started) s.silent_ns = std::max<int64_t>(0, now - hb.last_beat_ns());
    const int64_t longest = hb.longest_gap_ns();
    if (longest > seen_longest_gap_[i]) {
      s.silent_ns = std::max(s.silent_ns, longest);  // a stall that ended since the previous tick
      seen_longest_gap_[i] = longest;
    }
    r.silences.push_back(std::move(s));
    if (r.judged && count == last_count_[i]) r.stalled.push_back(hb.name());
    if (!early) last_count_[i] = count;
  }
  if (!early) {
    last_tick_ns_ = now;
    last_was_late_ = r.late;
  }

  if (!early && r.stalled.empty()) {
    if (notifier_.watchdog_usec() > 0) {
      notifier_.watchdog();
      ++pings_;
    }
  } else if (!r.stalled.empty()) {
    ++withheld_;
  }
  if (status_) {
    std::string line = status_();
    if (!r.stalled.empty()) {
      line += " | stalled:";
      for (const auto& s : r.stalled) line += " " + s;
    }
    notifier_.status(line);
  }
  report_ = std::move(r);
  return report_.stalled;
}

}  // namespace rt
