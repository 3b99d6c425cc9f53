// navmap teach --confirm FILE: see confirm_file.hpp.
#include "confirm_file.hpp"

#include <algorithm>
#include <charconv>
#include <limits>
#include <sstream>

namespace navmap {

Decision* Decisions::take(const std::string& frame, uint32_t candidate) {
  const auto it = std::find_if(lines.begin(), lines.end(),
                               [&](const Decision& d) { return d.frame == frame && d.candidate == candidate; });
  if (it == lines.end()) return nullptr;
  it->used = true;
  return &*it;
}

std::string read_decisions(std::istream& in, const std::string& path,
                           const std::function<bool(const std::string&)>& is_frame, Decisions& out) {
  out.path = path;
  out.lines.clear();
  std::string text;
  for (int n = 1; std::getline(in, text); ++n) {
    const std::string where = path + ": line " + std::to_string(n) + ": ";
    if (const auto hash = text.find('#'); hash != std::string::npos) text.erase(hash);
    std::istringstream words(text);
    std::vector<std::string> w;
    for (std::string s; words >> s;) w.push_back(s);
    if (w.empty()) continue;
    if (w[0] != "accept" && w[0] != "reject")
      return where + "'" + w[0] + "' is not a decision: a line is 'accept FRAME KEY_SCENE' or 'reject FRAME KEY_SCENE'";
    if (w.size() != 3)
      return where + w[0] + " takes the proposed key scene's image and the key scene it looks like, got " +
             std::to_string(w.size() - 1) + " word" + (w.size() == 2 ? "" : "s");
    Decision d;
    d.accept = w[0] == "accept";
    d.frame = w[1];
    d.line = n;
    if (!is_frame(d.frame)) return where + "'" + d.frame + "' is not an image of the recording";
    uint64_t id = 0;
    const char* end = w[2].data() + w[2].size();
    const auto [at, ec] = std::from_chars(w[2].data(), end, id);
    if (ec != std::errc() || at != end || id == 0 || id > std::numeric_limits<uint32_t>::max())
      return where + "'" + w[2] + "' is not a key scene id (a whole number from 1)";
    d.candidate = static_cast<uint32_t>(id);
    for (const Decision& e : out.lines)
      if (e.frame == d.frame && e.candidate == d.candidate)
        return where + d.frame + " with key scene " + w[2] + " was decided already on line " + std::to_string(e.line);
    out.lines.push_back(std::move(d));
  }
  if (in.bad()) return path + ": cannot be read";
  return {};
}

std::string decision_line(bool accept, const std::string& frame, uint32_t candidate, const std::string& note) {
  std::string line = accept ? "accept " : "reject ";
  line += frame;
  line += ' ';
  line += std::to_string(candidate);
  if (!note.empty()) {
    line += "  # ";
    line += note;
  }
  return line;
}

}  // namespace navmap
