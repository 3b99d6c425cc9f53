// Report: see report.hpp.
#include "report.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>

namespace navbench {

double percentile(std::vector<double> v, double q) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const double at = q * static_cast<double>(v.size() - 1);
  const std::size_t lo = static_cast<std::size_t>(std::floor(at)), hi = std::min(v.size() - 1, lo + 1);
  return v[lo] + (v[hi] - v[lo]) * (at - static_cast<double>(lo));
}

void Report::add(const std::string& key, double value, const std::string& unit) {
  if (!std::isfinite(value)) {
    json_[key] = nullptr;
    table_.emplace_back(key, "n/a");
    return;
  }
  // JSON has one number type: a count is written "173", as %.6g wrote it, not "173.0".
  if (std::abs(value) < 0x1p53 && value == std::trunc(value)) json_[key] = static_cast<int64_t>(value);
  else json_[key] = value;
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.6g", value);
  table_.emplace_back(key, unit.empty() ? std::string(buf) : buf + (" " + unit));
}

void Report::add(const std::string& key, const std::string& value) {
  json_[key] = value;
  table_.emplace_back(key, value);
}

void Report::add_bool(const std::string& key, bool value) {
  json_[key] = value;
  table_.emplace_back(key, value ? "yes" : "no");
}

void Report::add_json(const std::string& key, nlohmann::ordered_json value) { json_[key] = std::move(value); }

void Report::print(bool json) const {
  if (json) {
    std::printf("%s\n", json_.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace).c_str());
    return;
  }
  std::printf("%s\n", title_.c_str());
  for (const auto& [key, text] : table_) std::printf("  %-28s %s\n", key.c_str(), text.c_str());
  for (const auto& n : notes_) std::printf("  %s\n", n.c_str());
}

}  // namespace navbench
