# rt: real-time primitives with no robot knowledge.
add_library(navd_rt STATIC
  src/clock.cpp
  src/frame_pool.cpp
  src/heartbeat.cpp
  src/periodic_loop.cpp
  src/rt_log.cpp
  src/thread_policy.cpp)
target_include_directories(navd_rt PUBLIC include)
target_link_libraries(navd_rt PUBLIC Threads::Threads PkgConfig::SYSTEMD)
