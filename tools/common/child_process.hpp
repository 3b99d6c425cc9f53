// Runs one of our binaries as a real child process, with extra environment,
// capturing stdout and stderr: how navbench starts nomad-sim, and how the
// end-to-end tests exercise exactly what an operator or systemd would run.
#pragma once

#include <sys/types.h>

#include <map>
#include <string>
#include <vector>

namespace tools {

class ChildProcess {
 public:
  ChildProcess(const std::string& binary, const std::vector<std::string>& args,
               const std::map<std::string, std::string>& env = {});
  ~ChildProcess();
  ChildProcess(const ChildProcess&) = delete;
  ChildProcess& operator=(const ChildProcess&) = delete;

  pid_t pid() const { return pid_; }
  void signal(int sig);
  // Waits up to timeout_ms; returns the exit code, 128+signal, or -1 on timeout.
  int wait(int timeout_ms);
  // Reads whatever stdout has so far, up to the first newline when wanted
  // (waiting up to timeout_ms for it).
  std::string read_line(int timeout_ms);
  // Reads whatever the child has written so far, without waiting; a test
  // that watches a long-running child calls it so the pipes never fill.
  void drain();
  const std::string& out();  // everything read from stdout so far (after wait or drain)
  const std::string& err();

 private:
  void pump(int timeout_ms);
  pid_t pid_ = -1;
  int out_fd_ = -1;
  int err_fd_ = -1;
  std::string out_, err_;
  std::size_t line_pos_ = 0;
  bool exited_ = false;
  int status_ = 0;
};

}  // namespace tools
