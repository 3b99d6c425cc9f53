// Report and Args: see report.hpp.
#include "report.hpp"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <stdexcept>

namespace navbench {

std::string json_escape(const std::string& s) {
  std::string o = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') {
      o += '\\';
      o += c;
    } else if (static_cast<unsigned char>(c) < 0x20) {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\u%04x", c);
      o += buf;
    } else {
      o += c;
    }
  }
  return o + "\"";
}

void Report::add(const std::string& key, double value, const std::string& unit) {
  char buf[64];
  if (!std::isfinite(value)) {
    fields_.push_back({key, "null", "n/a"});
    return;
  }
  std::snprintf(buf, sizeof buf, "%.6g", value);
  std::string text = buf;
  if (!unit.empty()) text += " " + unit;
  fields_.push_back({key, buf, text});
}

void Report::add(const std::string& key, const std::string& value) {
  fields_.push_back({key, json_escape(value), value});
}

void Report::add_bool(const std::string& key, bool value) {
  fields_.push_back({key, value ? "true" : "false", value ? "yes" : "no"});
}

void Report::add_json(const std::string& key, std::string json) {
  fields_.push_back({key, std::move(json), "", false});
}

void Report::print(bool json) const {
  if (json) {
    std::string o = "{";
    for (std::size_t i = 0; i < fields_.size(); ++i)
      o += (i ? ", " : "") + json_escape(fields_[i].key) + ": " + fields_[i].json;
    std::printf("%s}\n", o.c_str());
    return;
  }
  std::printf("%s\n", title_.c_str());
  for (const auto& f : fields_)
    if (f.in_table) std::printf("  %-28s %s\n", f.key.c_str(), f.text.c_str());
  for (const auto& n : notes_) std::printf("  %s\n", n.c_str());
}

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

}  // namespace navbench
