# libFuzzer targets; configure with CC/CXX=clang and -DNAVD_FUZZ=ON.
add_executable(fuzz_decoder fuzz_decoder.cpp ${PROJECT_SOURCE_DIR}/firmware-io/src/nomad_protocol.cpp)
target_include_directories(fuzz_decoder PRIVATE ${PROJECT_SOURCE_DIR}/firmware-io/include)
# -fno-sanitize-recover: undefined behaviour aborts the run, as a crash, instead
# of printing and carrying on unnoticed by libFuzzer.
target_compile_options(fuzz_decoder PRIVATE -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all)
target_link_options(fuzz_decoder PRIVATE -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all)
