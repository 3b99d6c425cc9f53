# firmware-io: everything that touches hardware (serial link, Nomad 200
# protocol and driver, camera sources, operator input).
add_library(navd_fio STATIC
  src/capture_sources.cpp
  src/input_device.cpp
  src/nomad_driver.cpp
  src/nomad_protocol.cpp
  src/serial_port.cpp
  src/source_support.cpp
  src/stream_source.cpp
  src/synthetic_source.cpp)
target_include_directories(navd_fio PUBLIC include)
target_link_libraries(navd_fio PUBLIC navd_rt ${OpenCV_LIBS})
