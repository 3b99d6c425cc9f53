// navbench output: one JSON object with --json, otherwise a human table.
// Every subcommand fills a Report; nothing else prints to stdout.
#pragma once

#include <nlohmann/json.hpp>

#include <string>
#include <utility>
#include <vector>

namespace navbench {

// The q-quantile (0..1) by linear interpolation; NaN (null) for no values.
double percentile(std::vector<double> values, double q);

class Report {
 public:
  explicit Report(std::string title) : title_(std::move(title)) {}
  // A non-finite value is JSON null ("n/a" in the table): an error over an
  // empty set is not 0.
  void add(const std::string& key, double value, const std::string& unit = "");
  void add(const std::string& key, const std::string& value);
  void add_bool(const std::string& key, bool value);
  // Nested values (lists, objects): in the JSON only, not in the table.
  void add_json(const std::string& key, nlohmann::ordered_json value);
  void note(std::string line) { notes_.push_back(std::move(line)); }
  void print(bool json) const;

 private:
  std::string title_;
  nlohmann::ordered_json json_ = nlohmann::ordered_json::object();  // keys in the order added
  std::vector<std::pair<std::string, std::string>> table_;           // key, text
  std::vector<std::string> notes_;
};

}  // namespace navbench
