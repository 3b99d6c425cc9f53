// Operator input: the TEACH / MARK / REPEAT / STOP buttons and a gamepad
// that drives while its deadman button is held, read from Linux evdev
// devices (/dev/input/by-id/...) as `struct input_event` records.
//
// An InputReader owns one device path. poll() is one non-blocking step: it
// opens the device when it is closed and the backoff allows, reads what is
// queued and decodes it through an InputMap into operator events. Events
// are applied per evdev frame (up to SYN_REPORT), so a frame the kernel
// dropped (SYN_DROPPED), a short read, an unknown event type or garbage
// discards the frame it was in and releases the deadman: nothing half-read
// ever moves the robot. A device that disappears (ENODEV, end of file, a
// read error) is closed, teleop stops, and the reader reopens the path with
// fio::ReconnectBackoff (0.1 s doubling to 5 s; reset by the first good
// frame, so a path that opens and fails at once is not hammered).
//
// Once open, poll() does not allocate: records land in a fixed buffer and
// messages are formatted into fixed arrays. It never throws. Not thread-safe:
// one thread (navd's control thread) owns a reader.
#pragma once

#include <linux/input.h>

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>

#include "fio/nomad_driver.hpp"

namespace fio {

// The button actions, in the paper's operator words.
enum class OperatorButton : uint8_t { Teach, Mark, Repeat, Stop };
const char* operator_button_name(OperatorButton b);

// One gamepad axis: full deflection gives `scale` (m/s or rad/s; a negative
// scale reverses the stick), inside `deadzone` (a fraction of half the
// range) it gives 0, and the rest of the travel is stretched to stay
// continuous. min/max are used only when the device cannot say (EVIOCGABS
// fails: not an evdev device, e.g. a FIFO in tests).
struct AxisMap {
  int code = -1;  // ABS_* code; -1: not mapped
  double scale = 0.0;
  double deadzone = 0.1;
  int min = -32768;
  int max = 32767;
};

// Key codes (KEY_* / BTN_* from linux/input-event-codes.h; -1: not mapped).
// Every reader uses the whole map, so a button may sit on the gamepad and
// the box alike. Teleop needs a deadman: without one the axes never drive.
struct InputMap {
  int teach = 20;      // KEY_T
  int mark = 50;       // KEY_M
  int repeat = 19;     // KEY_R
  int stop = 57;       // KEY_SPACE
  int deadman = 310;   // BTN_TL: the left shoulder button
  AxisMap trans{1, -0.3, 0.15};     // ABS_Y, left stick forward (negative) drives forward
  AxisMap steer{0, -0.5, 0.15};     // ABS_X, left stick left turns left (counter-clockwise)
  AxisMap turret{3, -0.5, 0.15};    // ABS_RX, right stick
};

// KEY_*/BTN_*/ABS_* names the configuration may use instead of numbers
// (the common keyboard, button-box and gamepad ones); -1 when unknown.
int input_code_from_name(std::string_view name);

// What the gamepad asks for now: zero unless the deadman is held.
struct TeleopState {
  bool deadman = false;
  Velocity command;
};

struct OperatorEvent {
  enum Kind : uint8_t {
    Button,      // `button` was pressed (releases and autorepeat are not events)
    Teleop,      // the deadman or the commanded velocity changed: `teleop`
    Opened,      // the device is open; `detail` says what it is
    Lost,        // the device went away (`detail`: why); teleop has stopped
    OpenFailed,  // an attempt to open failed (`detail`); retried with backoff
    Refused,     // `count` records refused this step; `detail` names the first
  } kind = Button;
  OperatorButton button = OperatorButton::Stop;
  TeleopState teleop;
  uint32_t count = 0;
  int64_t stamp_ns = 0;
  char detail[160] = {};
};

struct InputCounters {
  uint64_t records = 0;   // whole input_event records read
  uint64_t frames = 0;    // SYN_REPORT frames applied
  uint64_t buttons = 0;   // button events produced
  uint64_t refused = 0;   // records or fragments refused
  uint64_t dropped_frames = 0;  // frames discarded (refusals, SYN_DROPPED, overflow)
  uint64_t opens = 0;
  uint64_t open_failures = 0;
  uint64_t losses = 0;
};

class InputReader {
 public:
  // Records read per step. A step's events: the buttons of a frame begun in
  // an earlier step and of this step's records (each at most kChunk), plus
  // opened, lost and refused.
  static constexpr std::size_t kChunk = 64;
  static constexpr std::size_t kMaxEvents = 2 * kChunk + 4;

  InputReader(std::string path, const InputMap& map);
  ~InputReader();
  InputReader(const InputReader&) = delete;
  InputReader& operator=(const InputReader&) = delete;

  // One non-blocking step at now_ns (the caller's clock, also the backoff's).
  // The span stays valid until the next call.
  std::span<const OperatorEvent> poll(int64_t now_ns);
  void close();

  int fd() const { return fd_; }  // -1 while closed; for the caller's poll()
  bool is_open() const { return fd_ >= 0; }
  bool is_evdev() const { return evdev_; }
  const std::string& path() const { return path_; }
  const TeleopState& teleop() const { return teleop_; }
  const InputCounters& counters() const { return counters_; }
  // When a closed reader tries to open again.
  int64_t next_attempt_ns() const { return next_attempt_ns_; }

 private:
  struct Axis {
    int code = -1;
    double scale = 0.0, deadzone = 0.0;
    int min = 0, max = 0;
    int value = 0;
  };
  struct Pending {  // one evdev frame's events, applied at SYN_REPORT
    uint16_t type = 0, code = 0;
    int32_t value = 0;
  };

  void try_open(int64_t now_ns);
  void lose(int64_t now_ns, const char* why, int err);
  void decode(const input_event& record, int64_t now_ns);
  void refuse(const char* fmt, ...) __attribute__((format(printf, 2, 3)));
  void discard_frame();
  void apply_frame(int64_t now_ns);
  void emit_teleop(int64_t now_ns);
  OperatorEvent& push(OperatorEvent::Kind kind, int64_t now_ns);
  double axis_value(const Axis& a) const;

  std::string path_;
  InputMap map_;
  int fd_ = -1;
  bool evdev_ = false;
  ReconnectBackoff backoff_;
  int64_t next_attempt_ns_ = 0;
  bool good_frame_since_open_ = false;
  int last_open_err_ = 0;  // an open failure is reported when its cause changes

  Axis axes_[3];  // trans, steer, turret
  bool deadman_ = false;
  TeleopState teleop_;

  Pending pending_[kChunk];
  std::size_t n_pending_ = 0;
  bool skipping_ = false;  // discarding until the next SYN_REPORT

  input_event records_[kChunk];
  OperatorEvent events_[kMaxEvents];
  std::size_t n_events_ = 0;
  int64_t step_ns_ = 0;
  OperatorEvent* refused_ = nullptr;  // this step's Refused event, once there is one
  InputCounters counters_;
};

}  // namespace fio
