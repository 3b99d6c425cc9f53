// Schema-driven configuration reader: see pipeline/config.hpp. Each key is a
// row (path, kind, bounds, destination); the file is walked once so unknown
// keys are found too.
#include "pipeline/config.hpp"

#include "pipeline/yaml_file.hpp"

#include <opencv2/core.hpp>

#include <cassert>
#include <cmath>
#include <functional>
#include <iterator>
#include <map>
#include <set>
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

std::string fmt(double v) { return cv::format("%g", v); }

// A key or axis code: a number, a name from fio::input_code_from_name
// (KEY_SPACE, BTN_TL for keys; ABS_Y for axes), or none (-1: not mapped).
Key code_key(std::string path, int* dst, bool axis) {
  return {std::move(path), [dst, axis](const cv::FileNode& n) -> std::string {
            const int max = axis ? ABS_MAX : KEY_MAX;
            const char* names = axis ? "an ABS_ name" : "a KEY_ or BTN_ name";
            if (n.isInt()) {
              const int v = n;
              if (v < -1 || v > max)
                return "must be a code in [0, " + std::to_string(max) + "], " + names + " or none, got " +
                       std::to_string(v);
              *dst = v;
              return {};
            }
            if (!n.isString()) return std::string("must be a code, ") + names + " or none, got " + type_name(n);
            const std::string v = n;
            if (v == "none") return *dst = -1, std::string{};
            const bool right_kind = axis ? v.rfind("ABS_", 0) == 0 : v.rfind("KEY_", 0) == 0 || v.rfind("BTN_", 0) == 0;
            const int code = fio::input_code_from_name(v);
            if (!right_kind || code < 0)
              return "must be a code, " + std::string(names) + " or none; '" + v +
                     "' is not one navd knows (give the number evtest shows)";
            *dst = code;
            return {};
          }};
}

void input_keys(std::vector<Key>& k, InputConfig& in) {
  k.push_back(string_key("input.device", &in.device));
  k.push_back(string_key("input.gamepad", &in.gamepad));
  fio::InputMap& m = in.map;
  k.push_back(code_key("input.keys.teach", &m.teach, false));
  k.push_back(code_key("input.keys.mark", &m.mark, false));
  k.push_back(code_key("input.keys.repeat", &m.repeat, false));
  k.push_back(code_key("input.keys.stop", &m.stop, false));
  k.push_back(code_key("input.keys.deadman", &m.deadman, false));
  const struct {
    const char* name;
    fio::AxisMap* axis;
    double max_scale;  // the robot's own limits (robot.max_*)
  } axes[] = {{"trans", &m.trans, 0.6}, {"steer", &m.steer, 1.6}, {"turret", &m.turret, 1.6}};
  for (const auto& a : axes) {
    const std::string base = std::string("input.axes.") + a.name;
    k.push_back(code_key(base + ".code", &a.axis->code, true));
    k.push_back(real_key(base + ".scale", &a.axis->scale, -a.max_scale, a.max_scale));
    k.push_back(real_key(base + ".deadzone", &a.axis->deadzone, 0.0, 0.9));
    k.push_back(int_key(base + ".min", &a.axis->min, -1000000, 1000000));
    k.push_back(int_key(base + ".max", &a.axis->max, -1000000, 1000000));
  }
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
  k.push_back(int_key("camera.cpu", &c.camera.cpu, -1, 1023));
  k.push_back(int_key("camera.fifo_priority", &c.camera.fifo_priority, 0, 99));
  k.push_back(string_key("camera.calibration", &c.camera.calibration));
  k.push_back(string_key("map.file", &c.map.file));
  k.push_back(int_key("teach.appear_frames", &c.teach.appear_frames, 1, 100));
  k.push_back(int_key("teach.disappear_frames", &c.teach.disappear_frames, 1, 100));
  k.push_back({"teach.auto_confirm_score", [&c](const cv::FileNode& n) -> std::string {
                 if (n.isString() && static_cast<std::string>(n) == "off") return c.teach.auto_confirm_score = -1, std::string{};
                 if (!n.isReal() && !n.isInt()) return "must be a score in [0, 1] or off, got " + type_name(n);
                 const double v = n;
                 if (!std::isfinite(v) || v < 0 || v > 1) return "must be a score in [0, 1] or off, got " + fmt(v);
                 c.teach.auto_confirm_score = v;
                 return {};
               }});
  k.push_back(bool_key("search.colour_rectangles", &c.search.colour_rectangles));
  k.push_back(real_key("repeat.max_off_trail_m", &c.repeat.max_off_trail_m, 0.0, 5.0));
  k.push_back(real_key("repeat.refind_max_apart_m", &c.repeat.refind_max_apart_m, 0.1, 10.0));
  // At least 30 s: a goal's final phase may stand within the still bounds
  // through the Repeater's 25 s settle before it is judged at the loose
  // tolerance, and that goal is to be accepted, not stopped.
  k.push_back(real_key("repeat.no_progress_s", &c.repeat.no_progress_s, 30.0, 600.0));
  loop_keys(k, "tracking", c.tracking);
  loop_keys(k, "predictor", c.predictor);
  loop_keys(k, "servo", c.servo);
  fio::DriverConfig& link = c.robot.link;
  k.push_back(string_key("robot.port", &c.robot.port));
  k.push_back({"robot.baud", [&link](const cv::FileNode& n) -> std::string {
                 if (!n.isInt()) return "must be an integer, got " + type_name(n);
                 const int b = n;
                 if (b != 4800 && b != 9600 && b != 19200 && b != 38400)
                   return "must be 4800, 9600, 19200 or 38400, got " + std::to_string(b);
                 link.baud = b;
                 return {};
               }});
  // Whole seconds: conf_tm has no fractions, and 0 would switch the robot's
  // own motion timeout off.
  k.push_back({"robot.motion_timeout_s", [&link](const cv::FileNode& n) -> std::string {
                 const double v = n.isInt() || n.isReal() ? static_cast<double>(n) : std::nan("");
                 if (!std::isfinite(v) || v != std::floor(v))
                   return "must be a whole number of seconds (conf_tm has no fractions), got " + type_name(n) +
                          (n.isReal() ? " " + cv::format("%g", v) : "");
                 if (v < 1 || v > 255)
                   return "must be in [1, 255] seconds (0 would switch the robot's own timeout off), got " +
                          cv::format("%g", v);
                 link.motion_timeout_s = static_cast<int>(v);
                 return {};
               }});
  k.push_back(real_key("robot.max_trans_mps", &link.max_trans_mps, 0.0, 0.6));
  k.push_back(real_key("robot.max_steer_radps", &link.max_steer_radps, 0.0, 1.6));
  k.push_back(real_key("robot.max_turret_radps", &link.max_turret_radps, 0.0, 1.6));
  k.push_back(real_key("robot.max_trans_accel", &link.max_trans_accel, 0.05, 2.0));
  k.push_back(real_key("robot.max_steer_accel", &link.max_steer_accel, 0.05, 6.0));
  k.push_back(real_key("robot.max_turret_accel", &link.max_turret_accel, 0.05, 6.0));
  k.push_back(int_key("robot.reply_timeout_ms", &link.reply_timeout_ms, 10, 1000));
  k.push_back(real_key("robot.command_stale_s", &c.robot.command_stale_s, 0.01, 10.0));
  k.push_back(real_key("robot.link_lost_s", &c.robot.link_lost_s, 0.05, 10.0));
  k.push_back(bool_key("robot.sonar_hold", &c.robot.sonar_hold));
  k.push_back(real_key("robot.obstacle_margin_m", &c.robot.obstacle_margin_m, 0.05, 3.0));
  k.push_back(real_key("robot.obstacle_clear_s", &c.robot.obstacle_clear_s, 0.0, 30.0));
  k.push_back(string_key("control.socket", &c.control_socket));
  k.push_back(choice_key("log.level", &c.log_level, {"debug", "info", "warn", "error"}));
  k.push_back(bool_key("lock_memory", &c.lock_memory));
  input_keys(k, c.input);
  return k;
}

bool is_section(const std::string& path, const std::map<std::string, Key*>& by_path) {
  const auto it = by_path.lower_bound(path + ".");
  return it != by_path.end() && it->first.rfind(path + ".", 0) == 0;
}

// Walks the file's maps, checking every leaf against the schema; `given`
// collects the keys the file sets, for the defaults that depend on others.
std::string walk(const cv::FileNode& node, const std::string& prefix, const std::map<std::string, Key*>& by_path,
                 const std::string& file, std::set<std::string>& given) {
  for (const std::string& name : node.keys()) {
    const std::string path = prefix.empty() ? name : prefix + "." + name;
    const cv::FileNode child = node[name];
    auto it = by_path.find(path);
    if (it == by_path.end()) {
      const bool section = is_section(path, by_path);
      if (child.isMap() && section) {
        const std::string err = walk(child, path, by_path, file, given);
        if (!err.empty()) return err;
        continue;
      }
      if (section) return file + ": key '" + path + "' must be a section of keys, got " + type_name(child);
      return file + ": unknown key '" + path + "'";
    }
    const std::string err = it->second->read(child);
    if (!err.empty()) return file + ": key '" + path + "' " + err;
    given.insert(path);
  }
  return {};
}

// One device read twice would double every press; one code for two actions
// would make STOP do something else too.
std::string check_input(const NavdConfig& c) {
  const InputConfig& in = c.input;
  const std::string& f = c.file;
  for (const auto& [key, path] : {std::pair{"input.device", &in.device}, std::pair{"input.gamepad", &in.gamepad}})
    if (!path->empty() && (*path)[0] != '/')
      return f + ": key '" + key + "' must be an absolute path such as /dev/input/by-id/..., got '" + *path + "'";
  if (!in.device.empty() && in.device == in.gamepad)
    return f + ": key 'input.gamepad' names the same device as key 'input.device' (" + in.device +
           "); give it once: every device is read through the whole key map";
  const fio::InputMap& m = in.map;
  const std::pair<const char*, int> keys[] = {{"input.keys.teach", m.teach},
                                              {"input.keys.mark", m.mark},
                                              {"input.keys.repeat", m.repeat},
                                              {"input.keys.stop", m.stop},
                                              {"input.keys.deadman", m.deadman}};
  for (std::size_t i = 0; i < std::size(keys); ++i)
    for (std::size_t j = i + 1; j < std::size(keys); ++j)
      if (keys[i].second >= 0 && keys[i].second == keys[j].second)
        return f + ": key '" + keys[j].first + "' has the same code (" + std::to_string(keys[j].second) +
               ") as key '" + keys[i].first + "'";
  const std::pair<const char*, const fio::AxisMap*> axes[] = {
      {"input.axes.trans", &m.trans}, {"input.axes.steer", &m.steer}, {"input.axes.turret", &m.turret}};
  for (std::size_t i = 0; i < std::size(axes); ++i) {
    const fio::AxisMap& a = *axes[i].second;
    const std::string base = axes[i].first;
    if (a.min >= a.max)
      return f + ": key '" + base + ".min' (" + std::to_string(a.min) + ") must be below key '" + base + ".max' (" +
             std::to_string(a.max) + ")";
    for (std::size_t j = i + 1; j < std::size(axes); ++j)
      if (a.code >= 0 && a.code == axes[j].second->code)
        return f + ": key '" + std::string(axes[j].first) + ".code' has the same axis (" + std::to_string(a.code) +
               ") as key '" + base + ".code'";
  }
  return {};
}

// Fills the defaults that follow from other keys, then refuses combinations
// that are unsafe even though each key is in range; both keys are named.
std::string finish(NavdConfig& c, const std::set<std::string>& given) {
  RobotConfig& r = c.robot;
  r.link.mask.sonar = r.sonar_hold ? 0xffff : 0;
  const double wire_s = fio::exchange_wire_seconds(r.link);
  if (!given.count("robot.reply_timeout_ms")) r.link.reply_timeout_ms = reply_timeout_for(r.link);
  if (!given.count("servo.rate_hz")) c.servo.rate_hz = servo_rate_for(r.link);
  const std::string& f = c.file;
  const double period_s = 1.0 / c.servo.rate_hz;
  if (wire_s > 0.8 * period_s)
    return f + ": key 'servo.rate_hz' (" + fmt(c.servo.rate_hz) + " Hz) is too fast for key 'robot.baud' (" +
           std::to_string(r.link.baud) + "): one exchange takes " + fmt(std::round(wire_s * 1e4) / 10) +
           " ms of the " + fmt(std::round(period_s * 1e4) / 10) + " ms period" +
           (r.sonar_hold ? " with the sonars in the state packet (key 'robot.sonar_hold')" : "");
  if (r.link.reply_timeout_ms < wire_s * 1000)
    return f + ": key 'robot.reply_timeout_ms' (" + std::to_string(r.link.reply_timeout_ms) +
           " ms) is shorter than one exchange on the wire at key 'robot.baud' (" + fmt(std::round(wire_s * 1e4) / 10) +
           " ms)";
  const double timeout = r.link.motion_timeout_s;
  if (r.command_stale_s >= timeout)
    return f + ": key 'robot.command_stale_s' (" + fmt(r.command_stale_s) +
           " s) must be shorter than key 'robot.motion_timeout_s' (" + fmt(timeout) +
           " s): a stale command would keep the robot moving until the robot's own timeout";
  if (r.link_lost_s >= timeout)
    return f + ": key 'robot.link_lost_s' (" + fmt(r.link_lost_s) +
           " s) must be shorter than key 'robot.motion_timeout_s' (" + fmt(timeout) + " s)";
  if (r.link.reply_timeout_ms / 1000.0 >= r.link_lost_s)
    return f + ": key 'robot.reply_timeout_ms' (" + std::to_string(r.link.reply_timeout_ms) +
           " ms) must be shorter than key 'robot.link_lost_s' (" + fmt(r.link_lost_s) + " s)";
  return check_input(c);
}

}  // namespace

double servo_rate_for(const fio::DriverConfig& link) {
  const double wire_s = fio::exchange_wire_seconds(link);
  for (const double hz : {20.0, 15.0, 10.0})
    if (wire_s <= 0.65 / hz) return hz;
  return 5.0;
}

int reply_timeout_for(const fio::DriverConfig& link) {
  const double wire_ms = fio::exchange_wire_seconds(link) * 1000.0;
  return static_cast<int>(std::ceil(wire_ms + std::max(20.0, 0.3 * wire_ms)));
}

NavdConfig default_config() {
  NavdConfig c;
  const std::string err = finish(c, {});
  assert(err.empty());
  return c;
}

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
  std::set<std::string> given;
  std::string err = walk(root, "", by_path, path, given);
  if (err.empty()) err = finish(c, given);
  if (!err.empty()) return rt::make_error(err);
  return c;
}

}  // namespace pipeline
