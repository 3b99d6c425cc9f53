# navmap: inspect, verify and export navd's map files.
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
add_executable(navmap navmap_main.cpp map_report.cpp)
target_link_libraries(navmap PRIVATE navd_map_store CLI11::CLI11 nlohmann_json::nlohmann_json)
