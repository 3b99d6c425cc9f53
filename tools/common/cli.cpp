// real_in, whole_in and parse: see cli.hpp.
#include "cli.hpp"

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>

namespace tools {

namespace {

// The whole of the value must parse as a `kind` (parse sets end and errno as
// strtod does); the comparison is written so that NaN fails it.
template <typename T, typename Parse>
CLI::Validator number_in(T lo, T hi, const std::string& range, const std::string& kind, Parse parse) {
  return CLI::Validator(
      [=](std::string& value) -> std::string {
        char* end = nullptr;
        errno = 0;
        const T v = parse(value.c_str(), &end);
        if (value.empty() || *end != '\0') return "'" + value + "' is not " + kind;
        if (errno == ERANGE || !(v >= lo && v <= hi)) return "'" + value + "' is not in " + range;
        return {};
      },
      "in " + range);
}

}  // namespace

CLI::Validator real_in(double lo, double hi) {
  return number_in(lo, hi, "[" + CLI::detail::to_string(lo) + ", " + CLI::detail::to_string(hi) + "]", "a number",
                   [](const char* s, char** end) { return std::strtod(s, end); });
}

CLI::Validator whole_in(long long lo, long long hi) {
  return number_in(lo, hi, "[" + std::to_string(lo) + ", " + std::to_string(hi) + "]", "a whole number",
                   [](const char* s, char** end) { return std::strtoll(s, end, 10); });
}

namespace {

const CLI::Validator kNotAFlag(
    [](std::string& value) -> std::string {
      if (value.rfind("--", 0) == 0) return "needs a value, got the flag '" + value + "'";
      return {};
    },
    "");

void refuse_flags_as_values(CLI::App& app) {
  for (CLI::Option* opt : app.get_options())
    if (opt->get_items_expected_max() > 0) opt->check(kNotAFlag);
  for (CLI::App* sub : app.get_subcommands([](CLI::App*) { return true; })) refuse_flags_as_values(*sub);
}

}  // namespace

std::optional<int> parse(CLI::App& app, int argc, char** argv) {
  refuse_flags_as_values(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp&) {
    std::fputs(app.help().c_str(), stdout);  // the chosen subcommand's, if any
    return 0;
  } catch (const CLI::ParseError& e) {
    std::string who = app.get_name();
    for (const CLI::App* sub = &app; !sub->get_subcommands().empty();) {
      sub = sub->get_subcommands().front();
      who += " " + sub->get_name();
    }
    std::fprintf(stderr, "%s: %s (see %s --help)\n", who.c_str(), e.what(), who.c_str());
    return 2;
  }
  return std::nullopt;
}

}  // namespace tools
