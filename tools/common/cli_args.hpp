// Command-line flags for the tools: "--name value" pairs, "--name v1 v2 ..."
// lists and bare switches, with unknown flags reported instead of ignored.
#pragma once

#include <string>
#include <vector>

namespace tools {

class Args {
 public:
  Args(int argc, char** argv, int first);
  bool has(const std::string& flag) const;
  double number(const std::string& flag, double fallback) const;
  std::string text(const std::string& flag, const std::string& fallback) const;
  std::vector<std::string> list(const std::string& flag) const;  // every value after flag until the next --flag
  // Flags given but never asked for: a typo should fail, not be ignored.
  std::string unknown(const std::vector<std::string>& known) const;

 private:
  std::vector<std::string> argv_;
};

}  // namespace tools
