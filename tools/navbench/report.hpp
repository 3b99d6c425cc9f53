// navbench output: one JSON object with --json, otherwise a human table.
// Every subcommand fills a Report; nothing else prints to stdout.
#pragma once

#include <string>
#include <utility>
#include <vector>

namespace navbench {

class Report {
 public:
  explicit Report(std::string title) : title_(std::move(title)) {}
  void add(const std::string& key, double value, const std::string& unit = "");
  void add(const std::string& key, const std::string& value);
  void add_bool(const std::string& key, bool value);
  // Raw JSON for nested values (lists, objects); not shown in the table.
  void add_json(const std::string& key, std::string json);
  void note(std::string line) { notes_.push_back(std::move(line)); }
  void print(bool json) const;

 private:
  struct Field {
    std::string key;
    std::string json;
    std::string text;
    bool in_table = true;
  };
  std::string title_;
  std::vector<Field> fields_;
  std::vector<std::string> notes_;
};

std::string json_escape(const std::string& s);

}  // namespace navbench
