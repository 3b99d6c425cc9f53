// navd's control socket: a Unix stream socket that operators (navctl, the
// demo, scripts) talk to in the line-oriented JSON protocol of
// control_protocol.hpp. Not real-time: one thread, the control thread, calls
// poll_once() in a loop; nothing in it ever blocks on a client. Each complete
// request line is parsed; a malformed one is answered here, a valid one is
// handed to the daemon's handler, whose reply goes back on the same line
// order. See pipeline/CONTROL.md for what a client sees.
#pragma once

#include <sys/types.h>

#include <cstddef>
#include <functional>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "pipeline/control_protocol.hpp"
#include "rt/result.hpp"

namespace pipeline::control {

class ControlServer {
 public:
  using Handler = std::function<Reply(const ControlRequest&)>;
  // One line per event worth an operator's attention: a request refused as
  // malformed, a client dropped or hanging up mid-line, too many clients.
  // Clients that come and go in order are not logged: navctl connects for
  // every command.
  using LogSink = std::function<void(std::string_view)>;

  static constexpr std::size_t kMaxClients = 16;
  // A client whose unread replies exceed this is not reading: it is dropped.
  static constexpr std::size_t kMaxPendingReplyBytes = 256 * 1024;

  ControlServer();
  ~ControlServer();
  ControlServer(const ControlServer&) = delete;
  ControlServer& operator=(const ControlServer&) = delete;

  // Creates the socket at path, mode 0660, in group `group` when that group
  // exists (empty: leave the group alone). Creates the parent directory (one
  // level, mode 0755) if it is missing. A socket file nobody listens on (left
  // by a crashed navd) is replaced; one somebody listens on, or a file that
  // is not a socket, is refused. The value is a note to log (a stale socket
  // removed, the group missing or not applied); empty when all went as asked.
  rt::Result<std::string> open(const std::string& path, const std::string& group = "navd");

  // Waits up to timeout_ms (-1: indefinitely) for activity, then accepts new
  // clients, reads what they sent, answers every complete request line and
  // writes what it can. Each valid request calls handler once, in order.
  // An error only when poll() itself fails (EINTR is not an error).
  // Readable `wake` descriptors (navd: the operator's input devices) end
  // the wait early; they are not read here.
  rt::Status poll_once(int timeout_ms, const Handler& handler, std::span<const int> wake = {});

  // Closes every client and unlinks the socket (if it is still ours).
  void close();

  void set_log(LogSink sink) { log_ = std::move(sink); }
  bool is_open() const { return listen_fd_ >= 0; }
  const std::string& path() const { return path_; }
  std::size_t client_count() const { return clients_.size(); }

 private:
  struct Client;
  void accept_clients();
  void read_from(Client& c, const Handler& handler);
  void answer(Client& c, std::string_view line, const Handler& handler);
  void flush(Client& c);
  void note(std::string_view what);

  std::string path_;
  int listen_fd_ = -1;
  dev_t dev_ = 0;  // the socket file we created, so close() never unlinks another's
  ino_t ino_ = 0;
  uint64_t next_client_ = 1;
  std::vector<std::unique_ptr<Client>> clients_;
  LogSink log_;
};

}  // namespace pipeline::control
