# map-store: the map's data model and its crash-safe file (std only).
add_library(navd_map_store STATIC
  src/crc32c.cpp
  src/model.cpp
  src/records.cpp
  src/map_file.cpp
  src/thumbnail.cpp)
target_include_directories(navd_map_store PUBLIC include)
