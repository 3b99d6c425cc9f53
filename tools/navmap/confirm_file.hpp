// The operator's answers to the builder's proposals for `navmap teach
// --confirm FILE`: offline nobody stands at the robot to say yes or no when
// teaching meets a scene that looks familiar, and no score threshold tells
// a true convergence from a look-alike, so the operator decides from the
// pictures and writes it down. One decision a line:
//     accept frame_000771.pgm 4    # the key scene taught from that image is key scene 4 again
//     reject frame_000602.pgm 118
// naming the image of the recording the proposed key scene was taught from
// and the key scene it was proposed to equal (its id, as `navmap info` and
// the contact sheet show it). `#` starts a comment; blank lines are skipped.
// navmap teach prints every proposal in this form, so a run without the file
// lists the lines to choose from.
#pragma once

#include <cstdint>
#include <functional>
#include <istream>
#include <optional>
#include <string>
#include <vector>

namespace navmap {

struct Decision {
  bool accept = false;
  std::string frame;       // the proposed key scene's image in the recording
  uint32_t candidate = 0;  // the key scene it would converge with
  int line = 0;            // in the file, for messages
  bool used = false;       // a proposal of teaching met it
};

struct Decisions {
  std::string path;
  std::vector<Decision> lines;
  // The decision about the key scene taught from `frame` proposed to equal
  // `candidate`, marked used; null when the file says nothing about it.
  Decision* take(const std::string& frame, uint32_t candidate);
};

// Reads `in` (the file `path`). `is_frame` says whether a name is an image
// of the recording. Empty on success; otherwise the first error,
// "PATH: line N: what was wrong".
std::string read_decisions(std::istream& in, const std::string& path,
                           const std::function<bool(const std::string&)>& is_frame, Decisions& out);

// A proposal as a line of the file, with what the operator needs to judge it
// after the `#`.
std::string decision_line(bool accept, const std::string& frame, uint32_t candidate, const std::string& note);

}  // namespace navmap
