navd_test(test_pipeline test_config.cpp test_daemon.cpp test_markers.cpp test_control.cpp test_rt_paths.cpp
          ../common/alloc_counter.cpp)
target_link_libraries(test_pipeline PRIVATE navd_pipeline navd_sim)
target_compile_definitions(test_pipeline PRIVATE NAVD_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# test_control runs the real navctl.
target_link_libraries(test_pipeline PRIVATE navd_testutil util)
add_dependencies(test_pipeline navctl)
target_sources(test_pipeline PRIVATE test_teacher.cpp test_ncc.cpp)
target_sources(test_pipeline PRIVATE test_rectangles_oblique.cpp test_rectangle_scratch.cpp test_rectangle_edges.cpp
               test_rectangle_golden.cpp)
target_sources(test_pipeline PRIVATE test_ssd_approach.cpp)
target_sources(test_pipeline PRIVATE test_camera_model.cpp)
target_sources(test_pipeline PRIVATE test_planner.cpp test_servo_law.cpp)
target_sources(test_pipeline PRIVATE test_operator.cpp)
target_sources(test_pipeline PRIVATE test_relocaliser.cpp)
target_sources(test_pipeline PRIVATE test_predictor.cpp)
target_sources(test_pipeline PRIVATE test_route_navigator.cpp)
add_dependencies(test_pipeline navmap)  # test_relocaliser runs navmap locate
# The closed loop in simulation, through navbench's harness.
target_sources(test_pipeline PRIVATE test_repeat.cpp test_repeat_chain.cpp ${PROJECT_SOURCE_DIR}/tools/navbench/repeat_run.cpp)
target_include_directories(test_pipeline PRIVATE ${PROJECT_SOURCE_DIR}/tools/navbench)
