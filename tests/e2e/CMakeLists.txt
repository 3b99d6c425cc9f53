navd_test(test_e2e test_navd.cpp test_navd_sim.cpp test_fault_policy.cpp test_operator.cpp)
target_link_libraries(test_e2e PRIVATE navd_testutil)
target_compile_definitions(test_e2e PRIVATE NAVD_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# The kill -9 test: navmap teach over a nomad-sim recording, killed 100 times; the map reopened in process.
target_sources(test_e2e PRIVATE test_teach_kill.cpp)
target_link_libraries(test_e2e PRIVATE navd_map_store)
add_dependencies(test_e2e navmap nomad-sim)
# Faults while navd teaches and repeats (nomad-sim --inject, truth-clock latencies, kill -9, a stalled thread).
target_sources(test_e2e PRIVATE test_repeat_faults.cpp)
