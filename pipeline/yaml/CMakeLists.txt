# navd_yaml: YAML files opened with errors that name the file. A library of its
# own so that nomad-sim reads its world and camera files without linking the
# pipeline.
add_library(navd_yaml STATIC yaml_file.cpp)
target_include_directories(navd_yaml PUBLIC include)
target_link_libraries(navd_yaml PUBLIC navd_rt opencv_core)
