// Operator input through a FIFO carrying input_event records (no uinput
// here): every button, the gamepad's axes with the deadman held and
// released, torn and garbage records refused without acting on their frame,
// the writer closing (device lost, teleop stopped) and a new FIFO at the
// path (reopened with backoff), and no allocation once open.
#include <doctest/doctest.h>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstring>
#include <string>
#include <vector>

#include "alloc_counter.hpp"
#include "input_fifo.hpp"
#include "fio/input_device.hpp"
#include "rt/clock.hpp"

namespace {

constexpr int64_t kMs = 1'000'000;

using testutil::Fifo;

std::vector<fio::OperatorEvent> step(fio::InputReader& r, int64_t now_ns) {
  const auto events = r.poll(now_ns);
  return {events.begin(), events.end()};
}

std::vector<fio::OperatorEvent> of_kind(const std::vector<fio::OperatorEvent>& all, fio::OperatorEvent::Kind k) {
  std::vector<fio::OperatorEvent> out;
  for (const auto& e : all)
    if (e.kind == k) out.push_back(e);
  return out;
}

// A reader on the FIFO, opened: its first step says so.
void open_reader(fio::InputReader& r) {
  const auto first = step(r, 0);
  REQUIRE(first.size() == 1);
  CHECK(first[0].kind == fio::OperatorEvent::Opened);
  CHECK(std::string(first[0].detail).find("not an evdev device") != std::string::npos);
  CHECK(r.is_open());
  CHECK_FALSE(r.is_evdev());
}

}  // namespace

TEST_CASE("each button is one event on its press; releases, autorepeat and unmapped keys are not events") {
  Fifo fifo;
  fio::InputMap map;
  map.teach = KEY_F1;
  map.mark = KEY_F2;
  map.repeat = KEY_F3;
  map.stop = BTN_EAST;
  fio::InputReader reader(fifo.path, map);
  open_reader(reader);

  const struct {
    unsigned code;
    fio::OperatorButton button;
  } cases[] = {{KEY_F1, fio::OperatorButton::Teach},
               {KEY_F2, fio::OperatorButton::Mark},
               {KEY_F3, fio::OperatorButton::Repeat},
               {BTN_EAST, fio::OperatorButton::Stop}};
  for (const auto& c : cases) {
    CAPTURE(fio::operator_button_name(c.button));
    fifo.key(c.code, 1);
    fifo.key(c.code, 2);  // held: autorepeat
    fifo.key(c.code, 0);
    const auto events = step(reader, 1 * kMs);
    REQUIRE(events.size() == 1);
    CHECK(events[0].kind == fio::OperatorEvent::Button);
    CHECK(events[0].button == c.button);
  }
  fifo.key(KEY_A, 1);
  fifo.key(KEY_A, 0);
  CHECK(step(reader, 2 * kMs).empty());
  CHECK(reader.counters().buttons == 4);
  CHECK(reader.counters().refused == 0);

  // Two presses in one frame are two events, in the frame's order.
  fifo.record(EV_KEY, KEY_F2, 1);
  fifo.record(EV_KEY, BTN_EAST, 1);
  fifo.syn();
  const auto both = step(reader, 3 * kMs);
  REQUIRE(both.size() == 2);
  CHECK(both[0].button == fio::OperatorButton::Mark);
  CHECK(both[1].button == fio::OperatorButton::Stop);
}

TEST_CASE("the gamepad drives only while its deadman is held, through scale and deadzone") {
  Fifo fifo;
  fio::InputMap map;  // defaults: ABS_Y trans -0.3, ABS_X steer -0.5, ABS_RX turret -0.5, deadzone 0.15, BTN_TL
  fio::InputReader reader(fifo.path, map);
  open_reader(reader);

  // Stick forward without the deadman: nothing.
  fifo.axis(ABS_Y, -32768);
  CHECK(step(reader, 1 * kMs).empty());
  CHECK_FALSE(reader.teleop().deadman);
  CHECK(reader.teleop().command.trans_mps == 0.0);

  // Deadman pressed: full forward at the scale's speed.
  fifo.key(BTN_TL, 1);
  auto ev = of_kind(step(reader, 2 * kMs), fio::OperatorEvent::Teleop);
  REQUIRE(ev.size() == 1);
  CHECK(ev[0].teleop.deadman);
  CHECK(ev[0].teleop.command.trans_mps == doctest::Approx(0.3).epsilon(1e-4));
  CHECK(ev[0].teleop.command.steer_radps == 0.0);

  // Half left on the steering stick: (0.5 - 0.15) / 0.85 of 0.5 rad/s, positive (counter-clockwise).
  fifo.axis(ABS_X, -16384);
  ev = of_kind(step(reader, 3 * kMs), fio::OperatorEvent::Teleop);
  REQUIRE(ev.size() == 1);
  CHECK(ev[0].teleop.command.steer_radps == doctest::Approx(0.35 / 0.85 * 0.5).epsilon(1e-3));
  CHECK(ev[0].teleop.command.trans_mps == doctest::Approx(0.3).epsilon(1e-4));

  // Turret stick inside the deadzone: no change, so no event.
  fifo.axis(ABS_RX, 3000);
  CHECK(of_kind(step(reader, 4 * kMs), fio::OperatorEvent::Teleop).empty());
  CHECK(reader.teleop().command.turret_radps == 0.0);
  fifo.axis(ABS_RX, 32767);
  ev = of_kind(step(reader, 5 * kMs), fio::OperatorEvent::Teleop);
  REQUIRE(ev.size() == 1);
  CHECK(ev[0].teleop.command.turret_radps == doctest::Approx(-0.5).epsilon(1e-4));

  // Deadman released: zero, whatever the sticks say.
  fifo.key(BTN_TL, 0);
  ev = of_kind(step(reader, 6 * kMs), fio::OperatorEvent::Teleop);
  REQUIRE(ev.size() == 1);
  CHECK_FALSE(ev[0].teleop.deadman);
  CHECK(ev[0].teleop.command.trans_mps == 0.0);
  CHECK(ev[0].teleop.command.steer_radps == 0.0);
  CHECK(ev[0].teleop.command.turret_radps == 0.0);

  // Without a deadman in the map the axes never drive.
  map.deadman = -1;
  Fifo other;
  fio::InputReader no_deadman(other.path, map);
  open_reader(no_deadman);
  other.key(BTN_TL, 1);
  other.axis(ABS_Y, -32768);
  CHECK(step(no_deadman, 1 * kMs).empty());
  CHECK_FALSE(no_deadman.teleop().deadman);
}

TEST_CASE("a torn record is refused and its frame discarded; the next frame is read") {
  Fifo fifo;
  fio::InputReader reader(fifo.path, fio::InputMap{});
  open_reader(reader);

  // A press, then ten bytes of a record: the press's frame is not trusted.
  fifo.record(EV_KEY, KEY_SPACE, 1);
  input_event half{};
  half.type = EV_SYN;
  fifo.bytes(&half, 10);
  auto events = step(reader, 1 * kMs);
  REQUIRE(events.size() == 1);
  CHECK(events[0].kind == fio::OperatorEvent::Refused);
  CHECK(std::string(events[0].detail) ==
        fifo.path + ": short read: 10 bytes of a " + std::to_string(sizeof(input_event)) +
            "-byte input_event record; frame discarded");
  fifo.syn();
  CHECK(step(reader, 2 * kMs).empty());

  fifo.key(KEY_SPACE, 1);
  events = step(reader, 3 * kMs);
  REQUIRE(events.size() == 1);
  CHECK(events[0].kind == fio::OperatorEvent::Button);
  CHECK(events[0].button == fio::OperatorButton::Stop);
  CHECK(reader.is_open());
}

TEST_CASE("unknown types and garbage are refused by name, release the deadman, and never act") {
  Fifo fifo;
  fio::InputReader reader(fifo.path, fio::InputMap{});
  open_reader(reader);
  fifo.key(BTN_TL, 1);
  fifo.axis(ABS_Y, -32768);
  step(reader, 1 * kMs);
  REQUIRE(reader.teleop().deadman);

  const auto refused_with = [&](const std::string& expected) {
    const auto events = step(reader, 2 * kMs);
    const auto refused = of_kind(events, fio::OperatorEvent::Refused);
    REQUIRE(refused.size() == 1);
    CHECK(refused[0].count == 1);
    CHECK(std::string(refused[0].detail) == fifo.path + ": " + expected);
    CHECK(of_kind(events, fio::OperatorEvent::Button).empty());
    CHECK_FALSE(reader.teleop().deadman);
    CHECK(reader.teleop().command.trans_mps == 0.0);
    CHECK(reader.is_open());
  };

  fifo.record(EV_KEY, KEY_T, 1);
  fifo.record(0x09, 0x42, 7);
  fifo.syn();
  refused_with("unknown event type 0x9 (code 0x42): frame discarded");

  fifo.key(BTN_TL, 1);
  step(reader, 3 * kMs);
  REQUIRE(reader.teleop().deadman);
  fifo.record(EV_KEY, KEY_M, 7);
  fifo.syn();
  refused_with("garbage EV_KEY record (code 0x32, value 7): frame discarded");

  fifo.record(EV_KEY, KEY_R, 1, 5'000'000);
  fifo.syn();
  refused_with("garbage record (type 0x1 code 0x13, microseconds 5000000): frame discarded");

  fifo.record(EV_ABS, 0x70, 1);
  fifo.syn();
  refused_with("garbage EV_ABS record (code 0x70): frame discarded");

  fifo.record(EV_SYN, SYN_DROPPED, 0);
  fifo.syn();
  refused_with("the kernel dropped events (SYN_DROPPED): frame discarded, deadman released");

  // A burst of garbage is one event counting every record.
  std::vector<unsigned char> noise(sizeof(input_event) * 20, 0xa5);
  fifo.bytes(noise.data(), noise.size());
  const auto refused = of_kind(step(reader, 4 * kMs), fio::OperatorEvent::Refused);
  REQUIRE(refused.size() == 1);
  CHECK(refused[0].count == 20);

  // And the reader carries on.
  fifo.syn();
  fifo.key(KEY_T, 1);
  const auto events = step(reader, 5 * kMs);
  REQUIRE(events.size() == 1);
  CHECK(events[0].button == fio::OperatorButton::Teach);
}

TEST_CASE("a device that goes away stops teleop and is reopened with backoff when it comes back") {
  Fifo fifo;
  fio::InputReader reader(fifo.path, fio::InputMap{});
  open_reader(reader);
  fifo.key(BTN_TL, 1);
  fifo.axis(ABS_Y, -32768);
  step(reader, 10 * kMs);
  REQUIRE(reader.teleop().command.trans_mps > 0.2);

  // The writer closes: end of file.
  fifo.close_writer();
  auto events = step(reader, 20 * kMs);
  REQUIRE(events.size() == 1);
  CHECK(events[0].kind == fio::OperatorEvent::Lost);
  CHECK(std::string(events[0].detail) ==
        fifo.path + ": end of file: the device or its writer went away; teleop stopped, reopening with backoff");
  CHECK_FALSE(events[0].teleop.deadman);
  CHECK_FALSE(reader.is_open());
  CHECK_FALSE(reader.teleop().deadman);
  CHECK(reader.teleop().command.trans_mps == 0.0);
  CHECK(reader.fd() == -1);
  CHECK(reader.counters().losses == 1);

  // Gone from the path: no attempt before the backoff (100 ms), then one that fails, reported once.
  ::unlink(fifo.path.c_str());
  CHECK(step(reader, 60 * kMs).empty());
  CHECK(reader.counters().open_failures == 0);
  events = step(reader, 120 * kMs);
  REQUIRE(events.size() == 1);
  CHECK(events[0].kind == fio::OperatorEvent::OpenFailed);
  CHECK(std::string(events[0].detail).find(": cannot open: No such file or directory") != std::string::npos);
  CHECK(reader.next_attempt_ns() == 120 * kMs + 200 * kMs);
  CHECK(step(reader, 330 * kMs).empty());  // failed again, the same way: not reported again
  CHECK(reader.counters().open_failures == 2);

  // A new FIFO at the path: reopened at the next attempt, and it works.
  fifo.make();
  CHECK(step(reader, 500 * kMs).empty());  // next attempt at 330 + 400 ms
  events = step(reader, 730 * kMs);
  REQUIRE(events.size() == 1);
  CHECK(events[0].kind == fio::OperatorEvent::Opened);
  CHECK(reader.is_open());
  fifo.key(KEY_M, 1);
  events = step(reader, 740 * kMs);
  REQUIRE(events.size() == 1);
  CHECK(events[0].button == fio::OperatorButton::Mark);

  // The deadman is not taken as held across the loss.
  fifo.axis(ABS_Y, -32768);
  step(reader, 750 * kMs);
  CHECK_FALSE(reader.teleop().deadman);
  CHECK(reader.counters().opens == 2);

  // A good frame reset the backoff: the next loss retries after 100 ms again.
  fifo.close_writer();
  step(reader, 800 * kMs);
  CHECK(reader.next_attempt_ns() == 900 * kMs);
}

TEST_CASE("once open, reading buttons, axes and refusals does not allocate") {
  if (!testutil::alloc_counting_available()) return;
  Fifo fifo;
  fio::InputReader reader(fifo.path, fio::InputMap{});
  open_reader(reader);
  uint64_t events = 0;
  testutil::CountAllocations count;
  for (int i = 0; i < 50; ++i) {
    fifo.key(BTN_TL, 1);
    fifo.axis(ABS_Y, -100 * i);
    fifo.key(KEY_M, 1);
    fifo.key(KEY_M, 0);
    fifo.record(0x0b, 1, 1);
    fifo.key(BTN_TL, 0);
    events += reader.poll(i * kMs).size();
  }
  CHECK(count.count() == 0);
  CHECK(events >= 150);
}

TEST_CASE("key and axis names map to their codes") {
  CHECK(fio::input_code_from_name("KEY_SPACE") == KEY_SPACE);
  CHECK(fio::input_code_from_name("KEY_F1") == KEY_F1);
  CHECK(fio::input_code_from_name("BTN_TL") == BTN_TL);
  CHECK(fio::input_code_from_name("BTN_SOUTH") == BTN_SOUTH);
  CHECK(fio::input_code_from_name("ABS_RX") == ABS_RX);
  CHECK(fio::input_code_from_name("KEY_NOPE") == -1);
  CHECK(fio::input_code_from_name("") == -1);
}
