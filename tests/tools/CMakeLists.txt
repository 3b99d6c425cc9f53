navd_test(test_tools test_nomad_sim.cpp)
target_link_libraries(test_tools PRIVATE navd_sim)
target_compile_definitions(test_tools PRIVATE NAVD_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
