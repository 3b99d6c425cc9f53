// PtyLink: see pty_link.hpp.
#include "pty_link.hpp"

#include <fcntl.h>
#include <poll.h>
#include <stdlib.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "rt/clock.hpp"

namespace sim {

PtyLink::PtyLink(int baud, Faults faults, uint64_t seed, std::string link_path)
    : baud_(baud), faults_(faults), rng_(seed), link_path_(std::move(link_path)) {}

PtyLink::~PtyLink() { close(); }

std::string PtyLink::open(std::string& error) {
  close();
  master_ = posix_openpt(O_RDWR | O_NOCTTY | O_CLOEXEC);
  if (master_ < 0 || grantpt(master_) != 0 || unlockpt(master_) != 0) {
    const int err = errno;  // saved before the message is built
    error = std::string("cannot create a pty: ") + std::strerror(err);
    return {};
  }
  char name[128];
  if (ptsname_r(master_, name, sizeof name) != 0) {
    const int err = errno;  // saved before the message is built
    error = std::string("ptsname: ") + std::strerror(err);
    return {};
  }
  slave_ = ::open(name, O_RDWR | O_NOCTTY | O_CLOEXEC);
  if (slave_ < 0) {
    const int err = errno;  // saved before the message is built
    error = std::string(name) + ": " + std::strerror(err);
    return {};
  }
  // Raw on both ends: no echo of our replies back at us, no line editing.
  termios tio{};
  tcgetattr(slave_, &tio);
  cfmakeraw(&tio);
  tcsetattr(slave_, TCSANOW, &tio);
  fcntl(master_, F_SETFL, fcntl(master_, F_GETFL) | O_NONBLOCK);
  if (!link_path_.empty()) {
    unlink(link_path_.c_str());
    if (symlink(name, link_path_.c_str()) != 0) {
      const int err = errno;  // saved before the message is built
      error = link_path_ + ": cannot create symlink: " + std::strerror(err);
      return {};
    }
  }
  return name;
}

void PtyLink::close() {
  if (!link_path_.empty()) unlink(link_path_.c_str());
  if (master_ >= 0) ::close(master_);
  if (slave_ >= 0) ::close(slave_);
  master_ = slave_ = -1;
}

bool PtyLink::send(const uint8_t* data, std::size_t n) {
  if (faults_.delay_ms > 0) rt::sleep_until(rt::now_ns() + static_cast<int64_t>(faults_.delay_ms) * rt::kNsPerMs);
  const int64_t byte_ns = baud_ > 0 ? static_cast<int64_t>(10.0 * rt::kNsPerSec / baud_) : 0;
  int64_t deadline = rt::now_ns();
  for (std::size_t i = 0; i < n; ++i) {
    deadline += byte_ns;
    if (byte_ns > 0) rt::sleep_until(deadline);
    uint8_t b = data[i];
    if (faults_.drop_bytes > 0 && unit_(rng_) < faults_.drop_bytes) {
      ++dropped_;
      continue;
    }
    if (faults_.flip_bits > 0 && unit_(rng_) < faults_.flip_bits) {
      b ^= static_cast<uint8_t>(1u << (rng_() % 8));
      ++flipped_;
    }
    for (;;) {
      const ssize_t w = ::write(master_, &b, 1);
      if (w == 1) break;
      if (w < 0 && errno == EINTR) continue;
      if (w < 0 && errno == EAGAIN) {
        pollfd p{master_, POLLOUT, 0};
        ::poll(&p, 1, 10);
        continue;
      }
      return false;
    }
  }
  return true;
}

}  // namespace sim
