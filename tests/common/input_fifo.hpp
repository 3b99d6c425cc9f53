// A FIFO standing in for an evdev device in tests (there is no uinput
// here): input_event records written to it read as a device's would.
#pragma once

#include <doctest/doctest.h>

#include <fcntl.h>
#include <linux/input.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstdint>
#include <string>

namespace testutil {

// A FIFO at a fresh path and its writer. The writer holds it O_RDWR so
// opening never blocks; closing it is the reader's end of file.
struct Fifo {
  std::string path;
  int writer = -1;
  bool short_write = false;
  Fifo() {
    static int n = 0;
    path = "/tmp/navd-test-input-" + std::to_string(getpid()) + "-" + std::to_string(n++);
    make();
  }
  ~Fifo() {
    CHECK_FALSE(short_write);
    close_writer();
    ::unlink(path.c_str());
  }
  void make() {
    ::unlink(path.c_str());
    REQUIRE(::mkfifo(path.c_str(), 0600) == 0);
    writer = ::open(path.c_str(), O_RDWR | O_NONBLOCK | O_CLOEXEC);
    REQUIRE(writer >= 0);
  }
  void close_writer() {
    if (writer >= 0) ::close(writer);
    writer = -1;
  }
  // No assertion here: the allocation test writes inside its counting scope.
  void bytes(const void* data, std::size_t n) {
    if (::write(writer, data, n) != static_cast<ssize_t>(n)) short_write = true;
  }
  void record(unsigned type, unsigned code, int value, long usec = 0) {
    input_event ev{};
    ev.input_event_usec = usec;
    ev.type = static_cast<uint16_t>(type);
    ev.code = static_cast<uint16_t>(code);
    ev.value = value;
    bytes(&ev, sizeof ev);
  }
  void syn() { record(EV_SYN, SYN_REPORT, 0); }
  void key(unsigned code, int value) {
    record(EV_MSC, MSC_SCAN, 0x70000 + static_cast<int>(code));  // as a USB keyboard sends it
    record(EV_KEY, code, value);
    syn();
  }
  void axis(unsigned code, int value) {
    record(EV_ABS, code, value);
    syn();
  }
};

}  // namespace testutil
