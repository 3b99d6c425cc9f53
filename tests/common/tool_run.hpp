// Runs one of our built command-line tools to its end, as a user would, and
// keeps what it said: the suites that test a tool's exit codes and messages
// share this rather than each wrapping ChildProcess again.
#pragma once

#include <string>
#include <vector>

#include "test_paths.hpp"

namespace testutil {

struct Run {
  int code;
  std::string out, err;
};

// <build>/bin/<binary> with args; code is ChildProcess::wait's (a timeout kills it).
inline Run run_tool(const std::string& binary, const std::vector<std::string>& args, int timeout_ms = 30000) {
  ChildProcess p(bin(binary), args);
  const int code = p.wait(timeout_ms);
  return {code, p.out(), p.err()};
}

}  // namespace testutil
