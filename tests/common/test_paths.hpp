// Test helpers shared by the suites: where the built binaries are, and the
// child-process runner from tools/common under the tests' namespace.
#pragma once

#include <string>

#include "child_process.hpp"

namespace testutil {

using tools::ChildProcess;

// <build>/bin/<name>
inline std::string bin(const std::string& name) { return std::string(NAVD_BIN_DIR) + "/" + name; }

}  // namespace testutil
