# Shared by the tools: command-line flag parsing, child processes.
add_library(navd_cli STATIC cli_args.cpp child_process.cpp)
target_include_directories(navd_cli PUBLIC .)
