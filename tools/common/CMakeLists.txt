# Shared by the tools: command-line parsing (CLI11) and child processes.
find_package(CLI11 REQUIRED GLOBAL)
add_library(navd_cli STATIC cli.cpp child_process.cpp)
target_include_directories(navd_cli PUBLIC .)
target_link_libraries(navd_cli PUBLIC CLI11::CLI11)
