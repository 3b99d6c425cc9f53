# navbench: one binary, one subcommand per benchmark, peers in the same run.
find_package(Boost REQUIRED)
find_path(RWQUEUE_INCLUDE readerwriterqueue.h PATH_SUFFIXES readerwriterqueue REQUIRED)
add_executable(navbench navbench_main.cpp report.cpp bench_ring.cpp bench_loop.cpp bench_link.cpp bench_render.cpp bench_rect.cpp)
target_include_directories(navbench PRIVATE ${RWQUEUE_INCLUDE})
target_link_libraries(navbench PRIVATE navd_pipeline navd_sim navd_cli Boost::headers)
target_compile_definitions(navbench PRIVATE NAVD_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(navbench nomad-sim)  # navbench link starts it
