// The operator's states through the daemon, in process and dry: requests
// reach the navigator on the tracking loop and come back answered; a refused
// request leaves the state as it was; teleop is refused while the servo law
// drives; STOP and a latched fault end teaching or repeating, and after the
// fault is cleared navd is idle and does not move on its own. The operator's
// buttons and gamepad (through a FIFO carrying input_event records) do the
// same: TEACH toggles, MARK names, STOP stops from any state, the gamepad
// drives only with its deadman held, and a device that goes away stops it.
#include <doctest/doctest.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <functional>
#include <string>
#include <thread>

#include "daemon_config.hpp"
#include "input_fifo.hpp"
#include "pipeline/daemon.hpp"
#include "pipeline/operator_control.hpp"
#include "pipeline/operator_input.hpp"
#include "rt/clock.hpp"

namespace {

using namespace std::chrono_literals;
using pipeline::ModeRequest;
using pipeline::NavigatorStatus;
using testutil::eventually;

// A navigator with the operator states of the real one and none of its
// vision: teaching holds still (teleop drives), repeating drives forward.
class ModeNavigator final : public pipeline::Navigator {
 public:
  std::atomic<int> dawdle_ms{0};
  std::atomic<int> requests{0};

  pipeline::NavigatorOutput on_frame(const cv::Mat&, uint64_t seq, const pipeline::MarkerPredictions&,
                                     const pipeline::OdometrySample&, int64_t) override {
    if (const int ms = dawdle_ms.exchange(0)) std::this_thread::sleep_for(std::chrono::milliseconds(ms));
    pipeline::NavigatorOutput out;
    out.command.hold = mode_ != NavigatorStatus::Repeat;
    out.command.trans_mps = mode_ == NavigatorStatus::Repeat ? 0.2 : 0.0;
    out.command.frame_seq = seq;
    return out;
  }

  void request(const ModeRequest& q, pipeline::ModeReply& reply, int64_t) override {
    ++requests;
    auto refuse = [&](const char* why) { std::snprintf(reply.reason, sizeof reply.reason, "%s", why); };
    switch (q.kind) {
      case ModeRequest::TeachStart:
        if (mode_ != NavigatorStatus::Idle) return refuse("teach start: refused: not idle");
        mode_ = NavigatorStatus::Teach;
        break;
      case ModeRequest::Mark:
        if (mode_ != NavigatorStatus::Teach) return refuse("mark: refused: not teaching");
        std::snprintf(place_, sizeof place_, "%s", q.name[0] ? q.name : "place-1");
        break;
      case ModeRequest::Repeat:
        if (mode_ != NavigatorStatus::Idle) return refuse("repeat: refused: not idle");
        if (std::strcmp(q.name, "door") != 0) return refuse("repeat: refused: no place of that name in the map");
        mode_ = NavigatorStatus::Repeat;
        break;
      case ModeRequest::Stop:
        mode_ = NavigatorStatus::Idle;
        std::snprintf(note_, sizeof note_, "stopped: %s", q.reason);
        break;
      default:
        if (mode_ != NavigatorStatus::Teach) return refuse("refused: not teaching");
        mode_ = NavigatorStatus::Idle;
    }
    reply.ok = true;
  }

  void status(NavigatorStatus& out) const override {
    out = NavigatorStatus{};
    out.mode = mode_;
    out.has_map = true;
    std::memcpy(out.place, place_, sizeof place_);
    std::memcpy(out.note, note_, sizeof out.note);
  }

 private:
  NavigatorStatus::Mode mode_ = NavigatorStatus::Idle;  // tracking loop only
  char place_[pipeline::kNameChars + 1] = {};
  char note_[160] = {};
};

ModeRequest request(ModeRequest::Kind kind, const char* name = "") {
  ModeRequest q;
  q.kind = kind;
  std::snprintf(q.name, sizeof q.name, "%s", name);
  return q;
}

struct Rig {
  ModeNavigator* nav;
  std::unique_ptr<pipeline::Daemon> daemon;
  explicit Rig(pipeline::NavdConfig c = testutil::small_daemon_config()) {
    auto n = std::make_unique<ModeNavigator>();
    nav = n.get();
    daemon = std::make_unique<pipeline::Daemon>(c, fio::make_synthetic_source({160, 120, 50.0}), std::move(n));
    REQUIRE(daemon->start().ok());
  }
};

bool in(const pipeline::DaemonStatus& s, const char* state) { return s.state == state; }

}  // namespace

TEST_CASE("teach start, mark and stop reach the navigator; a refused request changes nothing") {
  Rig rig;
  pipeline::Daemon& d = *rig.daemon;
  CHECK(d.status().state == "idle");
  CHECK(d.navigate(request(ModeRequest::TeachStart)) == "");
  CHECK(d.status().state == "teach");
  const int before = rig.nav->requests;
  CHECK(d.navigate(request(ModeRequest::TeachStart)) == "teach start: refused: not idle");
  CHECK(rig.nav->requests == before + 1);
  CHECK(d.status().state == "teach");
  CHECK(d.navigate(request(ModeRequest::Mark, "door")) == "");
  CHECK(std::string(d.status().navigator.place) == "door");
  // Teleop is the operator's hand while teaching.
  CHECK(d.drive(0.1, 0.0, 0.0) == "");
  CHECK(d.navigate(request(ModeRequest::TeachStop)) == "");
  CHECK(d.status().state == "idle");
  CHECK(d.navigate(request(ModeRequest::Mark)) == "mark: refused: not teaching");
  CHECK(d.status().state == "idle");
}

TEST_CASE("the control socket's teach, mark, junction and repeat become navigator requests") {
  Rig rig;
  pipeline::Daemon& d = *rig.daemon;
  pipeline::control::ControlRequest q;
  q.command = pipeline::control::Command::repeat;
  q.name.assign("nowhere");
  auto r = pipeline::handle_request(d, q);
  CHECK(r["ok"] == false);
  CHECK(r["error"] == "repeat: refused: no place of that name in the map");
  q.command = pipeline::control::Command::teach;
  q.action = pipeline::control::Action::start;
  CHECK(pipeline::handle_request(d, q)["ok"] == true);
  q.command = pipeline::control::Command::status;
  CHECK(pipeline::handle_request(d, q)["state"] == "teach");
  q.command = pipeline::control::Command::junction;
  q.action = pipeline::control::Action::reject;
  CHECK(pipeline::handle_request(d, q)["ok"] == true);  // ModeNavigator: junction ends its teach
  q.command = pipeline::control::Command::status;
  CHECK(pipeline::handle_request(d, q)["state"] == "idle");
}

TEST_CASE("repeating: the servo law drives, teleop is refused, STOP stops it and navd is idle") {
  Rig rig;
  pipeline::Daemon& d = *rig.daemon;
  CHECK(d.navigate(request(ModeRequest::Repeat, "door")) == "");
  CHECK(d.status().state == "repeat");
  REQUIRE(eventually(d, [](const pipeline::DaemonStatus& s) { return s.servo.moving; }, 3000ms));
  CHECK(d.drive(0.1, 0.0, 0.0) == "refused: repeating a route (the servo law drives); `stop` first");
  CHECK(d.stop_motion() == "");
  CHECK(d.status().state == "idle");
  CHECK(std::string(d.status().navigator.note) == "stopped: operator STOP");
  CHECK(eventually(d, [](const pipeline::DaemonStatus& s) { return !s.servo.moving; }, 2000ms));
}

TEST_CASE("a latched fault ends a repeat; after clear navd is idle and does not move on its own") {
  pipeline::NavdConfig c = testutil::small_daemon_config();
  c.robot.link.motion_timeout_s = 1;
  Rig rig(c);
  pipeline::Daemon& d = *rig.daemon;
  REQUIRE(d.navigate(request(ModeRequest::Repeat, "door")) == "");
  REQUIRE(eventually(d, [](const pipeline::DaemonStatus& s) { return s.servo.moving; }, 3000ms));
  // The tracking loop stalls past the robot's motion timeout: a stall.
  rig.nav->dawdle_ms = 1600;
  REQUIRE(eventually(d, [](const pipeline::DaemonStatus& s) { return in(s, "fault"); }, 5000ms));
  CHECK(d.status().servo.fault == pipeline::Fault::Stall);
  // Every request but STOP is refused while the fault is latched.
  CHECK(d.navigate(request(ModeRequest::TeachStart)).rfind("refused: a fault is latched (stall", 0) == 0);
  // Supervision tells the navigator to stop.
  const auto period = std::chrono::nanoseconds(d.supervise_period_ns());
  for (int i = 0; i < 4; ++i) {
    std::this_thread::sleep_for(period);
    d.supervise();
  }
  CHECK(d.status().navigator.mode == NavigatorStatus::Idle);
  CHECK(std::string(d.status().navigator.note) == "stopped: fault: stall");
  REQUIRE(d.clear() == "");
  CHECK(d.status().state == "idle");
  std::this_thread::sleep_for(300ms);
  CHECK_FALSE(d.status().servo.moving);
}

namespace {

// Steps the operator input (as navd's control thread does) until pred holds.
bool input_until(pipeline::OperatorInput& input, pipeline::Daemon& d,
                 const std::function<bool(const pipeline::DaemonStatus&)>& pred, std::chrono::milliseconds within) {
  const auto until = std::chrono::steady_clock::now() + within;
  while (std::chrono::steady_clock::now() < until) {
    input.step(d, rt::now_ns());
    if (pred(d.status())) return true;
    std::this_thread::sleep_for(10ms);
  }
  return pred(d.status());
}

}  // namespace

TEST_CASE("buttons: TEACH toggles teaching, MARK names the place, STOP stops a repeat from any state") {
  Rig rig;
  pipeline::Daemon& d = *rig.daemon;
  testutil::Fifo box;
  pipeline::InputConfig ic;
  ic.device = box.path;
  pipeline::OperatorInput input(ic);
  REQUIRE(input.enabled());
  input.step(d, rt::now_ns());
  CHECK(input.fds().size() == 1);
  box.key(ic.map.teach, 1);
  box.key(ic.map.teach, 0);
  REQUIRE(input_until(input, d, [](const pipeline::DaemonStatus& s) { return in(s, "teach"); }, 2000ms));
  box.key(ic.map.mark, 1);
  box.key(ic.map.mark, 0);
  REQUIRE(input_until(input, d, [](const pipeline::DaemonStatus& s) { return s.navigator.place[0] != 0; }, 2000ms));
  CHECK(std::string(d.status().navigator.place) == "place-1");
  box.key(ic.map.teach, 1);
  REQUIRE(input_until(input, d, [](const pipeline::DaemonStatus& s) { return in(s, "idle"); }, 2000ms));
  // A repeat (by navctl), stopped by the button.
  REQUIRE(d.navigate(request(ModeRequest::Repeat, "door")) == "");
  REQUIRE(eventually(d, [](const pipeline::DaemonStatus& s) { return s.servo.moving; }, 3000ms));
  box.key(ic.map.stop, 1);
  REQUIRE(input_until(input, d, [](const pipeline::DaemonStatus& s) { return in(s, "idle"); }, 2000ms));
  CHECK(std::string(d.status().navigator.note) == "stopped: operator STOP");
  CHECK(eventually(d, [](const pipeline::DaemonStatus& s) { return !s.servo.moving; }, 1000ms));
  // Garbage on the device is refused and changes nothing.
  const char junk[] = "not an input_event record at all";
  box.bytes(junk, sizeof junk);
  for (int i = 0; i < 5; ++i) input.step(d, rt::now_ns());
  CHECK(d.status().state == "idle");
}

TEST_CASE("gamepad: drives while the deadman is held, stops on release and when the device goes away") {
  Rig rig;
  pipeline::Daemon& d = *rig.daemon;
  testutil::Fifo pad;
  pipeline::InputConfig ic;
  ic.gamepad = pad.path;
  pipeline::OperatorInput input(ic);
  REQUIRE(d.navigate(request(ModeRequest::TeachStart)) == "");
  input.step(d, rt::now_ns());
  const auto moving = [](const pipeline::DaemonStatus& s) { return s.servo.moving && s.servo.teleop; };
  const auto still = [](const pipeline::DaemonStatus& s) { return !s.servo.moving; };
  // The stick alone does nothing.
  pad.axis(ic.map.trans.code, -32768);
  CHECK_FALSE(input_until(input, d, moving, 400ms));
  pad.key(ic.map.deadman, 1);
  REQUIRE(input_until(input, d, moving, 2000ms));
  // Held still, the stick sends nothing: the input renews the drive, so
  // the robot keeps moving past the 0.5 s deadman.
  const auto until = std::chrono::steady_clock::now() + 900ms;
  while (std::chrono::steady_clock::now() < until) {
    input.step(d, rt::now_ns());
    std::this_thread::sleep_for(20ms);
  }
  CHECK(d.status().servo.moving);
  pad.key(ic.map.deadman, 0);
  CHECK(input_until(input, d, still, 2000ms));
  pad.key(ic.map.deadman, 1);
  REQUIRE(input_until(input, d, moving, 2000ms));
  pad.close_writer();  // unplugged
  CHECK(input_until(input, d, still, 2000ms));
  // And nothing renews the drive any more: the deadman runs out.
  CHECK(input_until(input, d, [](const pipeline::DaemonStatus& s) { return !s.servo.teleop; }, 2000ms));
}
