navd_test(test_map_store test_crc32c.cpp test_records.cpp test_map_file.cpp)
target_link_libraries(test_map_store PRIVATE navd_map_store)
