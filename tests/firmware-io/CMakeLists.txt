navd_test(test_firmware_io test_codec.cpp test_decoder.cpp test_driver_sim.cpp test_camera_sources.cpp
          test_serial_port.cpp test_input_device.cpp
          ../common/alloc_counter.cpp)
target_link_libraries(test_firmware_io PRIVATE navd_fio navd_testutil)
target_compile_definitions(test_firmware_io PRIVATE NAVD_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
