# tools: navbench (benchmarks); navctl, nomad-sim and navmap join as they are built.
add_subdirectory(common)
add_subdirectory(nomad-sim)
add_subdirectory(navmap)
if(NAVD_BUILD_BENCH)
  add_subdirectory(navbench)
endif()
