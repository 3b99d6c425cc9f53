// SerialPort: see fio/serial_port.hpp.
#include "fio/serial_port.hpp"

#include <fcntl.h>
#include <poll.h>
#include <sys/file.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "rt/clock.hpp"

namespace fio {
namespace {

bool baud_constant(int baud, speed_t& out) {
  switch (baud) {
    case 4800: out = B4800; return true;
    case 9600: out = B9600; return true;
    case 19200: out = B19200; return true;
    case 38400: out = B38400; return true;
    default: return false;
  }
}

int remaining_ms(int64_t deadline_ns) {
  const int64_t left = deadline_ns - rt::now_ns();
  return left <= 0 ? 0 : static_cast<int>((left + rt::kNsPerMs - 1) / rt::kNsPerMs);
}

rt::Error busy(const std::string& path) { return rt::make_error(path + ": busy: another process has it open", EBUSY); }

// Gives up exclusive use before closing: the simulator holds its pty's far
// end open, and TIOCEXCL outlives our descriptor while any other one is open,
// which would refuse our own reconnection.
void release(int fd) {
  ::ioctl(fd, TIOCNXCL);
  ::close(fd);
}

}  // namespace

SerialPort::~SerialPort() { close(); }

rt::Status SerialPort::open(const std::string& path, int baud) {
  close();
  speed_t speed = 0;
  if (!baud_constant(baud, speed))
    return rt::make_error(path + ": baud " + std::to_string(baud) + " not supported (4800, 9600, 19200, 38400)");
  const int fd = ::open(path.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) {
    const int e = errno;
    if (e == EBUSY) return busy(path);
    return rt::make_error(path + ": cannot open: " + std::strerror(e), e);
  }
  termios tio{};
  if (tcgetattr(fd, &tio) != 0) {
    const int e = errno;
    ::close(fd);
    return rt::make_error(path + ": not a serial line (tcgetattr: " + std::strerror(e) + ")", e);
  }
  // Two programs driving one robot interleave their packets. flock() keeps
  // out any other SerialPort, in any process, even as root; TIOCEXCL keeps
  // out every other program that opens the line (except with CAP_SYS_ADMIN).
  if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    const int e = errno;
    ::close(fd);
    if (e == EWOULDBLOCK) return busy(path);
    return rt::make_error(path + ": cannot lock: " + std::strerror(e), e);
  }
  if (::ioctl(fd, TIOCEXCL) != 0) {
    const int e = errno;
    ::close(fd);
    return rt::make_error(path + ": cannot take exclusive use (TIOCEXCL: " + std::strerror(e) + ")", e);
  }
  // Raw 8N1, receiver on, modem lines ignored, no flow control.
  tio.c_iflag = 0;
  tio.c_oflag = 0;
  tio.c_lflag = 0;
  tio.c_cflag = CS8 | CREAD | CLOCAL;
  tio.c_cc[VMIN] = 0;
  tio.c_cc[VTIME] = 0;
  cfsetispeed(&tio, speed);
  cfsetospeed(&tio, speed);
  if (tcsetattr(fd, TCSANOW, &tio) != 0) {
    const int e = errno;
    release(fd);
    return rt::make_error(path + ": cannot set raw 8N1 at " + std::to_string(baud) + ": " + std::strerror(e), e);
  }
  tcflush(fd, TCIOFLUSH);
  fd_ = fd;
  path_ = path;
  baud_ = baud;
  return rt::Ok{};
}

void SerialPort::close() {
  if (fd_ >= 0) release(fd_);
  fd_ = -1;
}

IoResult SerialPort::write_all(const uint8_t* data, std::size_t n, int timeout_ms) {
  if (fd_ < 0) return {IoResult::Error, 0, EBADF};
  const int64_t deadline = rt::now_ns() + static_cast<int64_t>(timeout_ms) * rt::kNsPerMs;
  std::size_t done = 0;
  while (done < n) {
    const ssize_t w = ::write(fd_, data + done, n - done);
    if (w > 0) {
      done += static_cast<std::size_t>(w);
      continue;
    }
    const int we = w < 0 ? errno : EAGAIN;  // nothing written: wait for room
    if (we == EINTR) continue;
    if (we != EAGAIN) return {we == EIO ? IoResult::HangUp : IoResult::Error, done, we};
    pollfd p{fd_, POLLOUT, 0};
    const int rc = ::poll(&p, 1, remaining_ms(deadline));
    const int pe = rc < 0 ? errno : 0;
    if (rc == 0) return {IoResult::Timeout, done, 0};
    if (rc < 0 && pe != EINTR) return {IoResult::Error, done, pe};
    if (rc > 0 && (p.revents & (POLLHUP | POLLERR))) return {IoResult::HangUp, done, EIO};
  }
  return {IoResult::Ok, done, 0};
}

IoResult SerialPort::read_some(uint8_t* out, std::size_t cap, int timeout_ms) {
  if (fd_ < 0) return {IoResult::Error, 0, EBADF};
  const int64_t deadline = rt::now_ns() + static_cast<int64_t>(timeout_ms) * rt::kNsPerMs;
  for (;;) {
    pollfd p{fd_, POLLIN, 0};
    const int rc = ::poll(&p, 1, remaining_ms(deadline));
    if (rc < 0) {
      const int e = errno;
      if (e == EINTR) continue;
      return {IoResult::Error, 0, e};
    }
    if (rc == 0) return {IoResult::Timeout, 0, 0};
    if (p.revents & POLLIN) {
      const ssize_t r = ::read(fd_, out, cap);
      if (r > 0) return {IoResult::Ok, static_cast<std::size_t>(r), 0};
      const int e = r < 0 ? errno : 0;
      if (e == EINTR || e == EAGAIN) continue;
      if (r < 0) return {e == EIO ? IoResult::HangUp : IoResult::Error, 0, e};
      return {IoResult::HangUp, 0, EIO};  // end of file: the other side is gone
    }
    if (p.revents & (POLLHUP | POLLERR | POLLNVAL)) return {IoResult::HangUp, 0, EIO};
  }
}

void SerialPort::flush_input() {
  if (fd_ >= 0) tcflush(fd_, TCIFLUSH);
}

}  // namespace fio
