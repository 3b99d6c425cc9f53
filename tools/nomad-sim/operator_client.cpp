// Operator: see operator_client.hpp.
#include "operator_client.hpp"


#include <cmath>
#include <numbers>

#include "rt/clock.hpp"

namespace sim {
namespace {

namespace ctl = pipeline::control;
using ctl::Reply;

ctl::ControlRequest request(ctl::Command c, ctl::Action a = ctl::Action::none) {
  ctl::ControlRequest q;
  q.command = c;
  q.action = a;
  return q;
}

std::string text(const Reply& j, const char* key) {
  if (!j.contains(key) || !j[key].is_string()) return {};
  return j[key].get<std::string>();
}

// The request line as logged: without its '\n'.
std::string shown(const ctl::ControlRequest& q) {
  std::string line = ctl::request_line(q);
  if (!line.empty() && line.back() == '\n') line.pop_back();
  return line;
}

}  // namespace

bool junction_is_true(const SceneTruth& scenes, int64_t candidate, const TruePose& now, double revisit_m,
                      double revisit_after_s) {
  const TruePose* then = nullptr;
  for (int64_t d = 0; d <= 2 && !then; ++d) {
    if (auto it = scenes.find(candidate - d); it != scenes.end()) then = &it->second;
    else if (auto jt = scenes.find(candidate + d); jt != scenes.end()) then = &jt->second;
  }
  return then && then->t < now.t - revisit_after_s && std::hypot(then->x - now.x, then->y - now.y) <= revisit_m;
}

Operator::Operator(const Route& route, OperatorConfig config, std::function<TruePose()> truth,
                   const std::atomic<bool>& stop, const fio::DriverConfig& limits)
    : route_(route), config_(std::move(config)), truth_(std::move(truth)), stop_(stop), limits_(limits) {}

bool Operator::fail(const std::string& why) {
  result_.ok = false;
  result_.error = why;
  std::fprintf(stderr, "nomad-sim: operator: FAILED: %s\n", why.c_str());
  return false;
}

std::optional<Reply> Operator::send(const ctl::ControlRequest& q, bool log, bool answers_proposal) {
  const double t = truth_().t;
  auto reply = client_.exchange(q);
  if (!reply) {
    fail("navd did not answer " + shown(q) + ": " + client_.error());
    return std::nullopt;
  }
  const bool ok = (*reply)["ok"].get<bool>();
  const bool withdrawn = !ok && answers_proposal && text(*reply, "error").find("no junction is proposed") != std::string::npos;
  if (withdrawn) ++result_.junctions_withdrawn;
  else if (!ok) ++result_.refusals;
  if (log || !ok)
    std::fprintf(stderr, "nomad-sim: operator: t=%.2f %s -> %s\n", t, shown(q).c_str(),
                 ok ? "ok" : withdrawn ? "the proposal was withdrawn before the answer" : ("refused: " + text(*reply, "error")).c_str());
  return reply;
}

std::optional<Reply> Operator::status() {
  auto reply = send(request(ctl::Command::status), false);
  if (!reply || !(*reply)["ok"].get<bool>()) return reply;
  // A state or a note navd has not shown before: logged once.
  const std::string state = text(*reply, "state") + " (" + text(*reply, "note") + ")";
  if (state != last_state_) {
    std::fprintf(stderr, "nomad-sim: operator: t=%.2f navd: %s\n", truth_().t, state.c_str());
    last_state_ = state;
  }
  return reply;
}

void Operator::sleep_until_tick(int64_t& next_ns) const {
  next_ns += static_cast<int64_t>(rt::kNsPerSec / config_.rate_hz);
  const int64_t now = rt::now_ns();
  // Behind by more than a tick (a loaded machine): renew now, do not race.
  if (next_ns < now - rt::kNsPerSec / 10) next_ns = now;
  rt::sleep_until(next_ns);
}

bool Operator::wait_ready() {
  const int64_t deadline = rt::now_ns() + static_cast<int64_t>(config_.ready_timeout_s * rt::kNsPerSec);
  bool connected = false;
  std::string waiting = "no navd on " + config_.socket;
  while (!stop_ && rt::now_ns() < deadline) {
    if (!connected && (connected = client_.connect(config_.socket)))
      std::fprintf(stderr, "nomad-sim: operator: connected to %s\n", config_.socket.c_str());
    if (connected) {
      auto st = client_.exchange(request(ctl::Command::status));
      if (!st) {
        connected = false;
        waiting = client_.error();
      } else if ((*st)["ok"].get<bool>()) {
        const Reply& j = *st;
        const bool link = j.value("link_up", false), camera = j.value("camera_ok", false);
        const std::string state = text(j, "state");
        // A big map is still being decoded after navd's start: teach start would wait for it.
        const bool loaded = !j.contains("map_loading") || j["map_loading"].is_null();
        if (link && camera && loaded && state == "idle") return true;
        waiting = "navd is " + state + (loaded ? "" : " (the map still loading)") + ", link " + (link ? "up" : "down") +
                  ", camera " + (camera ? "ok" : "not ok");
      }
    } else {
      waiting = client_.error();
    }
    rt::sleep_until(rt::now_ns() + 200 * rt::kNsPerMs);
  }
  if (stop_) return fail("stopped while waiting for navd");
  return fail("navd not ready (idle, map loaded, link up, camera ok) within " + std::to_string(config_.ready_timeout_s) +
              " s: " + waiting);
}

bool Operator::write_mark(std::string_view place, const TruePose& p) {
  if (!marks_) return true;
  nlohmann::ordered_json j = {{"place", place}, {"x", p.x}, {"y", p.y}, {"steer", p.steer}, {"turret", p.turret},
                              {"t", p.t}};
  std::fprintf(marks_, "%s\n", j.dump().c_str());
  std::fflush(marks_);
  return true;
}

OperatorResult Operator::run() {
  result_ = {};
  if (!config_.marks_out.empty() && !(marks_ = std::fopen(config_.marks_out.c_str(), "w"))) {
    fail(config_.marks_out + ": " + std::strerror(errno));
    return result_;
  }
  struct Closer {
    std::FILE*& f;
    ~Closer() {
      if (f) std::fclose(f);
      f = nullptr;
    }
  } closer{marks_};
  if (!wait_ready()) return result_;

  auto needed = [&](const ctl::ControlRequest& q, const char* what) {
    auto r = send(q);
    if (!r) return false;
    if (!(*r)["ok"].get<bool>()) return fail(std::string("navd refused ") + what + ": " + text(*r, "error"));
    return true;
  };
  // A run that ends halfway leaves the robot standing and teaching closed
  // (the map keeps what was taught), on a new connection if the failure
  // closed the old one.
  auto abandon = [&]() {
    if (!client_.connected()) client_.connect(config_.socket);
    client_.exchange(request(ctl::Command::drive));
    client_.exchange(request(ctl::Command::stop));
    return result_;
  };

  if (!needed(request(ctl::Command::teach, ctl::Action::start), "teach start")) return result_;
  Guide guide(route_, limits_);
  SceneTruth scenes;
  const TruePose start = truth_();
  result_.teach_start_t = start.t;
  std::size_t places = 0;
  for (const RouteWaypoint& w : route_.waypoints) places += w.mark.empty() ? 0 : 1;
  std::fprintf(stderr, "nomad-sim: operator: teaching route '%s' (%.1f m, %zu places) from (%.2f, %.2f)\n",
               route_.name.c_str(), route_.length_m(), places, start.x, start.y);
  int refused_drives = 0;
  double last_answer_t = -1e9;
  int64_t next = rt::now_ns();
  for (;;) {
    if (stop_) {
      fail("stopped before the route was taught");
      return abandon();
    }
    const TruePose p = truth_();
    const GuideCommand g = guide.update(p.x, p.y, p.steer, p.turret, p.t);
    ctl::ControlRequest drive = request(ctl::Command::drive);
    drive.trans = g.trans_mps, drive.steer = g.steer_radps, drive.turret = g.turret_radps;
    auto r = send(drive);
    if (!r) return abandon();
    refused_drives = (*r)["ok"].get<bool>() ? 0 : refused_drives + 1;
    if (refused_drives >= config_.max_refused_drives) {
      fail("navd refused " + std::to_string(refused_drives) + " drives in a row: " + text(*r, "error"));
      return abandon();
    }
    if (!g.mark.empty()) {
      ctl::ControlRequest mark = request(ctl::Command::mark);
      mark.name.assign(g.mark);
      if (!needed(mark, "mark")) return abandon();
      write_mark(g.mark, p);
      ++result_.marks;
      std::fprintf(stderr, "nomad-sim: operator: t=%.2f marked '%.*s' at (%.3f, %.3f), turret %.2f deg\n", p.t,
                   static_cast<int>(g.mark.size()), g.mark.data(), p.x, p.y, p.turret * 180.0 / std::numbers::pi);
    }
    auto st = status();
    if (!st) return abandon();
    if ((*st)["ok"].get<bool>()) {
      const std::string state = text(*st, "state");
      if (st->contains("key_scene") && (*st)["key_scene"].is_number_integer())
        scenes.emplace((*st)["key_scene"].get<int64_t>(), p);
      if (state != "teach") {
        fail("navd left teaching: state " + state + " (" + text(*st, "note") +
             (text(*st, "fault").empty() ? "" : "; fault: " + text(*st, "fault")) + ")");
        return abandon();
      }
      // navd proposes that the route has come back to a place it knows: a
      // person looks at where the robot is. Answered once; navd clears the
      // proposal with the answer.
      const Reply& junction = st->contains("junction") ? (*st)["junction"] : Reply();
      if (junction.is_object() && junction.contains("key_scene") && junction["key_scene"].is_number_integer() &&
          p.t - last_answer_t > 0.5) {
        const int64_t k = junction["key_scene"].get<int64_t>();
        const bool accept = junction_is_true(scenes, k, p, config_.revisit_m, config_.revisit_after_s);
        const auto it = scenes.find(k);
        char then[96] = "never reported";
        if (it != scenes.end())
          std::snprintf(then, sizeof then, "recorded at (%.2f, %.2f), t=%.1f", it->second.x, it->second.y, it->second.t);
        std::fprintf(stderr, "nomad-sim: operator: t=%.2f junction proposed (%s), key scene %lld %s; robot at (%.2f, "
                     "%.2f): %s\n", p.t, junction.dump().c_str(), static_cast<long long>(k), then, p.x, p.y,
                     accept ? "truly back there: accept" : "not there: reject");
        auto a = send(request(ctl::Command::junction, accept ? ctl::Action::accept : ctl::Action::reject), true, true);
        if (!a) return abandon();
        if ((*a)["ok"].get<bool>()) ++(accept ? result_.junctions_accepted : result_.junctions_rejected);
        last_answer_t = p.t;
      }
    }
    if (g.done) break;
    sleep_until_tick(next);
  }
  if (!needed(request(ctl::Command::drive), "the last (zero) drive")) return abandon();
  if (!needed(request(ctl::Command::teach, ctl::Action::stop), "teach stop")) return abandon();
  result_.teach_stop_t = truth_().t;
  const int64_t deadline = rt::now_ns() + static_cast<int64_t>(config_.settle_timeout_s * rt::kNsPerSec);
  while (rt::now_ns() < deadline) {
    auto st = status();
    if (!st) return result_;
    if ((*st)["ok"].get<bool>() && text(*st, "state") == "idle") {
      result_.key_scenes = st->value("key_scenes", int64_t{0});
      result_.ok = true;
      return result_;
    }
    rt::sleep_until(rt::now_ns() + 100 * rt::kNsPerMs);
  }
  fail("navd not idle within " + std::to_string(config_.settle_timeout_s) + " s of teach stop");
  return result_;
}

}  // namespace sim
