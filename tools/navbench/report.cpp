// Report and Args: see report.hpp.
#include "report.hpp"

#include <cmath>
#include <cstdio>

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

}  // namespace navbench
