// Schema-driven configuration reader: see pipeline/config.hpp. Each key is a
// row (path, kind, bounds, destination); the file is walked once so unknown
// keys are found too.
#include "pipeline/config.hpp"

#include "pipeline/yaml_file.hpp"

#include <opencv2/core.hpp>

#include <cmath>
#include <functional>
#include <map>
#include <vector>

namespace pipeline {
namespace {

struct Key {
  std::string path;
  std::function<std::string(const cv::FileNode&)> read;  // empty string = accepted
};

std::string type_name(const cv::FileNode& n) {
  if (n.isInt()) return "integer";
  if (n.isReal()) return "number";
  if (n.isString()) return "string '" + static_cast<std::string>(n) + "'";
  if (n.isMap()) return "a map";
  if (n.isSeq()) return "a list";
  return "nothing";
}

Key real_key(std::string path, double* dst, double lo, double hi) {
  return {std::move(path), [dst, lo, hi](const cv::FileNode& n) -> std::string {
            if (!n.isReal() && !n.isInt()) return "must be a number, got " + type_name(n);
            const double v = static_cast<double>(n);
            if (!std::isfinite(v) || v < lo || v > hi)
              return "must be in [" + cv::format("%g", lo) + ", " + cv::format("%g", hi) + "], got " +
                     cv::format("%g", v);
            *dst = v;
            return {};
          }};
}

Key int_key(std::string path, int* dst, int lo, int hi) {
  return {std::move(path), [dst, lo, hi](const cv::FileNode& n) -> std::string {
            if (!n.isInt()) return "must be an integer, got " + type_name(n);
            const int v = static_cast<int>(n);
            if (v < lo || v > hi) return "must be in [" + std::to_string(lo) + ", " + std::to_string(hi) + "], got " +
                                         std::to_string(v);
            *dst = v;
            return {};
          }};
}

Key choice_key(std::string path, std::string* dst, std::vector<std::string> allowed) {
  return {std::move(path), [dst, allowed](const cv::FileNode& n) -> std::string {
            if (!n.isString()) return "must be a string, got " + type_name(n);
            const std::string v = n;
            for (const auto& a : allowed)
              if (a == v) {
                *dst = v;
                return {};
              }
            std::string list;
            for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + a;
            return "must be one of " + list + ", got '" + v + "'";
          }};
}

Key string_key(std::string path, std::string* dst) {
  return {std::move(path), [dst](const cv::FileNode& n) -> std::string {
            if (!n.isString()) return "must be a string, got " + type_name(n);
            *dst = static_cast<std::string>(n);
            return {};
          }};
}

Key bool_key(std::string path, bool* dst) {
  return {std::move(path), [dst](const cv::FileNode& n) -> std::string {
            if (n.isInt() && (static_cast<int>(n) == 0 || static_cast<int>(n) == 1)) {
              *dst = static_cast<int>(n) == 1;
              return {};
            }
            if (n.isString()) {
              const std::string v = n;
              if (v == "true" || v == "yes" || v == "on") return *dst = true, std::string{};
              if (v == "false" || v == "no" || v == "off") return *dst = false, std::string{};
            }
            return "must be true or false, got " + type_name(n);
          }};
}

void loop_keys(std::vector<Key>& keys, const std::string& name, LoopConfig& c) {
  keys.push_back(real_key(name + ".rate_hz", &c.rate_hz, 0.1, 1000.0));
  keys.push_back(int_key(name + ".cpu", &c.cpu, -1, 1023));
  keys.push_back(int_key(name + ".fifo_priority", &c.fifo_priority, 0, 99));
  keys.push_back(int_key(name + ".spin_us", &c.spin_us, 0, 10000));
}

std::vector<Key> schema(NavdConfig& c) {
  std::vector<Key> k;
  k.push_back(choice_key("camera.source", &c.camera.source, {"synthetic", "v4l2", "sequence", "sim"}));
  k.push_back(string_key("camera.device", &c.camera.device));
  k.push_back({"camera.fourcc", [&c](const cv::FileNode& n) -> std::string {
                 if (!n.isString()) return "must be a string, got " + type_name(n);
                 const std::string v = n;
                 if (!v.empty() && v.size() != 4) return "must be a four-character code such as YUYV or MJPG, got '" + v + "'";
                 c.camera.fourcc = v;
                 return {};
               }});
  k.push_back(choice_key("camera.format", &c.camera.format, {"gray", "bgr"}));
  k.push_back(int_key("camera.width", &c.camera.width, 16, 4096));
  k.push_back(int_key("camera.height", &c.camera.height, 16, 4096));
  k.push_back(real_key("camera.fps", &c.camera.fps, 0.1, 500.0));
  k.push_back(int_key("camera.pool_slots", &c.camera.pool_slots, 2, 256));
  k.push_back(real_key("camera.stall_timeout_s", &c.camera.stall_timeout_s, 0.01, 60.0));
  loop_keys(k, "tracking", c.tracking);
  loop_keys(k, "predictor", c.predictor);
  loop_keys(k, "servo", c.servo);
  k.push_back(string_key("robot.port", &c.robot.port));
  k.push_back({"robot.baud", [&c](const cv::FileNode& n) -> std::string {
                 if (!n.isInt()) return "must be an integer, got " + type_name(n);
                 const int b = n;
                 if (b != 4800 && b != 9600 && b != 19200 && b != 38400)
                   return "must be 4800, 9600, 19200 or 38400, got " + std::to_string(b);
                 c.robot.baud = b;
                 return {};
               }});
  k.push_back(real_key("robot.motion_timeout_s", &c.robot.motion_timeout_s, 0.0, 255.0));
  k.push_back(real_key("robot.max_trans_mps", &c.robot.max_trans_mps, 0.0, 0.6));
  k.push_back(real_key("robot.max_steer_radps", &c.robot.max_steer_radps, 0.0, 1.6));
  k.push_back(real_key("robot.max_turret_radps", &c.robot.max_turret_radps, 0.0, 1.6));
  k.push_back(real_key("robot.command_stale_s", &c.robot.command_stale_s, 0.01, 10.0));
  k.push_back(string_key("control.socket", &c.control_socket));
  k.push_back(choice_key("log.level", &c.log_level, {"debug", "info", "warn", "error"}));
  k.push_back(bool_key("lock_memory", &c.lock_memory));
  return k;
}

// Walks the file's maps, checking every leaf against the schema.
std::string walk(const cv::FileNode& node, const std::string& prefix, const std::map<std::string, Key*>& by_path,
                 const std::string& file) {
  for (const std::string& name : node.keys()) {
    const std::string path = prefix.empty() ? name : prefix + "." + name;
    const cv::FileNode child = node[name];
    auto it = by_path.find(path);
    if (it == by_path.end()) {
      if (child.isMap()) {
        const std::string err = walk(child, path, by_path, file);
        if (!err.empty()) return err;
        continue;
      }
      return file + ": unknown key '" + path + "'";
    }
    const std::string err = it->second->read(child);
    if (!err.empty()) return file + ": key '" + path + "' " + err;
  }
  return {};
}

}  // namespace

NavdConfig default_config() { return NavdConfig{}; }

rt::Result<NavdConfig> load_config(const std::string& path) {
  NavdConfig c;
  c.file = path;
  auto fs = open_yaml(path, "configuration file");
  if (!fs) return fs.error();
  const cv::FileNode root = (*fs)->root();
  if (!root.isMap()) return rt::make_error(path + ": top level must be a map of keys");
  std::vector<Key> keys = schema(c);
  std::map<std::string, Key*> by_path;
  for (auto& k : keys) by_path[k.path] = &k;
  const std::string err = walk(root, "", by_path, path);
  if (!err.empty()) return rt::make_error(err);
  return c;
}

}  // namespace pipeline
