# nomad-sim: the simulated Nomad 200 (robot part; world and camera join it).
add_library(navd_sim STATIC robot_model.cpp pty_link.cpp world.cpp camera.cpp renderer.cpp
  sensor_effects.cpp camera_stream.cpp labelled_set.cpp sim_loop.cpp guide.cpp plan_plot.cpp)
target_include_directories(navd_sim PUBLIC .)
target_link_libraries(navd_sim PUBLIC navd_camera navd_yaml navd_fio navd_rt nlohmann_json::nlohmann_json ${OpenCV_LIBS})
# The guide as navd's operator (--operate) speaks navd's control protocol.
add_executable(nomad-sim nomad_sim_main.cpp operator_client.cpp)
target_link_libraries(nomad-sim PRIVATE navd_sim navd_cli navd_control)
