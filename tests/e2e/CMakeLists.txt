navd_test(test_e2e test_navd.cpp test_navd_sim.cpp test_fault_policy.cpp)
target_link_libraries(test_e2e PRIVATE navd_testutil)
target_compile_definitions(test_e2e PRIVATE NAVD_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
