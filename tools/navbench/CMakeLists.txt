# navbench: one binary, one subcommand per benchmark, peers in the same run.
find_package(Boost REQUIRED)
# VISPConfig.cmake rewrites the C++ standard and flags of the directory that
# finds it; keep ours. ViSP 3.5's headers need C++17: the peer is built apart.
set(navd_saved_cxx_flags "${CMAKE_CXX_FLAGS}")
find_package(VISP REQUIRED COMPONENTS visp_core visp_tt)
set(CMAKE_CXX_FLAGS "${navd_saved_cxx_flags}")
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
add_library(navbench_visp STATIC visp_peer.cpp)
set_target_properties(navbench_visp PROPERTIES CXX_STANDARD 17)
target_compile_options(navbench_visp PRIVATE -w)  # ViSP's own headers are not warning-clean
target_include_directories(navbench_visp SYSTEM PRIVATE ${VISP_INCLUDE_DIRS} ${OpenCV_INCLUDE_DIRS})
target_link_libraries(navbench_visp PUBLIC ${VISP_LIBRARIES} ${OpenCV_LIBS})
find_path(RWQUEUE_INCLUDE readerwriterqueue.h PATH_SUFFIXES readerwriterqueue REQUIRED)
add_executable(navbench navbench_main.cpp report.cpp bench_ring.cpp bench_loop.cpp bench_link.cpp bench_render.cpp bench_rect.cpp bench_track.cpp)
target_include_directories(navbench PRIVATE ${RWQUEUE_INCLUDE})
target_link_libraries(navbench PRIVATE navd_pipeline navd_sim navd_cli navbench_visp Boost::headers)
target_compile_definitions(navbench PRIVATE NAVD_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(navbench nomad-sim)  # navbench link starts it
target_sources(navbench PRIVATE bench_map.cpp)
target_sources(navbench PRIVATE bench_predict.cpp)
# The closed loop in simulation (also compiled into test_pipeline).
target_sources(navbench PRIVATE bench_repeat.cpp repeat_run.cpp)
target_sources(navbench PRIVATE bench_step.cpp)
