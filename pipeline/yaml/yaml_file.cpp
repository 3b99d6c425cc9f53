// open_yaml: see yaml/include/pipeline/yaml_file.hpp. OpenCV's YAML reader
// is lenient where a configuration must not be: it keeps a trailing comment
// as part of an unquoted string, lets the first of two duplicate keys win,
// wraps integers past 32 bits, and meets an empty or binary file with an
// assertion. So the text is checked first, line by line, for the block-style
// YAML our files use, and the cleaned text is what OpenCV parses.
#include "pipeline/yaml_file.hpp"

#include <cerrno>
#include <climits>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <vector>

namespace pipeline {
namespace {

// Cuts a comment off a line: '#' at the start or after white space, outside
// quotes, begins a comment in YAML.
std::string strip_comment(const std::string& line) {
  char quote = 0;
  for (std::size_t i = 0; i < line.size(); ++i) {
    const char c = line[i];
    if (quote) {
      if (c == quote) quote = 0;
    } else if (c == '"' || c == '\'') {
      quote = c;
    } else if (c == '#' && (i == 0 || line[i - 1] == ' ' || line[i - 1] == '\t')) {
      std::size_t end = i;
      while (end > 0 && (line[end - 1] == ' ' || line[end - 1] == '\t')) --end;
      return line.substr(0, end);
    }
  }
  return line;
}

struct Scope {
  std::size_t indent;
  std::string path;
  std::set<std::string> keys;
};

bool plain_integer(const std::string& v) {
  std::size_t i = (v[0] == '-' || v[0] == '+') ? 1 : 0;
  if (i == v.size()) return false;
  for (; i < v.size(); ++i)
    if (v[i] < '0' || v[i] > '9') return false;
  return true;
}

// Checks the text and returns it without comments, or an error naming the
// file, the line and the key.
rt::Result<std::string> checked_text(const std::string& path, const std::string& raw) {
  for (std::size_t i = 0; i < raw.size(); ++i) {
    const auto c = static_cast<unsigned char>(raw[i]);
    if (c == 0 || c == 0x7f || (c < 0x20 && c != '\n' && c != '\r' && c != '\t'))
      return rt::make_error(path + ": not a YAML text file (byte 0x" + cv::format("%02x", c) + " at offset " +
                            std::to_string(i) + ")");
  }
  std::istringstream in(raw);
  std::ostringstream out;
  std::vector<Scope> scopes{{0, "", {}}};
  std::string section;  // the last key that opened a section
  std::string line;
  int number = 0;
  bool any_key = false;
  while (std::getline(in, line)) {
    ++number;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    const std::string text = strip_comment(line);
    out << text << '\n';
    std::size_t indent = text.find_first_not_of(' ');
    if (indent == std::string::npos || text[indent] == '%' || text.compare(indent, 3, "---") == 0) continue;
    // A sequence entry ("- key: v") opens a fresh mapping one level in.
    bool entry = false;
    while (text.compare(indent, 2, "- ") == 0) {
      indent += 2;
      while (indent < text.size() && text[indent] == ' ') ++indent;
      entry = true;
    }
    const std::size_t colon = text.find(':', indent);
    if (colon == std::string::npos || text[indent] == '{' || text[indent] == '[' || text[indent] == '"') continue;
    if (colon + 1 < text.size() && text[colon + 1] != ' ') continue;  // not "key: value" (a URL, a time)
    const std::string key = text.substr(indent, colon - indent);
    if (key.find_first_of(" {}[],") != std::string::npos) continue;
    if (entry) {
      while (scopes.size() > 1 && scopes.back().indent >= indent) scopes.pop_back();
      scopes.push_back({indent, section, {}});
    } else {
      while (scopes.size() > 1 && scopes.back().indent > indent) scopes.pop_back();
      if (scopes.back().indent < indent) scopes.push_back({indent, section, {}});
    }
    Scope& scope = scopes.back();
    const std::string full = scope.path.empty() ? key : scope.path + "." + key;
    if (!scope.keys.insert(key).second)
      return rt::make_error(path + ":" + std::to_string(number) + ": duplicate key '" + full +
                            "' (each key may appear once)");
    any_key = true;
    std::string value = text.substr(colon + 1);
    value.erase(0, value.find_first_not_of(' '));
    if (value.empty()) {
      section = full;  // the lines below, indented further, belong to this key
      continue;
    }
    if (plain_integer(value)) {
      errno = 0;
      const long long v = std::strtoll(value.c_str(), nullptr, 10);
      if (errno == ERANGE || v > INT_MAX || v < INT_MIN)
        return rt::make_error(path + ":" + std::to_string(number) + ": key '" + full + "': " + value +
                              " is out of range for an integer");
    }
  }
  if (!any_key) return rt::make_error(path + ": is empty (no keys)");
  return out.str();
}

}  // namespace

rt::Result<std::shared_ptr<cv::FileStorage>> open_yaml(const std::string& path, const std::string& what) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) return rt::make_error(path + ": no such " + what, ENOENT);
  std::ifstream file(path, std::ios::binary);
  if (!file) {
    const int err = errno;
    return rt::make_error(path + ": cannot be read: " + std::strerror(err), err);
  }
  std::ostringstream raw;
  raw << file.rdbuf();
  auto text = checked_text(path, raw.str());
  if (!text) return text.error();
  auto fs = std::make_shared<cv::FileStorage>();
  try {
    if (!fs->open(*text, cv::FileStorage::READ | cv::FileStorage::MEMORY | cv::FileStorage::FORMAT_YAML))
      return rt::make_error(path + ": cannot be read as YAML");
  } catch (const cv::Exception& e) {
    return rt::make_error(path + ": not valid YAML: " + e.msg);
  }
  return fs;
}

}  // namespace pipeline
