// The control protocol's parser and reply builder: see control_protocol.hpp
// and pipeline/CONTROL.md. Every nlohmann call that can throw sits inside one
// try block per entry point; a failure becomes a reason, never an exception.
#include "pipeline/control_protocol.hpp"

#include <cmath>
#include <limits>
#include <vector>

namespace pipeline::control {

namespace {

using json = nlohmann::json;

struct CommandSpec {
  Command command;
  const char* name;
  // Fields besides "cmd" and "id": the numbers drive needs, the verb, the name.
  bool numbers;
  Action action_a, action_b;  // none: no "action" field
  const char* name_field;     // nullptr: no name field
};

constexpr CommandSpec kCommands[] = {
    {Command::status, "status", false, Action::none, Action::none, nullptr},
    {Command::drive, "drive", true, Action::none, Action::none, nullptr},
    {Command::teach, "teach", false, Action::start, Action::stop, nullptr},
    {Command::mark, "mark", false, Action::none, Action::none, "name"},
    {Command::junction, "junction", false, Action::accept, Action::reject, nullptr},
    {Command::repeat, "repeat", false, Action::none, Action::none, "to"},
    {Command::stop, "stop", false, Action::none, Action::none, nullptr},
    {Command::clear, "clear", false, Action::none, Action::none, nullptr},
    {Command::where, "where", false, Action::none, Action::none, nullptr},
    {Command::maps, "maps", false, Action::none, Action::none, nullptr},
};

constexpr const char* kDriveFields[] = {"trans", "steer", "turret"};

const CommandSpec& spec_of(Command c) {
  for (const CommandSpec& s : kCommands)
    if (s.command == c) return s;
  return kCommands[0];
}

// Text from the client, made safe to quote in a one-line reason.
std::string shown(std::string_view s) {
  constexpr std::size_t kShown = 32;
  std::string out = "'";
  for (std::size_t i = 0; i < s.size() && i < kShown; ++i) {
    const unsigned char c = static_cast<unsigned char>(s[i]);
    out += (c >= 0x20 && c < 0x7f) ? static_cast<char>(c) : '?';
  }
  if (s.size() > kShown) out += "...";
  return out + "'";
}

const char* type_word(const json& v) {
  switch (v.type()) {
    case json::value_t::null: return "null";
    case json::value_t::boolean: return "a boolean";
    case json::value_t::string: return "a string";
    case json::value_t::array: return "an array";
    case json::value_t::object: return "an object";
    case json::value_t::number_float: return "a fractional number";
    default: return "a number";
  }
}

// nlohmann's parse errors read "[json.exception.parse_error.101] parse error
// at line 1, column 7: syntax error while parsing value - invalid literal;
// last read: '...'": keep the byte and the middle, drop the echo of the input.
std::string parse_error_reason(const json::parse_error& e) {
  std::string what = e.what();
  const auto colon = what.find(": ");
  if (colon != std::string::npos) what.erase(0, colon + 2);
  const auto echo = what.find("; last read");
  if (echo != std::string::npos) what.erase(echo);
  return "malformed JSON at byte " + std::to_string(e.byte) + ": " + what;
}

std::string parse_id(const json& v, RequestId& id) {
  if (v.is_number_integer()) {
    if (v.is_number_unsigned() && v.get<uint64_t>() > static_cast<uint64_t>(std::numeric_limits<int64_t>::max()))
      return "field 'id' is out of range (at most 2^63-1)";
    id.kind = RequestId::Kind::number;
    id.number = v.get<int64_t>();
    return {};
  }
  if (v.is_string()) {
    const auto& s = v.get_ref<const std::string&>();
    if (s.empty() || s.size() > kMaxNameBytes)
      return "field 'id' must be 1 to " + std::to_string(kMaxNameBytes) + " bytes long";
    for (const unsigned char c : s)
      if (c < 0x20 || c == 0x7f) return "field 'id' contains a control character";
    id.kind = RequestId::Kind::text;
    id.text.assign(s);
    return {};
  }
  return std::string("field 'id' must be an integer or a string, not ") + type_word(v);
}

std::string parse_fields(const json& obj, const CommandSpec& spec, ControlRequest& r) {
  for (const auto& [key, value] : obj.items()) {
    if (key == "cmd" || key == "id") continue;
    bool known = key == "action" ? spec.action_a != Action::none
                                 : spec.name_field != nullptr && key == spec.name_field;
    for (const char* f : kDriveFields) known = known || (spec.numbers && key == f);
    if (!known) return std::string(spec.name) + " takes no field " + shown(key);
  }
  if (spec.numbers) {
    double* targets[] = {&r.trans, &r.steer, &r.turret};
    for (int i = 0; i < 3; ++i) {
      const char* f = kDriveFields[i];
      const auto it = obj.find(f);
      if (it == obj.end()) return std::string("missing field '") + f + "' (drive needs trans, steer and turret)";
      if (!it->is_number()) return std::string("field '") + f + "' must be a number, not " + type_word(*it);
      const double d = it->get<double>();
      // The parser refuses overflowing literals already; the struct promises
      // finite numbers whatever the JSON library does with them.
      if (!std::isfinite(d)) return std::string("field '") + f + "' must be finite";
      *targets[i] = d;
    }
  }
  if (spec.action_a != Action::none) {
    const std::string choices =
        std::string(action_name(spec.action_a)) + " or " + action_name(spec.action_b);
    const auto it = obj.find("action");
    if (it == obj.end()) return std::string("missing field 'action' (") + spec.name + " needs " + choices + ")";
    if (!it->is_string()) return std::string("field 'action' must be a string, not ") + type_word(*it);
    const auto& a = it->get_ref<const std::string&>();
    if (a == action_name(spec.action_a)) {
      r.action = spec.action_a;
    } else if (a == action_name(spec.action_b)) {
      r.action = spec.action_b;
    } else {
      return std::string("field 'action' of ") + spec.name + " must be " + choices + ", not " + shown(a);
    }
  }
  if (spec.name_field != nullptr) {
    const auto it = obj.find(spec.name_field);
    if (it != obj.end()) {
      if (!it->is_string())
        return std::string("field '") + spec.name_field + "' must be a string, not " + type_word(*it);
      const auto& n = it->get_ref<const std::string&>();
      const std::string bad = check_name(n);
      if (!bad.empty()) return std::string("field '") + spec.name_field + "' " + bad;
      r.name.assign(n);
    }
  }
  return {};
}

ParseResult parse_checked(std::string_view line) {
  ParseResult out;
  if (line.size() > kMaxLineBytes) {
    out.error = "request line longer than " + std::to_string(kMaxLineBytes) + " bytes";
    return out;
  }
  // nlohmann keeps the last of repeated keys; a request that says two things
  // is refused instead. Only the top level's keys are collected.
  std::vector<std::string> keys;
  std::string duplicate;
  const json::parser_callback_t note_keys = [&](int depth, json::parse_event_t event, json& parsed) {
    if (event == json::parse_event_t::key && depth == 1) {
      const auto& k = parsed.get_ref<const std::string&>();
      for (const auto& seen : keys)
        if (seen == k && duplicate.empty()) duplicate = k;
      keys.push_back(k);
    }
    return true;
  };
  json obj;
  try {
    obj = json::parse(line.begin(), line.end(), note_keys);
  } catch (const json::parse_error& e) {
    out.error = parse_error_reason(e);
    return out;
  } catch (const json::out_of_range&) {
    // A literal beyond double's range, such as 1e999: JSON has no other way
    // to say infinity.
    out.error = "malformed JSON: a number is out of range (not finite as a double)";
    return out;
  }
  if (!obj.is_object()) {
    out.error = std::string("request must be a JSON object, not ") + type_word(obj);
    return out;
  }
  ControlRequest& r = out.request;
  if (const auto it = obj.find("id"); it != obj.end()) {
    out.error = parse_id(*it, r.id);
    if (!out.error.empty()) return out;
  }
  if (!duplicate.empty()) {
    out.error = "field " + shown(duplicate) + " given twice";
    return out;
  }
  const auto cmd = obj.find("cmd");
  if (cmd == obj.end()) {
    out.error = "missing field 'cmd'";
    return out;
  }
  if (!cmd->is_string()) {
    out.error = std::string("field 'cmd' must be a string, not ") + type_word(*cmd);
    return out;
  }
  const auto& name = cmd->get_ref<const std::string&>();
  const CommandSpec* spec = nullptr;
  for (const CommandSpec& s : kCommands)
    if (name == s.name) spec = &s;
  if (spec == nullptr) {
    out.error = "unknown command " + shown(name) +
                " (commands: status, drive, teach, mark, junction, repeat, stop, clear, where, maps)";
    return out;
  }
  r.command = spec->command;
  out.error = parse_fields(obj, *spec, r);
  return out;
}

}  // namespace

const char* command_name(Command c) { return spec_of(c).name; }

const char* action_name(Action a) {
  switch (a) {
    case Action::start: return "start";
    case Action::stop: return "stop";
    case Action::accept: return "accept";
    case Action::reject: return "reject";
    case Action::none: break;
  }
  return "none";
}

const char* state_name(OperatorState s) {
  switch (s) {
    case OperatorState::idle: return "idle";
    case OperatorState::teach: return "teach";
    case OperatorState::repeat: return "repeat";
    case OperatorState::blocked: return "blocked";
    case OperatorState::fault: return "fault";
  }
  return "fault";
}

std::string check_name(std::string_view name) {
  if (name.empty()) return "is empty";
  if (name.size() > kMaxNameBytes)
    return "is " + std::to_string(name.size()) + " bytes long (at most " + std::to_string(kMaxNameBytes) + ")";
  const auto alnum = [](unsigned char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9');
  };
  if (!alnum(static_cast<unsigned char>(name[0]))) return "must start with a letter or a digit";
  for (std::size_t i = 0; i < name.size(); ++i) {
    const unsigned char c = static_cast<unsigned char>(name[i]);
    if (!alnum(c) && c != '-' && c != '_' && c != '.')
      return "has a bad character at byte " + std::to_string(i) + " (allowed: letters, digits, - _ .)";
  }
  return {};
}

ParseResult parse_request(std::string_view line) noexcept {
  try {
    return parse_checked(line);
  } catch (const std::exception& e) {
    ParseResult out;
    out.error = std::string("request not understood: ") + e.what();
    return out;
  } catch (...) {
    ParseResult out;
    out.error = "request not understood";
    return out;
  }
}

std::string request_line(const ControlRequest& r) {
  const CommandSpec& spec = spec_of(r.command);
  Reply j;
  j["cmd"] = spec.name;
  if (spec.numbers) {
    j["trans"] = r.trans;
    j["steer"] = r.steer;
    j["turret"] = r.turret;
  }
  if (spec.action_a != Action::none) j["action"] = action_name(r.action);
  if (spec.name_field != nullptr && !r.name.empty()) j[spec.name_field] = std::string(r.name.view());
  if (r.id.kind == RequestId::Kind::number) j["id"] = r.id.number;
  if (r.id.kind == RequestId::Kind::text) j["id"] = std::string(r.id.text.view());
  return j.dump() + "\n";
}

Reply ok_reply() { return Reply{{"ok", true}}; }

Reply refusal(std::string_view reason) {
  std::string one_line(reason);
  for (char& c : one_line)
    if (c == '\n' || c == '\r') c = ' ';
  return Reply{{"ok", false}, {"error", std::move(one_line)}};
}

Reply status_reply(const StatusReport& s) {
  const auto text_or_null = [](const std::string& t) { return t.empty() ? Reply(nullptr) : Reply(t); };
  Reply j = ok_reply();
  j["state"] = state_name(s.state);
  j["map"] = text_or_null(s.map);
  j["key_scenes"] = s.key_scenes;
  j["place"] = text_or_null(s.place);
  j["goal"] = text_or_null(s.goal);
  j["link_up"] = s.link_up;
  j["camera_ok"] = s.camera_ok;
  j["fault"] = text_or_null(s.fault);
  j["link_quality"] = s.link_quality;
  return j;
}

std::string reply_line(Reply reply, const RequestId& id) noexcept {
  try {
    const auto ok = reply.is_object() ? reply.find("ok") : reply.end();
    if (ok == reply.end() || !ok->is_boolean()) {
      reply = refusal("internal error: navd built a reply without a boolean \"ok\"");
    } else if (!ok->get<bool>()) {
      const auto err = reply.find("error");
      if (err == reply.end() || !err->is_string()) reply = refusal("internal error: navd refused without a reason");
    }
    if (id.kind == RequestId::Kind::number) reply["id"] = id.number;
    if (id.kind == RequestId::Kind::text) reply["id"] = std::string(id.text.view());
    return reply.dump(-1, ' ', false, Reply::error_handler_t::replace) + "\n";
  } catch (...) {
    return "{\"ok\":false,\"error\":\"internal error: reply could not be built\"}\n";
  }
}

}  // namespace pipeline::control
