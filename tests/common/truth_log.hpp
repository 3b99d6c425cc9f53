// Reading back what nomad-sim writes as JSON lines, for every test suite:
// its ground-truth log (--truth FILE) as TruthLines, and any JSONL file
// (--record's poses.jsonl) as JSON objects. Header-only, nlohmann.
#pragma once

#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdint>
#include <fstream>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace testutil {

// One tick of nomad-sim's ground truth, written at --truth-hz (default 50).
// Floor frame: x, y in metres, angles in radians counter-clockwise from +x.
struct TruthLine {
  double t = 0;                   // "t": seconds since nomad-sim started (4 decimals)
  double x = 0, y = 0;            // "x", "y": the robot's true position
  double steer = 0, turret = 0;   // "steer", "turret": the true wheel and turret headings
  double v = 0;                   // "v": translation speed, m/s
  double vs = 0, vr = 0;          // "vs", "vr": steering and turret rates, rad/s
  double odom_x = 0, odom_y = 0;  // "odom_x", "odom_y": where the robot's odometry believes it is
  bool timed_out = false;         // "timed_out": stopped by the robot's own motion timeout
  // "bumpers": bit i set while the bumper 18 x i degrees counter-clockwise of
  // the base's start heading touches a wall (20 bumpers; 0 without --world).
  uint32_t bumpers = 0;
};

// Every complete line of a JSONL file. A last line without its newline is
// still being written and is left out; any other line that is not a JSON
// object throws, naming the file and the line.
inline std::vector<nlohmann::json> read_jsonl(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open");
  std::vector<nlohmann::json> out;
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    if (in.eof()) break;  // no newline: nomad-sim is still writing it
    nlohmann::json j = nlohmann::json::parse(line, nullptr, false);
    if (!j.is_object()) throw std::runtime_error(path + ":" + std::to_string(n) + ": not a JSON object: " + line);
    out.push_back(std::move(j));
  }
  return out;
}

// nomad-sim's --truth log. A line without one of the keys above, or with a
// value of the wrong type, throws, naming the file, the line and the key: a
// test must not read a missing value as 0.
inline std::vector<TruthLine> read_truth(const std::string& path) {
  static constexpr std::pair<const char*, double TruthLine::*> kReals[] = {
      {"t", &TruthLine::t},         {"x", &TruthLine::x},          {"y", &TruthLine::y},
      {"steer", &TruthLine::steer}, {"turret", &TruthLine::turret}, {"v", &TruthLine::v},
      {"vs", &TruthLine::vs},       {"vr", &TruthLine::vr},         {"odom_x", &TruthLine::odom_x},
      {"odom_y", &TruthLine::odom_y}};
  std::vector<TruthLine> out;
  int n = 0;
  for (const nlohmann::json& j : read_jsonl(path)) {
    ++n;
    try {
      TruthLine r;
      for (const auto& [key, member] : kReals) r.*member = j.at(key).get<double>();
      r.timed_out = j.at("timed_out").get<bool>();
      r.bumpers = j.at("bumpers").get<uint32_t>();
      out.push_back(r);
    } catch (const nlohmann::json::exception& e) {
      throw std::runtime_error(path + ":" + std::to_string(n) + ": " + e.what());
    }
  }
  return out;
}

// Distance travelled along the truth log (sum of steps between lines).
inline double path_length(const std::vector<TruthLine>& lines, double from_t = -1e9, double to_t = 1e9) {
  double d = 0;
  for (std::size_t i = 1; i < lines.size(); ++i)
    if (lines[i].t > from_t && lines[i].t <= to_t)
      d += std::hypot(lines[i].x - lines[i - 1].x, lines[i].y - lines[i - 1].y);
  return d;
}

}  // namespace testutil
