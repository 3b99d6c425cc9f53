# tools: navbench (benchmarks); navctl, nomad-sim and navmap join as they are built.
# JSON in the tools and tests (never in navd's real-time paths): nlohmann;
# GLOBAL, as the tests use it too.
find_package(nlohmann_json 3 REQUIRED GLOBAL)
add_subdirectory(common)
add_subdirectory(nomad-sim)
add_subdirectory(navmap)
add_subdirectory(navctl)
if(NAVD_BUILD_BENCH)
  add_subdirectory(navbench)
endif()
