# Shared by the tools: command-line flag parsing.
add_library(navd_cli STATIC cli_args.cpp)
target_include_directories(navd_cli PUBLIC .)
