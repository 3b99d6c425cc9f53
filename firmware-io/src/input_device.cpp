// InputReader: see fio/input_device.hpp.
#include "fio/input_device.hpp"

#include <fcntl.h>
#include <sys/ioctl.h>
#include <unistd.h>

#include <algorithm>
#include <cassert>
#include <cerrno>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <cstring>

namespace fio {
namespace {

struct CodeName {
  const char* name;
  int code;
};

#define NAVD_CODE(x) {#x, x}
// The names an operator finds with evtest for keypads, button boxes, foot
// switches and gamepads; anything else is given as a number.
constexpr CodeName kCodeNames[] = {
    NAVD_CODE(KEY_ESC), NAVD_CODE(KEY_1), NAVD_CODE(KEY_2), NAVD_CODE(KEY_3), NAVD_CODE(KEY_4), NAVD_CODE(KEY_5),
    NAVD_CODE(KEY_6), NAVD_CODE(KEY_7), NAVD_CODE(KEY_8), NAVD_CODE(KEY_9), NAVD_CODE(KEY_0), NAVD_CODE(KEY_A),
    NAVD_CODE(KEY_B), NAVD_CODE(KEY_C), NAVD_CODE(KEY_D), NAVD_CODE(KEY_E), NAVD_CODE(KEY_F), NAVD_CODE(KEY_G),
    NAVD_CODE(KEY_H), NAVD_CODE(KEY_I), NAVD_CODE(KEY_J), NAVD_CODE(KEY_K), NAVD_CODE(KEY_L), NAVD_CODE(KEY_M),
    NAVD_CODE(KEY_N), NAVD_CODE(KEY_O), NAVD_CODE(KEY_P), NAVD_CODE(KEY_Q), NAVD_CODE(KEY_R), NAVD_CODE(KEY_S),
    NAVD_CODE(KEY_T), NAVD_CODE(KEY_U), NAVD_CODE(KEY_V), NAVD_CODE(KEY_W), NAVD_CODE(KEY_X), NAVD_CODE(KEY_Y),
    NAVD_CODE(KEY_Z), NAVD_CODE(KEY_SPACE), NAVD_CODE(KEY_ENTER), NAVD_CODE(KEY_TAB), NAVD_CODE(KEY_BACKSPACE),
    NAVD_CODE(KEY_F1), NAVD_CODE(KEY_F2), NAVD_CODE(KEY_F3), NAVD_CODE(KEY_F4), NAVD_CODE(KEY_F5),
    NAVD_CODE(KEY_F6), NAVD_CODE(KEY_F7), NAVD_CODE(KEY_F8), NAVD_CODE(KEY_F9), NAVD_CODE(KEY_F10),
    NAVD_CODE(KEY_F11), NAVD_CODE(KEY_F12), NAVD_CODE(KEY_UP), NAVD_CODE(KEY_DOWN), NAVD_CODE(KEY_LEFT),
    NAVD_CODE(KEY_RIGHT), NAVD_CODE(KEY_PAGEUP), NAVD_CODE(KEY_PAGEDOWN), NAVD_CODE(KEY_STOP),
    NAVD_CODE(KEY_PLAY), NAVD_CODE(KEY_PAUSE), NAVD_CODE(KEY_KP0), NAVD_CODE(KEY_KP1), NAVD_CODE(KEY_KP2),
    NAVD_CODE(KEY_KP3), NAVD_CODE(KEY_KP4), NAVD_CODE(KEY_KP5), NAVD_CODE(KEY_KP6), NAVD_CODE(KEY_KP7),
    NAVD_CODE(KEY_KP8), NAVD_CODE(KEY_KP9), NAVD_CODE(KEY_KPENTER), NAVD_CODE(BTN_0), NAVD_CODE(BTN_1),
    NAVD_CODE(BTN_2), NAVD_CODE(BTN_3), NAVD_CODE(BTN_4), NAVD_CODE(BTN_5), NAVD_CODE(BTN_6), NAVD_CODE(BTN_7),
    NAVD_CODE(BTN_8), NAVD_CODE(BTN_9), NAVD_CODE(BTN_LEFT), NAVD_CODE(BTN_RIGHT), NAVD_CODE(BTN_MIDDLE),
    NAVD_CODE(BTN_TRIGGER), NAVD_CODE(BTN_THUMB), NAVD_CODE(BTN_THUMB2), NAVD_CODE(BTN_TOP),
    NAVD_CODE(BTN_TOP2), NAVD_CODE(BTN_PINKIE), NAVD_CODE(BTN_BASE), NAVD_CODE(BTN_SOUTH), NAVD_CODE(BTN_A),
    NAVD_CODE(BTN_EAST), NAVD_CODE(BTN_B), NAVD_CODE(BTN_C), NAVD_CODE(BTN_NORTH), NAVD_CODE(BTN_X),
    NAVD_CODE(BTN_WEST), NAVD_CODE(BTN_Y), NAVD_CODE(BTN_Z), NAVD_CODE(BTN_TL), NAVD_CODE(BTN_TR),
    NAVD_CODE(BTN_TL2), NAVD_CODE(BTN_TR2), NAVD_CODE(BTN_SELECT), NAVD_CODE(BTN_START), NAVD_CODE(BTN_MODE),
    NAVD_CODE(BTN_THUMBL), NAVD_CODE(BTN_THUMBR), NAVD_CODE(ABS_X), NAVD_CODE(ABS_Y), NAVD_CODE(ABS_Z),
    NAVD_CODE(ABS_RX), NAVD_CODE(ABS_RY), NAVD_CODE(ABS_RZ), NAVD_CODE(ABS_THROTTLE), NAVD_CODE(ABS_RUDDER),
    NAVD_CODE(ABS_GAS), NAVD_CODE(ABS_BRAKE), NAVD_CODE(ABS_HAT0X), NAVD_CODE(ABS_HAT0Y),
};
#undef NAVD_CODE

// Types a keyboard or gamepad sends beside keys and axes (scan codes,
// LEDs, autorepeat settings...): not ours, not errors either.
bool ignored_type(unsigned type) {
  switch (type) {
    case EV_REL: case EV_MSC: case EV_SW: case EV_LED: case EV_SND: case EV_REP: case EV_FF: case EV_PWR:
    case EV_FF_STATUS:
      return true;
    default:
      return false;
  }
}

}  // namespace

const char* operator_button_name(OperatorButton b) {
  switch (b) {
    case OperatorButton::Teach: return "TEACH";
    case OperatorButton::Mark: return "MARK";
    case OperatorButton::Repeat: return "REPEAT";
    case OperatorButton::Stop: return "STOP";
  }
  return "?";
}

int input_code_from_name(std::string_view name) {
  for (const CodeName& c : kCodeNames)
    if (name == c.name) return c.code;
  return -1;
}

InputReader::InputReader(std::string path, const InputMap& map) : path_(std::move(path)), map_(map) {
  const AxisMap* from[3] = {&map_.trans, &map_.steer, &map_.turret};
  for (int i = 0; i < 3; ++i) {
    axes_[i].code = from[i]->code;
    axes_[i].scale = from[i]->scale;
    axes_[i].deadzone = from[i]->deadzone;
  }
}

InputReader::~InputReader() { close(); }

void InputReader::close() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
  evdev_ = false;
  deadman_ = false;
  teleop_ = {};
  n_pending_ = 0;
  skipping_ = false;
}

OperatorEvent& InputReader::push(OperatorEvent::Kind kind, int64_t now_ns) {
  assert(n_events_ < kMaxEvents);  // bounded by construction (see kMaxEvents)
  OperatorEvent& e = events_[n_events_++];
  e.kind = kind;
  e.button = OperatorButton::Stop;
  e.teleop = teleop_;
  e.count = 0;
  e.stamp_ns = now_ns;
  e.detail[0] = '\0';
  return e;
}

std::span<const OperatorEvent> InputReader::poll(int64_t now_ns) {
  n_events_ = 0;
  refused_ = nullptr;
  step_ns_ = now_ns;
  if (fd_ < 0) {
    if (now_ns < next_attempt_ns_) return {};
    try_open(now_ns);
    if (fd_ < 0) return {events_, n_events_};
  }
  const ssize_t r = ::read(fd_, records_, sizeof records_);
  if (r < 0) {
    const int err = errno;
    if (err == EAGAIN || err == EINTR) return {events_, n_events_};
    lose(now_ns, err == ENODEV ? "the device was removed" : "read failed", err);
    return {events_, n_events_};
  }
  if (r == 0) {
    lose(now_ns, "end of file: the device or its writer went away", 0);
    return {events_, n_events_};
  }
  const std::size_t whole = static_cast<std::size_t>(r) / sizeof(input_event);
  const std::size_t torn = static_cast<std::size_t>(r) % sizeof(input_event);
  for (std::size_t i = 0; i < whole; ++i) decode(records_[i], now_ns);
  // The kernel hands out whole records only; a fragment comes from a pipe's
  // writer and may be followed by anything, so its frame cannot be trusted.
  if (torn != 0) {
    refuse("%s: short read: %zu bytes of a %zu-byte input_event record; frame discarded", path_.c_str(), torn,
           sizeof(input_event));
    discard_frame();
  }
  return {events_, n_events_};
}

void InputReader::try_open(int64_t now_ns) {
  const int fd = ::open(path_.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC | O_NOCTTY);
  if (fd < 0) {
    const int err = errno;
    ++counters_.open_failures;
    next_attempt_ns_ = now_ns + backoff_.failed(now_ns);
    if (err != last_open_err_) {
      OperatorEvent& e = push(OperatorEvent::OpenFailed, now_ns);
      std::snprintf(e.detail, sizeof e.detail, "%s: cannot open: %s (retrying with backoff up to 5 s)",
                    path_.c_str(), std::strerror(err));
    }
    last_open_err_ = err;
    return;
  }
  fd_ = fd;
  last_open_err_ = 0;
  good_frame_since_open_ = false;
  ++counters_.opens;
  int version = 0;
  evdev_ = ::ioctl(fd, EVIOCGVERSION, &version) == 0;
  char name[64] = "";
  bool grabbed = false;
  const AxisMap* from[3] = {&map_.trans, &map_.steer, &map_.turret};
  for (int i = 0; i < 3; ++i) {
    Axis& a = axes_[i];
    const AxisMap& m = *from[i];
    a.min = m.min;
    a.max = m.max;
    input_absinfo info{};
    if (evdev_ && a.code >= 0 && ::ioctl(fd, EVIOCGABS(a.code), &info) == 0 && info.maximum > info.minimum) {
      a.min = info.minimum;
      a.max = info.maximum;
    }
    // The stick's position before its first event is unknown: centred, so
    // nothing drives on a value nobody saw.
    a.value = a.min + (a.max - a.min) / 2;
  }
  if (evdev_) {
    if (::ioctl(fd, EVIOCGNAME(sizeof name - 1), name) < 0) name[0] = '\0';
    // Keep a keypad's keys out of a console login on the robot.
    grabbed = ::ioctl(fd, EVIOCGRAB, 1) == 0;
  }
  OperatorEvent& e = push(OperatorEvent::Opened, now_ns);
  if (evdev_)
    std::snprintf(e.detail, sizeof e.detail, "%s: evdev device '%s'%s", path_.c_str(), name,
                  grabbed ? ", grabbed" : ", shared (EVIOCGRAB refused)");
  else
    std::snprintf(e.detail, sizeof e.detail, "%s: not an evdev device (a pipe or file): axis ranges from the configuration",
                  path_.c_str());
}

void InputReader::lose(int64_t now_ns, const char* why, int err) {
  close();
  ++counters_.losses;
  next_attempt_ns_ = now_ns + backoff_.failed(now_ns);
  OperatorEvent& e = push(OperatorEvent::Lost, now_ns);
  if (err != 0)
    std::snprintf(e.detail, sizeof e.detail, "%s: %s (%s); teleop stopped, reopening with backoff", path_.c_str(),
                  why, std::strerror(err));
  else
    std::snprintf(e.detail, sizeof e.detail, "%s: %s; teleop stopped, reopening with backoff", path_.c_str(), why);
}

void InputReader::refuse(const char* fmt, ...) {
  ++counters_.refused;
  if (refused_ != nullptr) {
    ++refused_->count;
    return;
  }
  refused_ = &push(OperatorEvent::Refused, step_ns_);
  refused_->count = 1;
  va_list args;
  va_start(args, fmt);
  std::vsnprintf(refused_->detail, sizeof refused_->detail, fmt, args);
  va_end(args);
}

// A broken frame may have carried the deadman's release: drop the deadman
// too, so the robot stops until the operator presses it again.
void InputReader::discard_frame() {
  ++counters_.dropped_frames;
  n_pending_ = 0;
  skipping_ = true;
  deadman_ = false;
  emit_teleop(step_ns_);
}

void InputReader::decode(const input_event& ev, int64_t now_ns) {
  ++counters_.records;
  const unsigned type = ev.type, code = ev.code;
  if (ev.input_event_usec < 0 || ev.input_event_usec >= 1000000) {
    refuse("%s: garbage record (type 0x%x code 0x%x, microseconds %ld): frame discarded", path_.c_str(), type, code,
           static_cast<long>(ev.input_event_usec));
    discard_frame();
    return;
  }
  if (type == EV_SYN) {
    switch (code) {
      case SYN_REPORT:
        if (skipping_) {
          skipping_ = false;
          n_pending_ = 0;
        } else {
          apply_frame(now_ns);
        }
        return;
      case SYN_DROPPED:
        refuse("%s: the kernel dropped events (SYN_DROPPED): frame discarded, deadman released", path_.c_str());
        discard_frame();
        return;
      case SYN_CONFIG:
      case SYN_MT_REPORT:
        return;
      default:
        refuse("%s: unknown EV_SYN code 0x%x: frame discarded", path_.c_str(), code);
        discard_frame();
        return;
    }
  }
  if (type == EV_KEY) {
    if (code > KEY_MAX || ev.value < 0 || ev.value > 2) {
      refuse("%s: garbage EV_KEY record (code 0x%x, value %d): frame discarded", path_.c_str(), code, ev.value);
      discard_frame();
      return;
    }
  } else if (type == EV_ABS) {
    if (code > ABS_MAX) {
      refuse("%s: garbage EV_ABS record (code 0x%x): frame discarded", path_.c_str(), code);
      discard_frame();
      return;
    }
  } else if (ignored_type(type)) {
    return;
  } else {
    refuse("%s: unknown event type 0x%x (code 0x%x): frame discarded", path_.c_str(), type, code);
    discard_frame();
    return;
  }
  if (skipping_) return;
  if (n_pending_ == kChunk) {
    refuse("%s: a frame of more than %zu events: frame discarded", path_.c_str(), kChunk);
    discard_frame();
    return;
  }
  pending_[n_pending_++] = {ev.type, ev.code, ev.value};
}

void InputReader::apply_frame(int64_t now_ns) {
  ++counters_.frames;
  for (std::size_t i = 0; i < n_pending_; ++i) {
    const Pending& p = pending_[i];
    if (p.type == EV_ABS) {
      for (Axis& a : axes_)
        if (a.code == p.code) a.value = p.value;
      continue;
    }
    const int code = p.code;
    if (code == map_.deadman) {
      if (p.value != 2) deadman_ = p.value == 1;
      continue;
    }
    if (p.value != 1) continue;  // releases and autorepeat
    OperatorButton b;
    if (code == map_.stop) b = OperatorButton::Stop;
    else if (code == map_.teach) b = OperatorButton::Teach;
    else if (code == map_.mark) b = OperatorButton::Mark;
    else if (code == map_.repeat) b = OperatorButton::Repeat;
    else continue;
    ++counters_.buttons;
    push(OperatorEvent::Button, now_ns).button = b;
  }
  n_pending_ = 0;
  emit_teleop(now_ns);
  if (!good_frame_since_open_) {
    good_frame_since_open_ = true;
    backoff_.succeeded();
  }
}

double InputReader::axis_value(const Axis& a) const {
  if (a.code < 0 || a.max <= a.min) return 0.0;
  const double half = 0.5 * (static_cast<double>(a.max) - a.min);
  const double centre = 0.5 * (static_cast<double>(a.max) + a.min);
  const double n = std::clamp((a.value - centre) / half, -1.0, 1.0);
  const double mag = std::fabs(n);
  if (mag <= a.deadzone) return 0.0;
  return std::copysign((mag - a.deadzone) / (1.0 - a.deadzone), n) * a.scale;
}

void InputReader::emit_teleop(int64_t now_ns) {
  TeleopState next;
  next.deadman = deadman_ && map_.deadman >= 0;
  if (next.deadman) {
    next.command.trans_mps = axis_value(axes_[0]);
    next.command.steer_radps = axis_value(axes_[1]);
    next.command.turret_radps = axis_value(axes_[2]);
  }
  const bool changed = next.deadman != teleop_.deadman || next.command.trans_mps != teleop_.command.trans_mps ||
                       next.command.steer_radps != teleop_.command.steer_radps ||
                       next.command.turret_radps != teleop_.command.turret_radps;
  teleop_ = next;
  if (changed) push(OperatorEvent::Teleop, now_ns);
}

}  // namespace fio
