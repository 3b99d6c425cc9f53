// The control protocol and socket: every request parses to its fixed struct
// and back, every kind of malformed line gets its own reason, and over a real
// Unix socket, with the real navctl binary, commands round-trip, refusals
// exit 1 with the reason, several clients are served at once, clients that
// hang up mid-line, send over-long lines or stop reading never disturb the
// others, and a stale socket is reused while a live one is never stolen.
#include <doctest/doctest.h>

#include <grp.h>
#include <poll.h>
#include <pty.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <termios.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <mutex>
#include <stdexcept>
#include <thread>
#include <vector>

#include "pipeline/control_client.hpp"
#include "pipeline/control_protocol.hpp"
#include "pipeline/control_server.hpp"
#include "tool_run.hpp"

namespace ctl = pipeline::control;
using ctl::Command;

namespace {

ctl::ParseResult parse(const std::string& line) { return ctl::parse_request(line); }

// A fresh directory for sockets, removed with everything in it.
struct TempDir {
  std::string path;
  TempDir() {
    char tmpl[] = "/tmp/navd-control-XXXXXX";
    if (mkdtemp(tmpl) == nullptr) throw std::runtime_error("mkdtemp failed");
    path = tmpl;
  }
  ~TempDir() { std::filesystem::remove_all(path); }
  std::string operator/(const std::string& name) const { return path + "/" + name; }
};

// A stand-in for the daemon's state machine: remembers every request and
// answers like navd would, refusing what navd would refuse.
struct FakeNavd {
  std::mutex mutex;
  std::vector<ctl::ControlRequest> seen;
  bool teaching = false;
  int places = 0;

  ctl::Reply handle(const ctl::ControlRequest& r) {
    std::lock_guard lock(mutex);
    seen.push_back(r);
    switch (r.command) {
      case Command::status: {
        ctl::StatusReport s;
        s.state = teaching ? ctl::OperatorState::teach : ctl::OperatorState::idle;
        s.map = "hall";
        s.key_scenes = 12;
        s.link_up = true;
        s.camera_ok = true;
        s.link_quality = 0.975;
        return ctl::status_reply(s);
      }
      case Command::teach:
        if ((r.action == ctl::Action::start) == teaching)
          return ctl::refusal(teaching ? "already teaching" : "not teaching");
        teaching = r.action == ctl::Action::start;
        return ctl::ok_reply();
      case Command::mark: {
        ctl::Reply j = ctl::ok_reply();
        j["place"] = r.name.empty() ? "place-" + std::to_string(++places) : std::string(r.name.view());
        return j;
      }
      case Command::maps: {
        ctl::Reply j = ctl::ok_reply();
        j["maps"] = ctl::Reply::array({ctl::Reply{{"name", "hall"}, {"key_scenes", 12}},
                                       ctl::Reply{{"name", "lab"}, {"key_scenes", 3}}});
        return j;
      }
      case Command::where:
        throw std::runtime_error("no odometry yet");
      default:
        return ctl::ok_reply();
    }
  }

  std::vector<ctl::ControlRequest> requests() {
    std::lock_guard lock(mutex);
    return seen;
  }
};

// The control thread: a ControlServer polled until the test ends.
class ServerThread {
 public:
  explicit ServerThread(const std::string& path, const std::string& group = "") {
    auto opened = server_.open(path, group);
    if (!opened) throw std::runtime_error(opened.error().message);
    note_ = *opened;
    server_.set_log([this](std::string_view line) {
      std::lock_guard lock(log_mutex_);
      log_.emplace_back(line);
    });
    thread_ = std::thread([this] {
      while (!stop_) (void)server_.poll_once(10, [this](const ctl::ControlRequest& r) { return navd.handle(r); });
      server_.close();
    });
  }
  ~ServerThread() {
    stop_ = true;
    thread_.join();
  }
  const std::string& note() const { return note_; }
  bool logged(const std::string& part) {
    std::lock_guard lock(log_mutex_);
    for (const auto& l : log_)
      if (l.find(part) != std::string::npos) return true;
    return false;
  }
  FakeNavd navd;

 private:
  ctl::ControlServer server_;
  std::string note_;
  std::mutex log_mutex_;
  std::vector<std::string> log_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

// A raw client: bytes out, reply lines in.
class RawClient {
 public:
  explicit RawClient(const std::string& path) {
    fd_ = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    path.copy(a.sun_path, sizeof a.sun_path - 1);
    if (connect(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0)
      throw std::runtime_error("connect " + path + ": " + std::strerror(errno));
  }
  ~RawClient() { hang_up(); }
  void send(const std::string& bytes) {
    for (std::size_t sent = 0; sent < bytes.size();) {
      const ssize_t n = ::send(fd_, bytes.data() + sent, bytes.size() - sent, MSG_NOSIGNAL);
      if (n <= 0) throw std::runtime_error(std::string("send: ") + std::strerror(errno));
      sent += static_cast<std::size_t>(n);
    }
  }
  // The next reply line, or "" after timeout_ms or at end of stream.
  std::string line(int timeout_ms = 5000) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
    for (;;) {
      const auto nl = in_.find('\n');
      if (nl != std::string::npos) {
        std::string l = in_.substr(0, nl);
        in_.erase(0, nl + 1);
        return l;
      }
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(end - std::chrono::steady_clock::now());
      pollfd p{fd_, POLLIN, 0};
      if (left.count() <= 0 || poll(&p, 1, static_cast<int>(left.count())) <= 0) return {};
      char buf[4096];
      const ssize_t n = recv(fd_, buf, sizeof buf, 0);
      if (n <= 0) return {};
      in_.append(buf, static_cast<std::size_t>(n));
    }
  }
  ctl::Reply reply(int timeout_ms = 5000) {
    const std::string l = line(timeout_ms);
    INFO("reply line: " << l);
    REQUIRE(!l.empty());
    return ctl::Reply::parse(l);
  }
  // True once the server has closed this connection (reading what is left).
  bool closed_by_server(int timeout_ms) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
    char buf[65536];
    while (std::chrono::steady_clock::now() < end) {
      pollfd p{fd_, POLLIN, 0};
      if (poll(&p, 1, 100) <= 0) continue;
      const ssize_t n = recv(fd_, buf, sizeof buf, 0);
      if (n <= 0) return true;
    }
    return false;
  }
  void hang_up() {
    if (fd_ >= 0) close(fd_);
    fd_ = -1;
  }
  int fd() const { return fd_; }

 private:
  int fd_ = -1;
  std::string in_;
};

using testutil::Run;

Run navctl(const std::string& socket, std::vector<std::string> args) {
  args.insert(args.begin(), {"--socket", socket});
  return testutil::run_tool("navctl", args, 20000);
}

// A test with navd's control socket served in a fresh directory.
struct Served {
  TempDir dir;
  std::string sock = dir / "control.sock";
  ServerThread server{sock};
};

bool eventually(const std::function<bool()>& cond, int timeout_ms = 5000) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
  while (std::chrono::steady_clock::now() < end) {
    if (cond()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return cond();
}

}  // namespace

TEST_CASE("every command parses into its fixed request and request_line gives it back") {
  struct Case {
    const char* line;
    Command command;
    ctl::Action action;
    const char* name;
  };
  const Case cases[] = {
      {R"({"cmd":"status"})", Command::status, ctl::Action::none, ""},
      {R"({"cmd":"teach","action":"start"})", Command::teach, ctl::Action::start, ""},
      {R"({"cmd":"teach","action":"stop"})", Command::teach, ctl::Action::stop, ""},
      {R"({"cmd":"mark"})", Command::mark, ctl::Action::none, ""},
      {R"({"cmd":"mark","name":"door_2.left-A"})", Command::mark, ctl::Action::none, "door_2.left-A"},
      {R"({"cmd":"junction","action":"accept"})", Command::junction, ctl::Action::accept, ""},
      {R"({"cmd":"junction","action":"reject"})", Command::junction, ctl::Action::reject, ""},
      {R"({"cmd":"repeat","to":"place-1"})", Command::repeat, ctl::Action::none, "place-1"},
      {R"({"cmd":"repeat"})", Command::repeat, ctl::Action::none, ""},
      {R"({"cmd":"stop"})", Command::stop, ctl::Action::none, ""},
      {R"({"cmd":"clear"})", Command::clear, ctl::Action::none, ""},
      {R"({"cmd":"where"})", Command::where, ctl::Action::none, ""},
      {R"( { "cmd" : "maps" } )", Command::maps, ctl::Action::none, ""},
  };
  for (const Case& c : cases) {
    const auto r = parse(c.line);
    INFO(c.line << " -> " << r.error);
    REQUIRE(r.ok());
    CHECK(r.request.command == c.command);
    CHECK(r.request.action == c.action);
    CHECK(r.request.name.view() == c.name);
    const auto again = parse(ctl::request_line(r.request));
    REQUIRE(again.ok());
    CHECK(again.request == r.request);
  }

  const auto drive = parse(R"({"cmd":"drive","trans":0.3,"steer":-0.125,"turret":1,"id":"k-7"})");
  REQUIRE(drive.ok());
  CHECK(drive.request.command == Command::drive);
  CHECK(drive.request.trans == 0.3);
  CHECK(drive.request.steer == -0.125);
  CHECK(drive.request.turret == 1.0);
  CHECK(drive.request.id.kind == ctl::RequestId::Kind::text);
  CHECK(drive.request.id.text.view() == "k-7");
  CHECK(parse(ctl::request_line(drive.request)).request == drive.request);

  const auto numbered = parse(R"({"id":9007199254740993,"cmd":"stop"})");
  REQUIRE(numbered.ok());
  CHECK(numbered.request.id.number == 9007199254740993);
}

TEST_CASE("each malformed request gets a reason naming what is wrong") {
  const std::string long_name(65, 'a');
  const std::pair<std::string, std::string> cases[] = {
      {"status", "malformed JSON at byte 1: syntax error"},
      {R"({"cmd":"status")", "malformed JSON at byte 16: syntax error while parsing object - unexpected end of input"},
      {R"(["status"])", "request must be a JSON object, not an array"},
      {"{}", "missing field 'cmd'"},
      {R"({"cmd":5})", "field 'cmd' must be a string, not a number"},
      {R"({"cmd":"fly"})", "unknown command 'fly' (commands: status, drive"},
      {R"({"cmd":"status","verbose":true})", "status takes no field 'verbose'"},
      {R"({"cmd":"stop","to":"x"})", "stop takes no field 'to'"},
      {R"({"cmd":"drive","trans":0.3,"steer":0})", "missing field 'turret' (drive needs trans, steer and turret)"},
      {R"({"cmd":"drive","trans":"fast","steer":0,"turret":0})", "field 'trans' must be a number, not a string"},
      {R"({"cmd":"drive","trans":0,"steer":null,"turret":0})", "field 'steer' must be a number, not null"},
      {R"({"cmd":"drive","trans":0,"steer":0,"turret":1e999})", "malformed JSON: a number is out of range (not finite as a double)"},
      {R"({"cmd":"teach"})", "missing field 'action' (teach needs start or stop)"},
      {R"({"cmd":"teach","action":"pause"})", "field 'action' of teach must be start or stop, not 'pause'"},
      {R"({"cmd":"teach","action":1})", "field 'action' must be a string, not a number"},
      {R"({"cmd":"junction","action":"start"})", "field 'action' of junction must be accept or reject, not 'start'"},
      {R"({"cmd":"mark","name":"front door"})", "field 'name' has a bad character at byte 5"},
      {R"({"cmd":"mark","name":""})", "field 'name' is empty"},
      {R"({"cmd":"mark","name":"-door"})", "field 'name' must start with a letter or a digit"},
      {R"({"cmd":"mark","name":")" + long_name + R"("})", "field 'name' is 65 bytes long (at most 64)"},
      {R"({"cmd":"repeat","to":7})", "field 'to' must be a string, not a number"},
      {R"({"cmd":"stop","cmd":"drive"})", "field 'cmd' given twice"},
      {R"({"cmd":"status","id":[1]})", "field 'id' must be an integer or a string, not an array"},
      {R"({"cmd":"status","id":1.5})", "field 'id' must be an integer or a string, not a fractional number"},
      {R"({"cmd":"status","id":18446744073709551615})", "field 'id' is out of range"},
      {R"({"cmd":"status","id":"a\u0001"})", "field 'id' contains a control character"},
      {std::string(ctl::kMaxLineBytes + 1, ' '), "request line longer than 4096 bytes"},
  };
  for (const auto& [line, reason] : cases) {
    const auto r = parse(line);
    INFO(line << " -> " << r.error);
    CHECK(r.error.rfind(reason, 0) == 0);
    CHECK(r.error.find('\n') == std::string::npos);
  }
  // The id of a refused request is still known, so its reply carries it.
  const auto refused = parse(R"({"cmd":"fly","id":42})");
  CHECK(!refused.ok());
  CHECK(refused.request.id.number == 42);
}

TEST_CASE("reply lines: the id added, one line, invalid UTF-8 replaced, malformed replies made refusals") {
  ctl::RequestId id;
  id.kind = ctl::RequestId::Kind::number;
  id.number = 7;
  const auto ok = ctl::Reply::parse(ctl::reply_line(ctl::ok_reply(), id));
  CHECK(ok["ok"] == true);
  CHECK(ok["id"] == 7);

  const std::string refused = ctl::reply_line(ctl::refusal("no map\nopen"), ctl::RequestId{});
  CHECK(refused == "{\"ok\":false,\"error\":\"no map open\"}\n");

  ctl::Reply bad_utf8 = ctl::ok_reply();
  bad_utf8["map"] = std::string("h\xff" "ll");
  const std::string line = ctl::reply_line(bad_utf8, ctl::RequestId{});
  CHECK(ctl::Reply::parse(line)["map"] == "h\xef\xbf\xbdll");

  CHECK(ctl::Reply::parse(ctl::reply_line(ctl::Reply{{"state", "idle"}}, id))["error"] ==
        "internal error: navd built a reply without a boolean \"ok\"");
  CHECK(ctl::Reply::parse(ctl::reply_line(ctl::Reply{{"ok", false}}, id))["error"] ==
        "internal error: navd refused without a reason");
}

TEST_CASE("status replies carry the contract's keys in the contract's order") {
  ctl::StatusReport s;
  s.state = ctl::OperatorState::fault;
  s.fault = "robot link lost";
  s.link_quality = 0.5;
  const ctl::Reply j = ctl::status_reply(s);
  std::vector<std::string> keys;
  for (const auto& [k, v] : j.items()) keys.push_back(k);
  CHECK(keys == std::vector<std::string>{"ok", "state", "map", "key_scenes", "place", "goal", "link_up", "camera_ok",
                                         "fault", "link_quality"});
  CHECK(j["state"] == "fault");
  CHECK(j["map"].is_null());
  CHECK(j["fault"] == "robot link lost");
}

TEST_CASE("the line framer: chunks, CRLF, blank lines, an over-long line reported once and skipped") {
  ctl::LineFramer f;
  std::vector<std::string> lines;
  int overlong = 0;
  const auto feed = [&](const std::string& s) {
    f.feed(s.data(), s.size(), [&](std::string_view l) { lines.emplace_back(l); }, [&] { ++overlong; });
  };
  feed("{\"cmd\":");
  CHECK(f.partial());
  feed("\"stop\"}\r\n\n   \n{\"cmd\":\"status\"}\n");
  CHECK(!f.partial());
  CHECK(lines == std::vector<std::string>{"{\"cmd\":\"stop\"}", "{\"cmd\":\"status\"}"});
  feed(std::string(ctl::kMaxLineBytes, 'x'));
  CHECK(overlong == 0);
  feed(std::string(3 * ctl::kMaxLineBytes, 'y'));
  CHECK(overlong == 1);
  feed("z\n{\"cmd\":\"clear\"}\n");
  CHECK(overlong == 1);
  CHECK(lines.back() == "{\"cmd\":\"clear\"}");
  CHECK(lines.size() == 3);
}

TEST_CASE_FIXTURE(Served, "navctl round-trips every command through a real socket") {

  const Run status = navctl(sock, {"status"});
  CHECK(status.code == 0);
  CHECK(status.out ==
        "state:        idle\n"
        "map:          hall\n"
        "key_scenes:   12\n"
        "place:        -\n"
        "goal:         -\n"
        "link_up:      yes\n"
        "camera_ok:    yes\n"
        "fault:        -\n"
        "link_quality: 0.975\n");

  const Run json = navctl(sock, {"--json", "status"});
  CHECK(json.code == 0);
  const auto j = ctl::Reply::parse(json.out);
  for (const char* key : {"state", "map", "key_scenes", "place", "goal", "link_up", "camera_ok", "fault", "link_quality"})
    CHECK_MESSAGE(j.contains(key), key);

  CHECK(navctl(sock, {"teach", "start"}).code == 0);
  CHECK(navctl(sock, {"status", "--json"}).out.find("\"state\":\"teach\"") != std::string::npos);
  const Run marked = navctl(sock, {"mark"});
  CHECK(marked.out == "place: place-1\n");
  CHECK(navctl(sock, {"mark", "door"}).out == "place: door\n");
  CHECK(navctl(sock, {"teach", "stop"}).code == 0);
  CHECK(navctl(sock, {"junction", "accept"}).out == "ok\n");
  CHECK(navctl(sock, {"repeat", "--to", "door"}).code == 0);
  CHECK(navctl(sock, {"stop"}).code == 0);
  CHECK(navctl(sock, {"clear"}).code == 0);
  CHECK(navctl(sock, {"maps"}).out == "maps:\n  name: hall, key_scenes: 12\n  name: lab, key_scenes: 3\n");
  CHECK(navctl(sock, {"drive", "--trans", "0.3", "--steer", "-0.2", "--turret", "0.1"}).code == 0);

  const auto seen = server.navd.requests();
  const ctl::ControlRequest* drive = nullptr;
  const ctl::ControlRequest* repeat = nullptr;
  for (const auto& r : seen) {
    if (r.command == Command::drive) drive = &r;
    if (r.command == Command::repeat) repeat = &r;
  }
  REQUIRE(drive != nullptr);
  CHECK(drive->trans == 0.3);
  CHECK(drive->steer == -0.2);
  CHECK(drive->turret == 0.1);
  REQUIRE(repeat != nullptr);
  CHECK(repeat->name.view() == "door");
}

TEST_CASE("navctl: a refused command exits 1 with navd's reason; bad usage exits 2; no navd exits 3") {
  TempDir dir;
  const std::string sock = dir / "control.sock";
  {
    ServerThread server(sock);
    const Run refused = navctl(sock, {"teach", "stop"});
    CHECK(refused.code == 1);
    CHECK(refused.err == "navctl: not teaching\n");
    CHECK(refused.out.empty());
    const Run refused_json = navctl(sock, {"--json", "teach", "stop"});
    CHECK(refused_json.code == 1);
    CHECK(refused_json.out == "{\"ok\":false,\"error\":\"not teaching\"}\n");
    // A handler that throws is a refusal, not a dead server.
    const Run thrown = navctl(sock, {"where"});
    CHECK(thrown.code == 1);
    CHECK(thrown.err == "navctl: internal error: no odometry yet\n");
    CHECK(navctl(sock, {"status"}).code == 0);

    CHECK(navctl(sock, {"teach", "pause"}).code == 2);
    CHECK(navctl(sock, {"mark", "front door"}).code == 2);
    CHECK(navctl(sock, {"drive", "--trans", "nan"}).code == 2);
    CHECK(navctl(sock, {"drive", "--keys", "--trans", "0.1"}).code == 2);
    CHECK(navctl(sock, {"fly"}).code == 2);
    CHECK(navctl(sock, {}).code == 2);
  }
  // The server closed: the socket file is gone.
  const Run gone = navctl(sock, {"status"});
  CHECK(gone.code == 3);
  CHECK(gone.err == "navctl: " + sock + ": no navd listening (connect: No such file or directory)\n");
}

TEST_CASE_FIXTURE(Served, "navctl drive --for renews the drive every 0.1 s, then sends a zero drive") {
  const Run run = navctl(sock, {"drive", "--trans", "0.25", "--for", "0.5"});
  CHECK(run.code == 0);
  const auto seen = server.navd.requests();
  REQUIRE(seen.size() == 6);
  for (std::size_t i = 0; i < 5; ++i) {
    CHECK(seen[i].command == Command::drive);
    CHECK(seen[i].trans == 0.25);
  }
  CHECK(seen.back().command == Command::drive);
  CHECK(seen.back().trans == 0.0);
}

TEST_CASE_FIXTURE(Served, "navctl drive --for, terminated: a zero drive still ends it, exit 128 + SIGTERM") {
  testutil::ChildProcess p(testutil::bin("navctl"), {"--socket", sock, "drive", "--trans", "0.2", "--for", "60"});
  CHECK(eventually([&] { return server.navd.requests().size() >= 3; }));
  p.signal(SIGTERM);
  CHECK(p.wait(10000) == 128 + SIGTERM);
  const auto seen = server.navd.requests();
  CHECK(seen.size() < 100);
  CHECK(seen.front().trans == 0.2);
  CHECK(seen.back().command == Command::drive);
  CHECK(seen.back().trans == 0.0);
}

TEST_CASE_FIXTURE(Served, "malformed lines on one connection each get their reason, in order, and the connection stays usable") {
  RawClient c(sock);
  c.send("garbage\n{\"cmd\":\"fly\",\"id\":1}\n\n{\"cmd\":\"drive\",\"trans\":0.1,\"id\":\"two\"}\n"
         "\xff\xfe\n{\"cmd\":\"status\",\"id\":3}\n");
  auto r = c.reply();
  CHECK(r["ok"] == false);
  CHECK(r["error"].get<std::string>().rfind("malformed JSON at byte 1", 0) == 0);
  r = c.reply();
  CHECK(r["id"] == 1);
  CHECK(r["error"].get<std::string>().rfind("unknown command 'fly'", 0) == 0);
  r = c.reply();
  CHECK(r["id"] == "two");
  CHECK(r["error"] == "missing field 'steer' (drive needs trans, steer and turret)");
  r = c.reply();
  CHECK(r["error"].get<std::string>().rfind("malformed JSON at byte 1", 0) == 0);
  r = c.reply();
  CHECK(r["ok"] == true);
  CHECK(r["id"] == 3);
  CHECK(server.logged("refused a malformed request: malformed JSON at byte 1"));
  // Only the valid request reached the daemon.
  CHECK(server.navd.requests().size() == 1);
}

TEST_CASE_FIXTURE(Served, "two clients at once: a half-sent line on one does not hold up the other") {
  RawClient slow(sock), quick(sock);
  slow.send("{\"cmd\":\"teach\",");
  quick.send("{\"cmd\":\"status\",\"id\":\"q\"}\n");
  CHECK(quick.reply()["id"] == "q");
  CHECK(slow.line(200).empty());
  slow.send("\"action\":\"start\",\"id\":\"s\"}\n");
  const auto r = slow.reply();
  CHECK(r["ok"] == true);
  CHECK(r["id"] == "s");
}

TEST_CASE_FIXTURE(Served, "a client that hangs up mid-line is forgotten; its half request never reaches the daemon") {
  {
    RawClient c(sock);
    c.send("{\"cmd\":\"stop\"}\n{\"cmd\":\"drive\",\"trans\":0.3,\"st");
    CHECK(c.reply()["ok"] == true);
  }
  CHECK(eventually([&] { return server.logged("hung up mid-line"); }));
  CHECK(server.navd.requests().size() == 1);
  CHECK(navctl(sock, {"status"}).code == 0);
  // A client that sends and half-closes still gets its replies.
  RawClient h(sock);
  h.send("{\"cmd\":\"stop\",\"id\":5}\n");
  shutdown(h.fd(), SHUT_WR);
  CHECK(h.reply()["id"] == 5);
  CHECK(h.closed_by_server(5000));
}

TEST_CASE_FIXTURE(Served, "an over-long line gets one refusal, is skipped to its end, and the connection goes on") {
  RawClient c(sock);
  c.send(std::string(20000, '{'));
  const auto r = c.reply();
  CHECK(r["ok"] == false);
  CHECK(r["error"] == "request line longer than 4096 bytes; ignored up to its end");
  c.send(std::string(5000, '}') + "\n{\"cmd\":\"status\",\"id\":8}\n");
  const auto next = c.reply();
  CHECK(next["ok"] == true);
  CHECK(next["id"] == 8);
  CHECK(c.line(200).empty());  // one refusal for the whole over-long line
}

TEST_CASE_FIXTURE(Served, "a client that does not read its replies is dropped without holding up the others") {
  RawClient hog(sock);
  // Enough requests that their replies overflow the socket buffer and the
  // server's bound; the hog reads none of them while sending.
  std::string burst;
  for (int i = 0; i < 400; ++i) burst += "{\"cmd\":\"status\"}\n";
  for (int round = 0; round < 100 && !server.logged("does not read its replies"); ++round) {
    if (send(hog.fd(), burst.data(), burst.size(), MSG_NOSIGNAL | MSG_DONTWAIT) < 0 && errno != EAGAIN) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  CHECK(eventually([&] { return server.logged("does not read its replies"); }));
  CHECK(navctl(sock, {"status"}).code == 0);
  CHECK(hog.closed_by_server(10000));
}

TEST_CASE_FIXTURE(Served, "more clients than the server takes: the extra one is told why and closed") {
  std::vector<std::unique_ptr<RawClient>> clients;
  for (std::size_t i = 0; i < ctl::ControlServer::kMaxClients; ++i) {
    clients.push_back(std::make_unique<RawClient>(sock));
    clients.back()->send("{\"cmd\":\"status\"}\n");
    REQUIRE(clients.back()->reply()["ok"] == true);
  }
  RawClient extra(sock);
  const auto r = extra.reply();
  CHECK(r["error"] == "navd already has 16 control clients; try again later");
  CHECK(extra.closed_by_server(5000));
  clients.pop_back();
  CHECK(eventually([&] { return navctl(sock, {"status"}).code == 0; }));
}

// A peer on a real socket that answers each request line with the next of
// its scripted byte strings, sent in two pieces; an empty string means say
// nothing. A client that closes is waited for on a new connection, and the
// peer hangs up once its script has run out.
struct ScriptedPeer {
  explicit ScriptedPeer(const std::string& path, std::vector<std::string> script) {
    listener = socket(AF_UNIX, SOCK_STREAM, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    path.copy(a.sun_path, sizeof a.sun_path - 1);
    REQUIRE(bind(listener, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0);
    REQUIRE(listen(listener, 1) == 0);
    thread = std::thread([this, script = std::move(script)] {
      int c = accept(listener, nullptr, nullptr);
      std::string in;
      char buf[4096];
      for (const std::string& answer : script) {
        while (in.find('\n') == std::string::npos) {
          const ssize_t n = recv(c, buf, sizeof buf, 0);
          if (n > 0) {
            in.append(buf, static_cast<std::size_t>(n));
            continue;
          }
          close(c);
          in.clear();
          if ((c = accept(listener, nullptr, nullptr)) < 0) return;
        }
        in.erase(0, in.find('\n') + 1);
        const std::size_t half = answer.size() / 2;
        send(c, answer.data(), half, MSG_NOSIGNAL);
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
        send(c, answer.data() + half, answer.size() - half, MSG_NOSIGNAL);
      }
      close(c);
    });
  }
  ~ScriptedPeer() {
    shutdown(listener, SHUT_RDWR);
    thread.join();
    close(listener);
  }
  int listener = -1;
  std::thread thread;
};

TEST_CASE("the control client: a reply in pieces; garbage, silence and a hang-up each named and the connection closed") {
  TempDir dir;
  const std::string sock = dir / "control.sock";
  ctl::ControlClient client;
  CHECK(!client.connect(sock));
  CHECK(client.error() == sock + ": no navd listening (connect: No such file or directory)");
  CHECK(!client.exchange(ctl::ControlRequest{}));
  CHECK(client.error() == sock + ": not connected");

  ScriptedPeer peer(sock, {"{\"ok\":true,\"state\":\"idle\"}\n", "[1,2]\n", "", "{\"ok\":true}\n", "{\"ok\":fals"});
  ctl::ControlRequest status;
  status.command = ctl::Command::status;
  REQUIRE(client.connect(sock));
  const auto reply = client.exchange(status, 2000);
  REQUIRE(reply);
  CHECK((*reply)["state"] == "idle");
  CHECK(!client.exchange(status, 2000));
  CHECK(client.error() == sock + ": navd sent a reply that is not a JSON object with \"ok\"");
  CHECK(!client.connected());
  CHECK(!client.exchange(status));
  CHECK(client.error() == sock + ": not connected");

  REQUIRE(client.connect(sock));
  CHECK(!client.exchange(status, 100));
  CHECK(client.error() == sock + ": no reply from navd within 100 ms");
  CHECK(!client.connected());
  REQUIRE(client.connect(sock));
  CHECK(client.exchange(status, 2000));
  CHECK(!client.exchange(status, 2000));
  CHECK(client.error() == sock + ": navd closed the connection without replying");
  CHECK(!client.connected());
}

TEST_CASE("open: a stale socket file is replaced, a live one is refused, a plain file is never removed") {
  TempDir dir;
  const std::string sock = dir / "control.sock";
  {
    // What a crashed navd leaves: a bound socket file nobody listens on.
    const int fd = socket(AF_UNIX, SOCK_STREAM, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    sock.copy(a.sun_path, sizeof a.sun_path - 1);
    REQUIRE(bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0);
    close(fd);
  }
  {
    ServerThread first(sock);
    CHECK(first.note().find("replaced a stale socket file") != std::string::npos);
    ctl::ControlServer second;
    const auto refused = second.open(sock, "");
    REQUIRE(!refused.ok());
    CHECK(refused.error().message == "another navd is listening on " + sock);
    CHECK(navctl(sock, {"status"}).code == 0);
  }
  CHECK(!std::filesystem::exists(sock));  // close() unlinks

  const std::string plain = dir / "not-a-socket";
  std::ofstream(plain) << "keep me\n";
  ctl::ControlServer s;
  const auto r = s.open(plain, "");
  REQUIRE(!r.ok());
  CHECK(r.error().message == plain + " exists and is not a socket; not replacing it");
  CHECK(std::filesystem::file_size(plain) == 8);
}

TEST_CASE("open: mode 0660, the group when it exists, a missing parent made, a missing group noted") {
  TempDir dir;
  const std::string sock = dir / "run/control.sock";  // run/ does not exist yet
  const group* nogroup = getgrnam("nogroup");
  REQUIRE(nogroup != nullptr);
  const gid_t gid = nogroup->gr_gid;
  {
    ctl::ControlServer s;
    const auto opened = s.open(sock, "nogroup");
    REQUIRE_MESSAGE(opened.ok(), (opened.ok() ? std::string() : opened.error().message));
    struct stat st {};
    REQUIRE(stat(sock.c_str(), &st) == 0);
    CHECK(S_ISSOCK(st.st_mode));
    CHECK((st.st_mode & 07777) == 0660);
    if (geteuid() == 0) {
      CHECK(opened.value().empty());
      CHECK(st.st_gid == gid);
    }
  }
  ctl::ControlServer s;
  const auto opened = s.open(sock, "navd-no-such-group");
  REQUIRE(opened.ok());
  CHECK(opened.value() == "group 'navd-no-such-group' does not exist; " + sock + " keeps navd's own group (mode 0660)");

  ctl::ControlServer deep;
  const auto too_deep = deep.open(dir / "a/b/control.sock", "");
  REQUIRE(!too_deep.ok());
  CHECK(too_deep.error().message ==
        "cannot create the control socket's directory " + (dir / "a/b") + " (mkdir: No such file or directory)");
}

namespace {

// navctl drive --keys on a real pseudo-terminal, as a person would run it.
struct KeysSession {
  pid_t pid = -1;
  int master = -1;
  explicit KeysSession(const std::string& sock) {
    const std::string bin = testutil::bin("navctl");
    pid = forkpty(&master, nullptr, nullptr, nullptr);
    if (pid < 0) throw std::runtime_error("forkpty failed");
    if (pid == 0) {
      execl(bin.c_str(), bin.c_str(), "--socket", sock.c_str(), "drive", "--keys", static_cast<char*>(nullptr));
      _exit(127);
    }
  }
  ~KeysSession() {
    if (pid > 0 && waitpid(pid, nullptr, WNOHANG) == 0) {
      kill(pid, SIGKILL);
      waitpid(pid, nullptr, 0);
    }
    close(master);
  }
  void type(const std::string& keys) { REQUIRE(write(master, keys.data(), keys.size()) == ssize_t(keys.size())); }
  // Waits for exit, reading the terminal meanwhile (a full pty would block navctl).
  int wait_exit() {
    const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(10);
    while (std::chrono::steady_clock::now() < end) {
      int status = 0;
      if (waitpid(pid, &status, WNOHANG) == pid) {
        pid = -1;
        return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
      }
      char buf[1024];
      pollfd p{master, POLLIN, 0};
      // Once navctl has closed the terminal, poll returns at once: pace the loop.
      if (poll(&p, 1, 10) <= 0 || read(master, buf, sizeof buf) <= 0)
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return -1;
  }
  bool terminal_cooked() const {
    termios t{};
    return tcgetattr(master, &t) == 0 && (t.c_lflag & ICANON) && (t.c_lflag & ECHO);
  }
};

bool saw_drive(FakeNavd& navd, double trans, double steer, double turret) {
  for (const auto& r : navd.requests())
    if (r.command == Command::drive && r.trans == trans && r.steer == steer && r.turret == turret) return true;
  return false;
}

}  // namespace

TEST_CASE_FIXTURE(Served, "navctl drive --keys: arrows and a/d change the drive, space stops, q quits, the terminal is restored") {
  {
    KeysSession keys(sock);
    CHECK(eventually([&] { return saw_drive(server.navd, 0, 0, 0); }));
    CHECK(!keys.terminal_cooked());
    keys.type("\x1b[A\x1b[A\x1b[D");
    CHECK(eventually([&] { return saw_drive(server.navd, 0.1, 0.1, 0); }));
    keys.type("a");
    CHECK(eventually([&] { return saw_drive(server.navd, 0.1, 0.1, 0.1); }));
    keys.type(" ");
    const std::size_t before = server.navd.requests().size();
    CHECK(eventually([&] { return server.navd.requests().size() > before + 2; }));  // renewed while idle
    keys.type("\x1b[B\x1bOC");  // down, and right as terminals in application mode send it
    CHECK(eventually([&] { return saw_drive(server.navd, -0.05, -0.1, 0); }));
    keys.type("q");
    CHECK(keys.wait_exit() == 0);
    CHECK(keys.terminal_cooked());
    const auto last = server.navd.requests().back();
    CHECK(last.command == Command::drive);
    CHECK((last.trans == 0 && last.steer == 0 && last.turret == 0));
  }
  {
    // Ctrl-C: the terminal's interrupt, not a key navctl reads.
    KeysSession keys(sock);
    keys.type("\x1b[A");
    CHECK(eventually([&] { return saw_drive(server.navd, 0.05, 0, 0); }));
    keys.type("\x03");
    CHECK(keys.wait_exit() == 128 + SIGINT);
    CHECK(keys.terminal_cooked());
    const auto last = server.navd.requests().back();
    CHECK((last.command == Command::drive && last.trans == 0));
  }
}
