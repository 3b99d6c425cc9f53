// The client side of navd's control socket (CONTROL.md): one connection,
// request lines out, reply lines in. navctl and nomad-sim's guide both talk
// to navd through it, so a reply is framed, checked and timed out one way.
#pragma once

#include <optional>
#include <string>

#include "pipeline/control_protocol.hpp"

namespace pipeline::control {

class ControlClient {
 public:
  ControlClient() = default;
  ~ControlClient();
  ControlClient(const ControlClient&) = delete;
  ControlClient& operator=(const ControlClient&) = delete;

  // False (and error()) when nobody listens on path or the socket may not be
  // used; a second call drops the old connection first.
  bool connect(const std::string& path);
  // Sends the request and waits up to timeout_ms for its reply, an object
  // with a boolean "ok" (a refusal has "ok": false and "error"). nullopt (and
  // error()) when the connection is lost, navd is silent or the reply is not
  // such an object; the connection is then closed, and connect() must be
  // called again before the next exchange.
  std::optional<Reply> exchange(const ControlRequest& request, int timeout_ms = 5000);
  bool connected() const { return fd_ >= 0; }
  // "PATH: what went wrong (call: errno text)".
  const std::string& error() const { return error_; }

 private:
  bool fail(const std::string& what);
  bool fail_errno(const std::string& what, const char* call, int err);
  void drop();
  int fd_ = -1;
  std::string path_, in_, error_;
};

}  // namespace pipeline::control
