// navmap teach: offline teaching over a recorded sequence (CONTRACTS.md,
// "Recorded sequences") through the same Teacher, map builder and journal as
// navd. Standard output carries one line per key scene as it becomes durable,
// `durable <key scene id>`, flushed at once (a crash test reads them); the
// progress bar, messages and each proposed convergence (as a line of
// confirm_file.hpp's form, with what was decided) go to standard error.
#pragma once

#include <CLI/CLI.hpp>

#include <optional>
#include <string>
#include <vector>

namespace navmap {

struct TeachOptions {
  std::string sequence;  // the recording's directory
  std::string camera;    // calibration YAML
  std::string out;       // the map file: created, or continued when it exists
  // The oracle: the operator's decisions from a file (confirm_file.hpp), or
  // with nobody to ask, never merge, merge every proposal, or merge from a
  // score (teach.auto_confirm_score). Not given: asked on the terminal when
  // standard input is one, else never.
  std::vector<std::string> confirm;
  bool quiet = false;  // no progress bar
};

// Adds the `teach` subcommand to `app`, filling `options`.
CLI::App* add_teach_command(CLI::App& app, TeachOptions& options);

// Runs it: 0 when the map was taught and closed, 1 with a one-line reason on
// standard error otherwise.
int teach(const TeachOptions& options);

}  // namespace navmap
