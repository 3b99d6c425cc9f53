// A serial line opened by path (a real UART, a USB adapter or a pty), raw
// 8N1 with no flow control, read with poll() and millisecond timeouts.
// termios directly rather than LibSerial: LibSerial reports timeouts and
// errors by throwing, which must never cross the servo thread, and its read
// timeouts are per call rather than a deadline we control. Every failure
// keeps its errno; hang-up (POLLHUP, EIO: the adapter was unplugged or the
// simulator went away) is reported as its own outcome.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

#include "rt/result.hpp"

namespace fio {

struct IoResult {
  enum Kind : uint8_t { Ok, Timeout, HangUp, Error } kind = Ok;
  std::size_t bytes = 0;
  int err = 0;  // errno for HangUp and Error
};

class SerialPort {
 public:
  SerialPort() = default;
  ~SerialPort();
  SerialPort(const SerialPort&) = delete;
  SerialPort& operator=(const SerialPort&) = delete;

  // Supported: 4800, 9600, 19200, 38400. Takes the line for this port alone
  // (flock, and TIOCEXCL until close): a line another SerialPort or another
  // program holds is refused as "<path>: busy: another process has it open",
  // code EBUSY. TIOCEXCL does not stop root; the flock stops every SerialPort.
  rt::Status open(const std::string& path, int baud);
  void close();
  bool is_open() const { return fd_ >= 0; }
  const std::string& path() const { return path_; }
  int baud() const { return baud_; }

  // Writes every byte, looping on partial writes and EINTR, within timeout_ms.
  IoResult write_all(const uint8_t* data, std::size_t n, int timeout_ms);
  // Waits up to timeout_ms for input, then reads what is there (at most cap).
  IoResult read_some(uint8_t* out, std::size_t cap, int timeout_ms);
  // Discards unread input (stale replies, line noise).
  void flush_input();

 private:
  int fd_ = -1;
  std::string path_;
  int baud_ = 0;
};

}  // namespace fio
