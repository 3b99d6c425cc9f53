// navctl: the operator's command line for navd. Sends one request over navd's
// control socket (pipeline/CONTROL.md) and prints the reply, as aligned
// "key: value" lines or, with --json, as the reply object itself. `drive
// --for` and `drive --keys` keep a teleop drive alive by renewing it faster
// than navd's 0.5 s deadman, and always end with a zero drive.
#include <poll.h>
#include <termios.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <optional>
#include <string>

#include "cli.hpp"
#include "pipeline/control_client.hpp"

namespace {

namespace ctl = pipeline::control;
using Reply = ctl::Reply;

constexpr int kExitRefused = 1;
constexpr int kExitUsage = 2;
constexpr int kExitNoNavd = 3;
constexpr int kReplyTimeoutMs = 5000;
constexpr double kRenewS = 0.1;  // well inside navd's deadman

volatile std::sig_atomic_t g_interrupted = 0;
void on_signal(int sig) { g_interrupted = sig; }

// SIGINT and SIGTERM end a drive loop cleanly (zero drive, terminal
// restored) instead of killing navctl mid-drive; no SA_RESTART, so a
// blocking call returns and the loop sees the flag.
void catch_interrupts() {
  struct sigaction sa {};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  sigaction(SIGHUP, &sa, nullptr);
}

// One connection to navd, its errors prefixed with navctl's name.
class Connection {
 public:
  explicit Connection(std::string path) : path_(std::move(path)) {}
  bool connect() { return client_.connect(path_) || failed(); }
  std::optional<Reply> exchange(const ctl::ControlRequest& request) {
    auto reply = client_.exchange(request, kReplyTimeoutMs);
    if (!reply) failed();
    return reply;
  }
  const std::string& error() const { return error_; }

 private:
  bool failed() {
    error_ = "navctl: " + client_.error();
    return false;
  }
  std::string path_, error_;
  ctl::ControlClient client_;
};

// One value as a person reads it.
std::string human(const Reply& v) {
  if (v.is_null()) return "-";
  if (v.is_boolean()) return v.get<bool>() ? "yes" : "no";
  if (v.is_string()) return v.get<std::string>();
  if (v.is_number_float()) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%g", v.get<double>());
    return buf;
  }
  if (v.is_object()) {
    std::string out;
    for (const auto& [k, x] : v.items()) out += (out.empty() ? "" : ", ") + k + ": " + human(x);
    return out;
  }
  if (v.is_array()) {
    std::string out;
    for (const auto& x : v) out += (out.empty() ? "" : ", ") + human(x);
    return out;
  }
  return v.dump();
}

// The reply's fields as aligned "key: value" lines; an array of objects
// (such as the list of maps) gets one indented line per element.
void print_human(const Reply& reply) {
  std::size_t width = 0;
  for (const auto& [k, v] : reply.items())
    if (k != "ok" && k != "id") width = std::max(width, k.size() + 1);
  if (width == 0) {
    std::puts("ok");
    return;
  }
  for (const auto& [k, v] : reply.items()) {
    if (k == "ok" || k == "id") continue;
    const std::string key = k + ":";
    const bool listed = v.is_array() && !v.empty() && v.front().is_object();
    if (!listed) {
      std::printf("%-*s %s\n", static_cast<int>(width), key.c_str(), human(v).c_str());
      continue;
    }
    std::printf("%s\n", key.c_str());
    for (const auto& x : v) std::printf("  %s\n", human(x).c_str());
  }
}

struct Output {
  bool json = false;
};

// Prints the reply the way asked; the exit code it stands for.
int report(const Reply& reply, const Output& out) {
  const bool ok = reply["ok"].get<bool>();
  if (out.json) {
    std::puts(reply.dump(-1, ' ', false, Reply::error_handler_t::replace).c_str());
  } else if (ok) {
    print_human(reply);
  }
  if (ok) return 0;
  const std::string reason = reply.contains("error") && reply["error"].is_string() ? reply["error"].get<std::string>()
                                                                                   : "refused without a reason";
  std::fprintf(stderr, "navctl: %s\n", reason.c_str());
  return kExitRefused;
}

// navd could not be reached or stopped answering: say so, exit 3.
int unreachable(const Connection& conn) {
  std::fprintf(stderr, "%s\n", conn.error().c_str());
  return kExitNoNavd;
}

int one_request(Connection& conn, const ctl::ControlRequest& request, const Output& out) {
  const auto reply = conn.exchange(request);
  if (!reply) return unreachable(conn);
  return report(*reply, out);
}

ctl::ControlRequest drive_request(double trans, double steer, double turret) {
  ctl::ControlRequest r;
  r.command = ctl::Command::drive;
  r.trans = trans;
  r.steer = steer;
  r.turret = turret;
  return r;
}

void advance(timespec& t, double s) {
  t.tv_nsec += static_cast<long>(s * 1e9);
  while (t.tv_nsec >= 1000000000L) {
    t.tv_nsec -= 1000000000L;
    ++t.tv_sec;
  }
}

// Sleeps to the next period boundary; an interrupt ends the sleep early
// and the caller checks the flag.
void sleep_until(timespec& next, double period_s) {
  advance(next, period_s);
  clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, nullptr);
}

// The zero drive that ends every renewed drive, reported like any reply.
int stop_driving(Connection& conn, const Output& out) {
  const auto reply = conn.exchange(drive_request(0, 0, 0));
  if (!reply) return unreachable(conn);
  const int code = report(*reply, out);
  return g_interrupted ? 128 + g_interrupted : code;
}

// drive --for: the same drive renewed every 0.1 s for that long.
int drive_for(Connection& conn, const ctl::ControlRequest& drive, double seconds, const Output& out) {
  catch_interrupts();
  timespec next{};
  clock_gettime(CLOCK_MONOTONIC, &next);
  const long renewals = std::lround(seconds / kRenewS);
  for (long i = 0; i < renewals && !g_interrupted; ++i) {
    const auto reply = conn.exchange(drive);
    if (!reply) return unreachable(conn);
    if (!(*reply)["ok"].get<bool>()) return report(*reply, out);
    sleep_until(next, kRenewS);
  }
  return stop_driving(conn, out);
}

// The terminal in raw mode (no line buffering, no echo) for as long as this
// lives; signals still arrive, so Ctrl-C ends the drive cleanly.
class RawTerminal {
 public:
  RawTerminal() {
    if (tcgetattr(STDIN_FILENO, &saved_) != 0) return;
    termios raw = saved_;
    raw.c_lflag &= static_cast<tcflag_t>(~(ICANON | ECHO));
    raw.c_cc[VMIN] = 0;
    raw.c_cc[VTIME] = 0;
    active_ = tcsetattr(STDIN_FILENO, TCSANOW, &raw) == 0;
  }
  ~RawTerminal() {
    if (active_) tcsetattr(STDIN_FILENO, TCSANOW, &saved_);
  }
  RawTerminal(const RawTerminal&) = delete;
  RawTerminal& operator=(const RawTerminal&) = delete;
  bool active() const { return active_; }

 private:
  termios saved_{};
  bool active_ = false;
};

// Keyboard teleop: each key changes the drive, which is renewed every 0.1 s.
struct Keys {
  static constexpr double kTransStep = 0.05, kTransMax = 0.5;  // m/s
  static constexpr double kRateStep = 0.1, kRateMax = 0.78;    // rad/s, about the Nomad's 45 deg/s
  double trans = 0, steer = 0, turret = 0;
  bool quit = false;
  int escape = 0;  // bytes of an ESC [ X (or ESC O X) arrow sequence seen

  static double step(double v, double by, double max) { return std::clamp(std::round((v + by) * 100) / 100, -max, max); }

  void key(char c) {
    if (escape == 1) {
      escape = (c == '[' || c == 'O') ? 2 : 0;
      return;
    }
    if (escape == 2) {
      escape = 0;
      if (c == 'A') trans = step(trans, kTransStep, kTransMax);
      if (c == 'B') trans = step(trans, -kTransStep, kTransMax);
      if (c == 'D') steer = step(steer, kRateStep, kRateMax);
      if (c == 'C') steer = step(steer, -kRateStep, kRateMax);
      return;
    }
    switch (c) {
      case '\x1b': escape = 1; break;
      case 'a': turret = step(turret, kRateStep, kRateMax); break;
      case 'd': turret = step(turret, -kRateStep, kRateMax); break;
      case ' ': trans = steer = turret = 0; break;
      case 'q': quit = true; break;
      default: break;
    }
  }
};

// Milliseconds from now until t (negative when past).
long ms_until(const timespec& t) {
  timespec now{};
  clock_gettime(CLOCK_MONOTONIC, &now);
  return (t.tv_sec - now.tv_sec) * 1000 + (t.tv_nsec - now.tv_nsec) / 1000000;
}

int drive_keys(Connection& conn, const Output& out) {
  if (!isatty(STDIN_FILENO)) {
    std::fputs("navctl drive: --keys needs a terminal on standard input\n", stderr);
    return kExitUsage;
  }
  catch_interrupts();
  {
    RawTerminal raw;
    if (!raw.active()) {
      std::fprintf(stderr, "navctl drive: cannot put the terminal in raw mode (%s)\n", std::strerror(errno));
      return kExitUsage;
    }
    std::printf("up/down: speed  left/right: steer  a/d: turret  space: stop  q: quit\n");
    Keys keys;
    while (!keys.quit && !g_interrupted) {
      const auto reply = conn.exchange(drive_request(keys.trans, keys.steer, keys.turret));
      if (!reply) {
        std::fputs("\n", stderr);  // off the status line
        return unreachable(conn);
      }
      const std::string state =
          (*reply)["ok"].get<bool>() ? "driving" : "refused: " + reply->value("error", std::string("no reason"));
      std::printf("\r\x1b[Ktrans %+.2f m/s  steer %+.2f rad/s  turret %+.2f rad/s  %s", keys.trans, keys.steer,
                  keys.turret, state.c_str());
      std::fflush(stdout);
      // Keys until the renewal is due; a key that changes the drive sends it at once.
      timespec due{};
      clock_gettime(CLOCK_MONOTONIC, &due);
      advance(due, kRenewS);
      for (long left = ms_until(due); left > 0 && !g_interrupted; left = ms_until(due)) {
        pollfd p{STDIN_FILENO, POLLIN, 0};
        if (::poll(&p, 1, static_cast<int>(left)) <= 0) continue;
        char buf[64];
        const ssize_t n = ::read(STDIN_FILENO, buf, sizeof buf);
        if (n == 0) keys.quit = true;  // the terminal went away
        for (ssize_t i = 0; i < n; ++i) keys.key(buf[i]);
        if (keys.escape == 0) break;
      }
    }
    std::printf("\n");
  }
  return stop_driving(conn, out);
}

const CLI::Validator kPlaceName(
    [](std::string& v) {
      const std::string bad = ctl::check_name(v);
      return bad.empty() ? bad : "'" + v + "' " + bad;
    },
    "NAME");

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"navctl: operate navd (teach, repeat, teleop, status) over its control socket.\n"
               "Exit status: 0 done; 1 navd refused (the reason on stderr); 2 bad command line;\n"
               "3 navd unreachable (no socket, no listener, no reply).",
               "navctl"};
  app.require_subcommand(1, 1);
  app.fallthrough();
  std::string socket_path = ctl::kDefaultSocket;
  Output out;
  app.add_option("--socket", socket_path, "navd's control socket (default " + std::string(ctl::kDefaultSocket) + ")")
      ->type_name("PATH");
  app.add_flag("--json", out.json, "print navd's reply as one JSON object");

  ctl::ControlRequest req;
  std::string verb, name;
  auto* status = app.add_subcommand("status", "navd's state, map, place, goal, link and camera");
  auto* teach = app.add_subcommand("teach", "start or stop teaching a route");
  teach->add_option("action", verb, "start or stop")->required()->check(CLI::IsMember({"start", "stop"}));
  auto* mark = app.add_subcommand("mark", "name the current place (navd picks place-N without NAME)");
  mark->add_option("name", name, "the place's name")->check(kPlaceName);
  auto* junction = app.add_subcommand("junction", "accept or reject the junction navd proposes");
  junction->add_option("action", verb, "accept or reject")->required()->check(CLI::IsMember({"accept", "reject"}));
  auto* repeat = app.add_subcommand("repeat", "repeat the taught route to a place");
  repeat->add_option("--to", name, "the goal place (default: the end of the route taught last)")
      ->check(kPlaceName)
      ->type_name("NAME");
  auto* stop = app.add_subcommand("stop", "stop everything, whatever navd is doing");
  auto* clear = app.add_subcommand("clear", "acknowledge a latched fault");
  auto* where = app.add_subcommand("where", "where navd believes the robot is");
  auto* maps = app.add_subcommand("maps", "the maps navd has");
  auto* drive = app.add_subcommand("drive", "teleop: one drive (navd stops it after 0.5 s), --for or --keys to keep it");
  double for_s = 0.0;
  bool keys = false;
  auto* o_trans = drive->add_option("--trans", req.trans, "translation speed, m/s (default 0)")
                      ->check(tools::real_in(-10, 10))
                      ->type_name("M_S");
  auto* o_steer = drive->add_option("--steer", req.steer, "steering rate, rad/s (default 0)")
                      ->check(tools::real_in(-10, 10))
                      ->type_name("RAD_S");
  auto* o_turret = drive->add_option("--turret", req.turret, "turret rate, rad/s (default 0)")
                       ->check(tools::real_in(-10, 10))
                       ->type_name("RAD_S");
  auto* o_for = drive->add_option("--for", for_s, "renew the drive every 0.1 s for SECONDS, then stop")
                    ->check(tools::real_in(0.1, 3600))
                    ->type_name("SECONDS");
  drive->add_flag("--keys", keys, "interactive: arrows speed and steer, a/d turret, space stops, q quits")
      ->excludes(o_trans)
      ->excludes(o_steer)
      ->excludes(o_turret)
      ->excludes(o_for);

  if (auto code = tools::parse(app, argc, argv)) return *code;

  using C = ctl::Command;
  const auto action_of = [](const std::string& v) {
    if (v == "start") return ctl::Action::start;
    if (v == "stop") return ctl::Action::stop;
    if (v == "accept") return ctl::Action::accept;
    return ctl::Action::reject;
  };
  const std::pair<CLI::App*, C> commands[] = {{status, C::status},     {teach, C::teach}, {mark, C::mark},
                                              {junction, C::junction}, {repeat, C::repeat}, {stop, C::stop},
                                              {clear, C::clear},       {where, C::where}, {maps, C::maps},
                                              {drive, C::drive}};
  for (const auto& [sub, command] : commands)
    if (sub->parsed()) req.command = command;
  if (!verb.empty()) req.action = action_of(verb);
  req.name.assign(name);

  Connection conn(socket_path);
  if (!conn.connect()) return unreachable(conn);
  if (req.command == C::drive && keys) return drive_keys(conn, out);
  if (req.command == C::drive && for_s > 0) return drive_for(conn, req, for_s, out);
  return one_request(conn, req, out);
}
