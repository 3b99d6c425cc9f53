navd_test(test_rt test_ring.cpp test_latest_value.cpp test_frame_pool.cpp test_periodic_loop.cpp
  test_supervisor.cpp test_rt_log.cpp test_thread_policy.cpp)
target_link_libraries(test_rt PRIVATE navd_rt)
target_include_directories(test_rt PRIVATE ${PROJECT_SOURCE_DIR}/tests/common)

# The ring's static_assert is proven by compiling a type it must refuse.
add_test(NAME test_rt_ring_refuses_throwing_destructor
  COMMAND ${CMAKE_CXX_COMPILER} -std=c++20 -fsyntax-only -I${PROJECT_SOURCE_DIR}/rt/include
          ${CMAKE_CURRENT_SOURCE_DIR}/ring_throwing_destructor.cpp)
set_tests_properties(test_rt_ring_refuses_throwing_destructor PROPERTIES
  PASS_REGULAR_EXPRESSION "T must be nothrow-destructible")
