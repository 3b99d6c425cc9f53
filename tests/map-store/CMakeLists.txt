find_package(nlohmann_json 3 REQUIRED)
navd_test(test_map_store test_crc32c.cpp test_records.cpp test_map_file.cpp test_journal.cpp test_navmap.cpp
  test_compact.cpp test_format_upgrade.cpp)
target_link_libraries(test_map_store PRIVATE navd_map_store navd_map_journal navd_testutil nlohmann_json::nlohmann_json)
add_dependencies(test_map_store navmap)
# export --png: the contact sheet's layout is checked against the PNG navmap writes.
target_sources(test_map_store PRIVATE test_navmap_png.cpp)
target_link_libraries(test_map_store PRIVATE navmap_sheet opencv_imgcodecs)
# navmap teach reads the shipped calibration.
target_compile_definitions(test_map_store PRIVATE NAVD_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# teach --confirm FILE: the decisions' reader, and navmap teaching with them.
target_sources(test_map_store PRIVATE test_navmap_confirm.cpp)
target_link_libraries(test_map_store PRIVATE navmap_confirm util)
