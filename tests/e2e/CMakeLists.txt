navd_test(test_e2e test_navd.cpp test_navd_sim.cpp)
target_link_libraries(test_e2e PRIVATE navd_testutil)
