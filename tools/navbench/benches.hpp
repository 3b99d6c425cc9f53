// The navbench subcommands; each prints one Report and returns an exit code.
#pragma once

#include <cstdio>

#include "cli_args.hpp"
#include "report.hpp"

namespace navbench {

using tools::Args;

int bench_ring(const Args& args, bool json);
int bench_loop(const Args& args, bool json);
int bench_link(const Args& args, bool json);
int bench_render(const Args& args, bool json);
int bench_rect(const Args& args, bool json);
int bench_track(const Args& args, bool json);

}  // namespace navbench
