// The operator control protocol spoken on navd's control socket (see
// pipeline/CONTROL.md): one JSON request object per line in, one JSON reply
// object per line out. This file turns a request line into a plain, fixed,
// trivially copyable ControlRequest (so it can travel to the real-time
// threads as it is) or into a one-line reason naming the offending field, and
// builds reply lines. Nothing here throws: the parser is fuzzed.
#pragma once

#include <nlohmann/json.hpp>

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>
#include <string_view>
#include <type_traits>

namespace pipeline::control {

inline constexpr const char* kDefaultSocket = "/run/navd/control.sock";
inline constexpr std::size_t kMaxLineBytes = 4096;  // a request line, without its '\n'
inline constexpr std::size_t kMaxNameBytes = 64;    // place names and text ids
// navd stops a teleop drive this long after the last drive request.
inline constexpr double kDriveDeadmanS = 0.5;

enum class Command : uint8_t { status, drive, teach, mark, junction, repeat, stop, clear, where, maps };
// The verb of teach (start, stop) and junction (accept, reject); none for the rest.
enum class Action : uint8_t { none, start, stop, accept, reject };
// The operator states that `status` reports (ARCHITECTURE.md, "Operator states").
enum class OperatorState : uint8_t { idle, teach, repeat, blocked, fault };

const char* command_name(Command c);
const char* action_name(Action a);
const char* state_name(OperatorState s);

// A short text held inline: place names, text request ids.
struct BoundedName {
  char text[kMaxNameBytes + 1] = {};
  uint8_t size = 0;

  bool empty() const { return size == 0; }
  std::string_view view() const { return {text, size}; }
  // Truncates silently; the parser has validated the length before.
  void assign(std::string_view s) {
    size = static_cast<uint8_t>(s.size() < kMaxNameBytes ? s.size() : kMaxNameBytes);
    std::memcpy(text, s.data(), size);
    text[size] = '\0';
  }
};

// The request's optional "id", echoed in its reply: an integer or a string.
struct RequestId {
  enum class Kind : uint8_t { none, number, text };
  Kind kind = Kind::none;
  int64_t number = 0;
  BoundedName text;

  bool operator==(const RequestId& o) const {
    return kind == o.kind && number == o.number && text.view() == o.text.view();
  }
};

struct ControlRequest {
  Command command = Command::status;
  Action action = Action::none;
  // drive: translation (m/s), steering rate (rad/s), turret rate (rad/s); finite.
  double trans = 0.0;
  double steer = 0.0;
  double turret = 0.0;
  // mark: the place's name (empty: navd names it place-N); repeat: the goal
  // place (empty: the end of the route taught last).
  BoundedName name;
  RequestId id;

  bool operator==(const ControlRequest& o) const {
    return command == o.command && action == o.action && trans == o.trans && steer == o.steer &&
           turret == o.turret && name.view() == o.name.view() && id == o.id;
  }
};
static_assert(std::is_trivially_copyable_v<ControlRequest>);

struct ParseResult {
  ControlRequest request;  // meaningful when ok(); request.id is set whenever the line had a valid id
  std::string error;       // one line, names the field; empty when the request is valid
  bool ok() const { return error.empty(); }
};

// Parses one request line (without its '\n'). Never throws.
ParseResult parse_request(std::string_view line) noexcept;

// Empty when name is a valid place name: 1..64 of [A-Za-z0-9._-], starting
// with a letter or digit; otherwise what is wrong ("has a bad character at
// byte 3 (...)"), for the caller to say whose name it is.
std::string check_name(std::string_view name);

// The request as one JSON line with '\n' (what navctl sends); parse_request
// gives it back exactly.
std::string request_line(const ControlRequest& request);

// Replies keep the order their fields were added in, so `status` reads in
// the order the daemon chose.
using Reply = nlohmann::ordered_json;

Reply ok_reply();                          // {"ok":true}
Reply refusal(std::string_view reason);    // {"ok":false,"error":reason}, newlines made spaces

// Everything `status` must report (CONTRACTS.md, "navctl"), in that order;
// the daemon may add fields after these.
struct StatusReport {
  OperatorState state = OperatorState::idle;
  std::string map;    // empty: no map open (null)
  int64_t key_scenes = 0;
  std::string place;  // the last place passed or marked; empty: null
  std::string goal;   // repeat's goal; empty: null
  bool link_up = false;
  bool camera_ok = false;
  std::string fault;  // the latched fault's reason; empty: null
  double link_quality = 0.0;  // fraction of recent exchanges that succeeded
};
Reply status_reply(const StatusReport& s);

// The reply as one line with '\n': the request's id added, invalid UTF-8
// replaced. A reply that is not an object with a boolean "ok", or whose
// "error" is not a string on a refusal, is turned into an internal-error
// refusal rather than sent malformed. Never throws.
std::string reply_line(Reply reply, const RequestId& id) noexcept;

// Splits a byte stream into request lines of at most kMaxLineBytes without
// allocating. A trailing '\r' is dropped and blank lines are skipped. A line
// that grows past the limit is reported once, when it crosses it, and the
// rest of it up to its '\n' is discarded.
class LineFramer {
 public:
  template <typename OnLine, typename OnOverlong>
  void feed(const char* data, std::size_t n, OnLine&& on_line, OnOverlong&& on_overlong) {
    for (std::size_t i = 0; i < n; ++i) {
      const char c = data[i];
      if (c == '\n') {
        if (!discarding_) {
          std::size_t len = size_;
          if (len > 0 && buf_[len - 1] == '\r') --len;
          if (!blank(len)) on_line(std::string_view(buf_, len));
        }
        size_ = 0;
        discarding_ = false;
      } else if (discarding_) {
        continue;
      } else if (size_ == kMaxLineBytes) {
        discarding_ = true;
        size_ = 0;
        on_overlong();
      } else {
        buf_[size_++] = c;
      }
    }
  }
  // Bytes of an unfinished line are held (or being discarded).
  bool partial() const { return size_ > 0 || discarding_; }

 private:
  bool blank(std::size_t len) const {
    for (std::size_t i = 0; i < len; ++i)
      if (buf_[i] != ' ' && buf_[i] != '\t') return false;
    return true;
  }
  char buf_[kMaxLineBytes];
  std::size_t size_ = 0;
  bool discarding_ = false;
};

}  // namespace pipeline::control
