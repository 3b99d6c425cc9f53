# tools: navbench (benchmarks); navctl, nomad-sim and navmap join as they are built.
if(NAVD_BUILD_BENCH)
  add_subdirectory(navbench)
endif()
