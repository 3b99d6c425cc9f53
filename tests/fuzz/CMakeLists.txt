# libFuzzer targets; configure with CC/CXX=clang and -DNAVD_FUZZ=ON.
add_executable(fuzz_decoder fuzz_decoder.cpp ${PROJECT_SOURCE_DIR}/firmware-io/src/nomad_protocol.cpp)
target_include_directories(fuzz_decoder PRIVATE ${PROJECT_SOURCE_DIR}/firmware-io/include)
# -fno-sanitize-recover: undefined behaviour aborts the run, as a crash, instead
# of printing and carrying on unnoticed by libFuzzer.
target_compile_options(fuzz_decoder PRIVATE -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all)
target_link_options(fuzz_decoder PRIVATE -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all)

# The control socket's request parser and line framer (pipeline/CONTROL.md);
# run with -dict=tests/fuzz/control.dict.
find_package(nlohmann_json 3 REQUIRED)
add_executable(fuzz_control fuzz_control.cpp ${PROJECT_SOURCE_DIR}/pipeline/src/control_protocol.cpp)
target_include_directories(fuzz_control PRIVATE ${PROJECT_SOURCE_DIR}/pipeline/include)
target_link_libraries(fuzz_control PRIVATE nlohmann_json::nlohmann_json)
target_compile_options(fuzz_control PRIVATE -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all)
target_link_options(fuzz_control PRIVATE -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all)

# The map file reader and every record decoder (map-store/README.md).
file(GLOB NAVD_MAP_STORE_SOURCES ${PROJECT_SOURCE_DIR}/map-store/src/*.cpp)
add_executable(fuzz_map_reader fuzz_map_reader.cpp ${NAVD_MAP_STORE_SOURCES})
target_include_directories(fuzz_map_reader PRIVATE ${PROJECT_SOURCE_DIR}/map-store/include)
target_compile_options(fuzz_map_reader PRIVATE -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all)
target_link_options(fuzz_map_reader PRIVATE -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all)
