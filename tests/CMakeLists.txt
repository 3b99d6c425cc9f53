# One doctest binary per folder, each registered with ctest.
add_library(navd_doctest_main STATIC doctest_main.cpp)
target_include_directories(navd_doctest_main PUBLIC ${DOCTEST_INCLUDE})

function(navd_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE navd_doctest_main)
  add_test(NAME ${name} COMMAND ${name})
endfunction()

add_subdirectory(rt)
if(NOT NAVD_ONLY_RT)
  add_library(navd_testutil STATIC common/child_process.cpp)
  target_include_directories(navd_testutil PUBLIC common)
  target_compile_definitions(navd_testutil PRIVATE NAVD_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
  add_subdirectory(firmware-io)
  add_subdirectory(pipeline)
  add_subdirectory(e2e)
endif()
