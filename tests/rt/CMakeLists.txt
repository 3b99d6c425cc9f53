navd_test(test_rt test_ring.cpp test_latest_value.cpp test_frame_pool.cpp test_periodic_loop.cpp
  test_supervisor.cpp test_rt_log.cpp)
target_link_libraries(test_rt PRIVATE navd_rt)
target_include_directories(test_rt PRIVATE ${PROJECT_SOURCE_DIR}/tests/common)
