// Args: see cli_args.hpp.
#include "cli_args.hpp"

#include <cstdlib>
#include <stdexcept>

namespace tools {

Args::Args(int argc, char** argv, int first) {
  for (int i = first; i < argc; ++i) argv_.emplace_back(argv[i]);
}

bool Args::has(const std::string& flag) const {
  for (const auto& a : argv_)
    if (a == flag) return true;
  return false;
}

std::string Args::text(const std::string& flag, const std::string& fallback) const {
  for (std::size_t i = 0; i + 1 < argv_.size(); ++i)
    if (argv_[i] == flag) return argv_[i + 1];
  return fallback;
}

double Args::number(const std::string& flag, double fallback) const {
  const std::string v = text(flag, "");
  if (v.empty()) {
    if (has(flag)) throw std::invalid_argument(flag + " needs a value");
    return fallback;
  }
  char* end = nullptr;
  const double d = std::strtod(v.c_str(), &end);
  if (end == v.c_str() || *end != '\0') throw std::invalid_argument(flag + ": '" + v + "' is not a number");
  return d;
}

std::vector<std::string> Args::list(const std::string& flag) const {
  std::vector<std::string> out;
  for (std::size_t i = 0; i < argv_.size(); ++i) {
    if (argv_[i] != flag) continue;
    for (std::size_t j = i + 1; j < argv_.size() && argv_[j].rfind("--", 0) != 0; ++j) out.push_back(argv_[j]);
  }
  return out;
}

std::string Args::unknown(const std::vector<std::string>& known) const {
  for (const auto& a : argv_) {
    if (a.rfind("--", 0) != 0) continue;
    bool ok = false;
    for (const auto& k : known) ok = ok || k == a;
    if (!ok) return a;
  }
  return {};
}

}  // namespace tools
