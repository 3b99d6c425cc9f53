# pipeline: the navigation itself and the daemon that runs it.
add_subdirectory(yaml)
# The camera model (intrinsics, distortion, mount, level rectification), a
# library of its own so that the simulator's renderer shares it without
# linking the vision stack.
add_library(navd_camera STATIC src/camera_model.cpp)
target_include_directories(navd_camera PUBLIC include)
target_link_libraries(navd_camera PUBLIC navd_yaml navd_rt opencv_core)
add_library(navd_pipeline STATIC
  src/config.cpp
  src/daemon.cpp
  src/operator_control.cpp
  src/navigator.cpp
  src/marker.cpp
  src/rectangle_finder.cpp
  src/ssd_tracker.cpp
  src/colour_tracker.cpp
  src/scene.cpp
  src/marker_search.cpp
  src/rectangle_tracker.cpp)
target_include_directories(navd_pipeline PUBLIC include)
target_link_libraries(navd_pipeline PUBLIC navd_camera navd_rt navd_fio navd_yaml ${OpenCV_LIBS} Eigen3::Eigen spdlog::spdlog)

add_executable(navd navd_main.cpp)
target_compile_definitions(navd PRIVATE NAVD_VERSION="${PROJECT_VERSION}")
target_link_libraries(navd PRIVATE navd_pipeline CLI11::CLI11)

# The teach journal's writer thread, a library of its own so that the map
# store's tests and navmap link it without the vision stack.
add_library(navd_map_journal STATIC src/map_journal.cpp)
target_include_directories(navd_map_journal PUBLIC include)
target_link_libraries(navd_map_journal PUBLIC navd_rt navd_map_store)
target_link_libraries(navd_pipeline PUBLIC navd_map_journal)
# Teaching: the scene-change rule and the Figure 1 map builder.
target_sources(navd_pipeline PRIVATE src/teacher.cpp src/ncc.cpp)

# The control socket's protocol and server (CONTROL.md), a library of their
# own so that navctl links them without the vision stack.
find_package(nlohmann_json 3 REQUIRED)
add_library(navd_control STATIC src/control_protocol.cpp src/control_server.cpp src/control_client.cpp)
target_include_directories(navd_control PUBLIC include)
target_link_libraries(navd_control PUBLIC navd_rt nlohmann_json::nlohmann_json)
target_link_libraries(navd_pipeline PUBLIC navd_control)
# Repeating: the planner and greedy schedule, the servo law.
target_sources(navd_pipeline PRIVATE src/planner.cpp src/servo_law.cpp src/repeater.cpp)
# navd's navigator: the operator states over one map file.
target_sources(navd_pipeline PRIVATE src/route_navigator.cpp src/operator_input.cpp)
# Relocalisation ("where am I"): the view against every key scene of a map.
target_sources(navd_pipeline PRIVATE src/relocaliser.cpp src/relocaliser_offset.cpp)
# Planar-motion invariance: the predictor (the paper's four-point method and ours).
target_sources(navd_pipeline PRIVATE src/predictor.cpp)
