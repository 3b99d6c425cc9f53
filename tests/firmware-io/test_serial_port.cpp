// SerialPort on real ptys: a line is held by one SerialPort at a time, in
// any process and even as root (flock), other programs are kept out with
// TIOCEXCL, which is given up on close so the port can be reopened while the
// far end stays open; a vanished far end is a hang-up; errors keep errno.
#include <doctest/doctest.h>

#include <fcntl.h>
#include <stdlib.h>
#include <sys/ioctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <string>

#include "fio/serial_port.hpp"

namespace {

// The master side of a fresh pty; slave() is the path a SerialPort opens.
struct Pty {
  int master = -1;
  std::string slave_path;
  Pty() {
    master = posix_openpt(O_RDWR | O_NOCTTY | O_CLOEXEC);
    REQUIRE(master >= 0);
    REQUIRE(grantpt(master) == 0);
    REQUIRE(unlockpt(master) == 0);
    char name[128];
    REQUIRE(ptsname_r(master, name, sizeof name) == 0);
    slave_path = name;
  }
  ~Pty() { close_master(); }
  void close_master() {
    if (master >= 0) ::close(master);
    master = -1;
  }
};

// Whether the line is in exclusive mode, asked through a descriptor of our
// own (root may open it regardless).
int exclusive(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) return errno == EBUSY ? 1 : -1;
  int excl = -1;
  if (ioctl(fd, TIOCGEXCL, &excl) != 0) excl = -1;
  ::close(fd);
  return excl;
}

}  // namespace

TEST_CASE("a second SerialPort on a held line is refused as busy, in this process and in another") {
  Pty pty;
  fio::SerialPort first;
  REQUIRE(first.open(pty.slave_path, 9600).ok());

  fio::SerialPort second;
  const rt::Status st = second.open(pty.slave_path, 9600);
  REQUIRE_FALSE(st.ok());
  CHECK(st.error().message == pty.slave_path + ": busy: another process has it open");
  CHECK(st.error().code == EBUSY);
  CHECK_FALSE(second.is_open());

  const pid_t child = fork();
  REQUIRE(child >= 0);
  if (child == 0) {
    fio::SerialPort other;
    const rt::Status r = other.open(pty.slave_path, 9600);
    _exit(r.ok() ? 0 : r.error().code == EBUSY ? 3 : 4);
  }
  int status = 0;
  REQUIRE(waitpid(child, &status, 0) == child);
  REQUIRE(WIFEXITED(status));
  CHECK(WEXITSTATUS(status) == 3);

  first.close();
  CHECK(second.open(pty.slave_path, 9600).ok());
}

TEST_CASE("other programs are kept out with TIOCEXCL, given up on close so a reconnect succeeds") {
  Pty pty;
  // The far end holds the line open throughout, as nomad-sim does with its pty.
  const int far_end = ::open(pty.slave_path.c_str(), O_RDWR | O_NOCTTY | O_CLOEXEC);
  REQUIRE(far_end >= 0);
  fio::SerialPort port;
  REQUIRE(port.open(pty.slave_path, 19200).ok());
  // Non-root: the open itself fails with EBUSY; root: it succeeds and reports the mode.
  CHECK(exclusive(pty.slave_path) == 1);
  port.close();
  CHECK(exclusive(pty.slave_path) == 0);
  CHECK(port.open(pty.slave_path, 19200).ok());
  ::close(far_end);
}

TEST_CASE("a pty whose master closes is a hang-up, and bytes cross both ways before that") {
  Pty pty;
  fio::SerialPort port;
  REQUIRE(port.open(pty.slave_path, 38400).ok());
  const uint8_t out[3] = {1, 2, 3};
  CHECK(port.write_all(out, sizeof out, 500).kind == fio::IoResult::Ok);
  uint8_t got[8] = {};
  CHECK(::read(pty.master, got, sizeof got) == 3);
  CHECK(::write(pty.master, "xy", 2) == 2);
  const fio::IoResult r = port.read_some(got, sizeof got, 500);
  CHECK(r.kind == fio::IoResult::Ok);
  CHECK(r.bytes == 2);
  CHECK(port.read_some(got, sizeof got, 20).kind == fio::IoResult::Timeout);
  pty.close_master();
  const fio::IoResult hup = port.read_some(got, sizeof got, 500);
  CHECK(hup.kind == fio::IoResult::HangUp);
  CHECK(hup.err == EIO);
}

TEST_CASE("open failures keep their errno") {
  fio::SerialPort port;
  const rt::Status missing = port.open("/dev/nonexistent-nomad", 9600);
  REQUIRE_FALSE(missing.ok());
  CHECK(missing.error().code == ENOENT);
  CHECK(missing.error().message == "/dev/nonexistent-nomad: cannot open: No such file or directory");
  const rt::Status notty = port.open("/dev/null", 9600);
  REQUIRE_FALSE(notty.ok());
  CHECK(notty.error().code == ENOTTY);
  const rt::Status baud = port.open("/dev/null", 115200);
  REQUIRE_FALSE(baud.ok());
  CHECK(baud.error().message == "/dev/null: baud 115200 not supported (4800, 9600, 19200, 38400)");
}
