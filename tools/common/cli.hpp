// Command-line parsing shared by every tool, on CLI11: checks CLI11 does not
// make by itself, and one way to report a bad command line (exit 2, a message
// naming the flag) or --help (exit 0).
#pragma once

#include <CLI/CLI.hpp>

#include <optional>

namespace tools {

// A finite real number in [lo, hi]. CLI::Range lets NaN through (every
// comparison with it is false) and CLI11 reads "inf" and "1e999" as infinity.
CLI::Validator real_in(double lo, double hi);
// A whole number in [lo, hi], with the same wording (CLI::Range checks the
// range before the conversion, so "abc" is "not in range").
CLI::Validator whole_in(long long lo, long long hi);

// Parses argv into app and its subcommands. Returns the exit code when the
// program should stop: 0 after printing --help, 2 after a bad command line.
// Every option that takes a value refuses a flag in its place: CLI11 alone
// takes the next argument whatever it is, so "--truth --baud 9600" would name
// the truth file "--baud".
std::optional<int> parse(CLI::App& app, int argc, char** argv);

}  // namespace tools
