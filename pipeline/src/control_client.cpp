// ControlClient: see control_client.hpp.
#include "pipeline/control_client.hpp"

#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "rt/clock.hpp"

namespace pipeline::control {

ControlClient::~ControlClient() {
  if (fd_ >= 0) ::close(fd_);
}

bool ControlClient::fail(const std::string& what) {
  error_ = path_ + ": " + what;
  return false;
}

bool ControlClient::fail_errno(const std::string& what, const char* call, int err) {
  return fail(what + " (" + call + ": " + std::strerror(err) + ")");
}

// After a failed exchange the stream cannot be trusted (a late reply would
// be taken as the next request's), so the connection goes and the caller
// connects again.
void ControlClient::drop() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
  in_.clear();
}

bool ControlClient::connect(const std::string& path) {
  path_ = path;
  drop();
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  if (path.size() >= sizeof addr.sun_path)
    return fail("socket path longer than " + std::to_string(sizeof addr.sun_path - 1) + " bytes");
  std::memcpy(addr.sun_path, path.c_str(), path.size() + 1);
  fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd_ < 0) return fail_errno("cannot create a socket", "socket", errno);
  if (::connect(fd_, reinterpret_cast<const sockaddr*>(&addr), sizeof addr) == 0) return true;
  const int err = errno;
  ::close(fd_);
  fd_ = -1;
  if (err == ENOENT || err == ECONNREFUSED) return fail_errno("no navd listening", "connect", err);
  if (err == EACCES) return fail_errno("not allowed to talk to navd (is this user in group navd?)", "connect", err);
  return fail_errno("cannot connect", "connect", err);
}

std::optional<Reply> ControlClient::exchange(const ControlRequest& request, int timeout_ms) {
  if (fd_ < 0) {
    fail("not connected");
    return std::nullopt;
  }
  const std::string line = request_line(request);
  for (std::size_t sent = 0; sent < line.size();) {
    const ssize_t n = ::send(fd_, line.data() + sent, line.size() - sent, MSG_NOSIGNAL);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      fail_errno("lost the connection to navd", "send", errno);
      drop();
      return std::nullopt;
    }
    sent += static_cast<std::size_t>(n);
  }
  const int64_t deadline = rt::now_ns() + int64_t{timeout_ms} * rt::kNsPerMs;
  for (;;) {
    if (const auto nl = in_.find('\n'); nl != std::string::npos) {
      Reply reply = Reply::parse(in_.substr(0, nl), nullptr, false);
      in_.erase(0, nl + 1);
      if (reply.is_discarded() || !reply.is_object() || !reply.contains("ok") || !reply["ok"].is_boolean()) {
        fail("navd sent a reply that is not a JSON object with \"ok\"");
        drop();
        return std::nullopt;
      }
      return reply;
    }
    const int64_t left_ms = (deadline - rt::now_ns()) / rt::kNsPerMs;
    if (left_ms <= 0) {
      fail("no reply from navd within " + std::to_string(timeout_ms) + " ms");
      drop();
      return std::nullopt;
    }
    pollfd p{fd_, POLLIN, 0};
    if (::poll(&p, 1, static_cast<int>(left_ms)) <= 0) continue;
    char buf[4096];
    const ssize_t n = ::recv(fd_, buf, sizeof buf, 0);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      fail_errno("lost the connection to navd", "recv", errno);
      drop();
      return std::nullopt;
    }
    if (n == 0) {
      fail("navd closed the connection without replying");
      drop();
      return std::nullopt;
    }
    in_.append(buf, static_cast<std::size_t>(n));
  }
}

}  // namespace pipeline::control
