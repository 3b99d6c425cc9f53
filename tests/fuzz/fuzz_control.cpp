// libFuzzer target: the control socket's request parser and line framer on
// arbitrary bytes (pipeline/CONTROL.md). Neither may throw or crash; a valid
// request must survive request_line and parse back equal; every reply line,
// whatever the request, must be one line of valid JSON. Built with
// -fno-sanitize-recover=all, so undefined behaviour aborts too.
#include <nlohmann/json.hpp>

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "pipeline/control_protocol.hpp"

namespace ctl = pipeline::control;

namespace {

void check_line(std::string_view line) {
  const ctl::ParseResult r = ctl::parse_request(line);
  if (r.ok()) {
    if (line.size() > ctl::kMaxLineBytes || r.request.name.size > ctl::kMaxNameBytes) __builtin_trap();
    const std::string again = ctl::request_line(r.request);
    if (again.empty() || again.back() != '\n') __builtin_trap();
    const ctl::ParseResult back = ctl::parse_request(std::string_view(again).substr(0, again.size() - 1));
    if (!back.ok() || !(back.request == r.request)) __builtin_trap();
  } else if (r.error.find('\n') != std::string::npos) {
    __builtin_trap();
  }
  const std::string reply = ctl::reply_line(r.ok() ? ctl::ok_reply() : ctl::refusal(r.error), r.request.id);
  if (reply.empty() || reply.back() != '\n' || reply.find('\n') != reply.size() - 1) __builtin_trap();
  if (!nlohmann::json::accept(std::string_view(reply).substr(0, reply.size() - 1))) __builtin_trap();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, std::size_t size) {
  const char* text = reinterpret_cast<const char*>(data);
  // The whole input as one line (it may hold newlines the framer would split on).
  check_line(std::string_view(text, size));
  // The same bytes as a stream, in chunks the input's own bytes choose.
  ctl::LineFramer framer;
  for (std::size_t pos = 0; pos < size;) {
    const std::size_t n = std::min<std::size_t>(1 + static_cast<unsigned char>(text[pos]) % 97, size - pos);
    framer.feed(
        text + pos, n,
        [](std::string_view line) {
          if (line.size() > ctl::kMaxLineBytes || line.find('\n') != std::string_view::npos) __builtin_trap();
          check_line(line);
        },
        [] {});
    pos += n;
  }
  return 0;
}
