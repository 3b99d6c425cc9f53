// The navbench subcommands. Each adds its flags to its CLI11 subcommand and
// returns how to run it once the command line is parsed; a run prints one
// Report and returns the exit code.
#pragma once

#include <cstdio>
#include <functional>
#include <memory>

#include "cli.hpp"
#include "report.hpp"

namespace navbench {

using Runner = std::function<int(bool json)>;

Runner add_ring(CLI::App& sub);
Runner add_loop(CLI::App& sub);
Runner add_link(CLI::App& sub);
Runner add_render(CLI::App& sub);
Runner add_rect(CLI::App& sub);
Runner add_track(CLI::App& sub);
Runner add_map(CLI::App& sub);
Runner add_predict(CLI::App& sub);
Runner add_repeat(CLI::App& sub);
Runner add_step(CLI::App& sub);

}  // namespace navbench
