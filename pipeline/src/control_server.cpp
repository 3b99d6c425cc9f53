// The control socket server: see control_server.hpp. Every descriptor is
// non-blocking; a reply that cannot be written now waits in the client's
// bounded output buffer, and a client that lets it fill is dropped.
#include "pipeline/control_server.hpp"

#include <fcntl.h>
#include <grp.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace pipeline::control {

namespace {

std::string errno_text(const char* call, int err) { return std::string(call) + ": " + std::strerror(err); }

rt::Error os_error(const std::string& what, const char* call, int err) {
  return rt::make_error(what + " (" + errno_text(call, err) + ")", err);
}

// Whether something accepts connections on path: 0 when it does, else the
// errno of connect().
int probe_listener(const sockaddr_un& addr) {
  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return errno;
  const int rc = ::connect(fd, reinterpret_cast<const sockaddr*>(&addr), sizeof addr);
  const int err = rc == 0 ? 0 : errno;
  ::close(fd);
  return err;
}

// Makes the socket's directory when it is missing: one level only, so a
// mistyped path fails instead of growing a tree.
rt::Status ensure_parent(const std::string& path) {
  const auto slash = path.rfind('/');
  if (slash == std::string::npos || slash == 0) return rt::Ok{};
  const std::string dir = path.substr(0, slash);
  struct stat st {};
  if (::stat(dir.c_str(), &st) == 0) {
    if (!S_ISDIR(st.st_mode)) return rt::make_error("control socket directory " + dir + " is not a directory");
    return rt::Ok{};
  }
  if (::mkdir(dir.c_str(), 0755) != 0) {
    const int err = errno;  // saved before any message is built
    return os_error("cannot create the control socket's directory " + dir, "mkdir", err);
  }
  return rt::Ok{};
}

// Gives the socket to group; returns a note when that could not be done.
std::string apply_group(const std::string& path, const std::string& group) {
  if (group.empty()) return {};
  struct group entry {};
  struct group* found = nullptr;
  char buf[4096];
  const int rc = ::getgrnam_r(group.c_str(), &entry, buf, sizeof buf, &found);
  if (rc != 0 || found == nullptr)
    return "group '" + group + "' does not exist; " + path + " keeps navd's own group (mode 0660)";
  if (::chown(path.c_str(), static_cast<uid_t>(-1), found->gr_gid) != 0) {
    const int err = errno;
    return "could not give " + path + " to group '" + group + "' (" + errno_text("chown", err) +
           "); it keeps navd's own group (mode 0660)";
  }
  return {};
}

void append_note(std::string& notes, const std::string& n) {
  if (n.empty()) return;
  if (!notes.empty()) notes += "; ";
  notes += n;
}

}  // namespace

struct ControlServer::Client {
  int fd = -1;
  uint64_t number = 0;
  LineFramer framer;
  std::string out;  // reply bytes not yet taken by the client
  bool read_closed = false;
  bool dead = false;
};

ControlServer::ControlServer() = default;
ControlServer::~ControlServer() { close(); }

rt::Result<std::string> ControlServer::open(const std::string& path, const std::string& group) {
  if (is_open()) return rt::make_error("control socket already open at " + path_);
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  if (path.empty() || path.size() >= sizeof addr.sun_path)
    return rt::make_error("control socket path '" + path + "' must be 1 to " +
                          std::to_string(sizeof addr.sun_path - 1) + " bytes long");
  std::memcpy(addr.sun_path, path.c_str(), path.size() + 1);

  if (auto made = ensure_parent(path); !made) return made.error();

  std::string notes;
  struct stat st {};
  if (::lstat(path.c_str(), &st) == 0) {
    if (!S_ISSOCK(st.st_mode)) return rt::make_error(path + " exists and is not a socket; not replacing it");
    const int probe = probe_listener(addr);
    if (probe == 0) return rt::make_error("another navd is listening on " + path);
    if (probe != ECONNREFUSED) return os_error("cannot tell whether " + path + " is in use", "connect", probe);
    if (::unlink(path.c_str()) != 0 && errno != ENOENT) {
      const int err = errno;
      return os_error("cannot remove the stale socket " + path, "unlink", err);
    }
    append_note(notes, "replaced a stale socket file nobody listened on");
  }

  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (fd < 0) {
    const int err = errno;
    return os_error("cannot create the control socket", "socket", err);
  }
  if (::bind(fd, reinterpret_cast<const sockaddr*>(&addr), sizeof addr) != 0) {
    const int err = errno;
    ::close(fd);
    return os_error("cannot bind the control socket " + path, "bind", err);
  }
  // Permissions are settled before listen(): until then a connect() is refused,
  // so nobody gets in through the umask's mode.
  if (::chmod(path.c_str(), 0660) != 0 || ::lstat(path.c_str(), &st) != 0) {
    const int err = errno;
    ::close(fd);
    ::unlink(path.c_str());
    return os_error("cannot set the mode of " + path, "chmod", err);
  }
  append_note(notes, apply_group(path, group));
  if (::listen(fd, 16) != 0) {
    const int err = errno;
    ::close(fd);
    ::unlink(path.c_str());
    return os_error("cannot listen on " + path, "listen", err);
  }
  path_ = path;
  listen_fd_ = fd;
  dev_ = st.st_dev;
  ino_ = st.st_ino;
  return notes;
}

void ControlServer::close() {
  for (auto& c : clients_) ::close(c->fd);
  clients_.clear();
  if (listen_fd_ < 0) return;
  ::close(listen_fd_);
  listen_fd_ = -1;
  struct stat st {};
  if (::lstat(path_.c_str(), &st) == 0 && st.st_dev == dev_ && st.st_ino == ino_) ::unlink(path_.c_str());
}

void ControlServer::note(std::string_view what) {
  if (log_) log_(what);
}

rt::Status ControlServer::poll_once(int timeout_ms, const Handler& handler, std::span<const int> wake) {
  if (!is_open()) return rt::make_error("control socket is not open");
  std::vector<pollfd> fds;
  fds.reserve(clients_.size() + 1 + wake.size());
  fds.push_back({listen_fd_, POLLIN, 0});
  for (const auto& c : clients_) {
    short events = c->read_closed ? 0 : POLLIN;
    if (!c->out.empty()) events |= POLLOUT;
    fds.push_back({c->fd, events, 0});
  }
  for (const int fd : wake)
    if (fd >= 0) fds.push_back({fd, POLLIN, 0});
  const int n = ::poll(fds.data(), fds.size(), timeout_ms);
  if (n < 0) {
    const int err = errno;
    if (err == EINTR) return rt::Ok{};
    return rt::make_error("control socket: " + errno_text("poll", err), err);
  }
  // Clients accepted now join the vector after the ones polled, so the
  // indices of fds stay those of clients_.
  const std::size_t polled = clients_.size();
  if (fds[0].revents & POLLIN) accept_clients();
  for (std::size_t i = 0; i < polled; ++i) {
    Client& c = *clients_[i];
    const short ev = fds[i + 1].revents;
    if (!c.read_closed && (ev & (POLLIN | POLLHUP | POLLERR))) read_from(c, handler);
    if (!c.dead) flush(c);
    if (c.read_closed && c.out.empty()) c.dead = true;
  }
  for (std::size_t i = 0; i < clients_.size();) {
    if (clients_[i]->dead) {
      ::close(clients_[i]->fd);
      clients_.erase(clients_.begin() + static_cast<std::ptrdiff_t>(i));
    } else {
      ++i;
    }
  }
  return rt::Ok{};
}

void ControlServer::accept_clients() {
  for (;;) {
    const int fd = ::accept4(listen_fd_, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
    if (fd < 0) {
      // EAGAIN: no more waiting. Anything else (EMFILE, a client gone
      // before accept) leaves the listener usable; try again next time.
      const int err = errno;
      if (err != EAGAIN && err != EWOULDBLOCK && err != EINTR && err != ECONNABORTED)
        note("control socket: " + errno_text("accept", err));
      return;
    }
    if (clients_.size() >= kMaxClients) {
      const std::string busy = reply_line(refusal("navd already has " + std::to_string(kMaxClients) +
                                                  " control clients; try again later"),
                                          RequestId{});
      (void)::send(fd, busy.data(), busy.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
      ::close(fd);
      note("control client refused: " + std::to_string(kMaxClients) + " clients already connected");
      continue;
    }
    auto c = std::make_unique<Client>();
    c->fd = fd;
    c->number = next_client_++;
    clients_.push_back(std::move(c));
  }
}

void ControlServer::read_from(Client& c, const Handler& handler) {
  // At most this much per client per call, so one chatty client cannot
  // starve the others or the daemon's other work on this thread.
  constexpr std::size_t kReadBudget = 64 * 1024;
  char buf[4096];
  for (std::size_t taken = 0; taken < kReadBudget;) {
    const ssize_t n = ::recv(c.fd, buf, sizeof buf, MSG_DONTWAIT);
    if (n > 0) {
      taken += static_cast<std::size_t>(n);
      c.framer.feed(
          buf, static_cast<std::size_t>(n), [&](std::string_view line) { answer(c, line, handler); },
          [&] {
            const std::string reason = "request line longer than " + std::to_string(kMaxLineBytes) +
                                       " bytes; ignored up to its end";
            note("control client " + std::to_string(c.number) + ": " + reason);
            c.out += reply_line(refusal(reason), RequestId{});
          });
      continue;
    }
    if (n == 0) {
      c.read_closed = true;
      if (c.framer.partial())
        note("control client " + std::to_string(c.number) + " hung up mid-line; the unfinished request is ignored");
      return;
    }
    const int err = errno;
    if (err == EINTR) continue;
    if (err != EAGAIN && err != EWOULDBLOCK) {
      note("control client " + std::to_string(c.number) + " dropped (" + errno_text("recv", err) + ")");
      c.dead = true;
    }
    return;
  }
}

void ControlServer::answer(Client& c, std::string_view line, const Handler& handler) {
  if (c.dead) return;
  ParseResult parsed = parse_request(line);
  Reply reply;
  if (!parsed.ok()) {
    note("control client " + std::to_string(c.number) + ": refused a malformed request: " + parsed.error);
    reply = refusal(parsed.error);
  } else {
    try {
      reply = handler(parsed.request);
    } catch (const std::exception& e) {
      reply = refusal(std::string("internal error: ") + e.what());
    } catch (...) {
      reply = refusal("internal error");
    }
  }
  c.out += reply_line(std::move(reply), parsed.request.id);
  if (c.out.size() > kMaxPendingReplyBytes) {
    note("control client " + std::to_string(c.number) + " dropped: it does not read its replies (" +
         std::to_string(c.out.size()) + " bytes waiting)");
    c.dead = true;
  }
}

void ControlServer::flush(Client& c) {
  std::size_t sent = 0;
  while (sent < c.out.size()) {
    const ssize_t n = ::send(c.fd, c.out.data() + sent, c.out.size() - sent, MSG_NOSIGNAL | MSG_DONTWAIT);
    if (n > 0) {
      sent += static_cast<std::size_t>(n);
      continue;
    }
    const int err = n < 0 ? errno : 0;
    if (err == EINTR) continue;
    if (n < 0 && err != EAGAIN && err != EWOULDBLOCK) {
      note("control client " + std::to_string(c.number) + " dropped (" + errno_text("send", err) + ")");
      c.dead = true;
    }
    break;
  }
  c.out.erase(0, sent);
}

}  // namespace pipeline::control
