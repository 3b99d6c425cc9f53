# navmap: inspect, verify and export navd's map files.
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
add_executable(navmap navmap_main.cpp map_report.cpp)
target_link_libraries(navmap PRIVATE navd_map_store CLI11::CLI11 nlohmann_json::nlohmann_json)
# export --png: the contact sheet, a library of its own so the tests can check its layout.
add_library(navmap_sheet STATIC contact_sheet.cpp)
target_include_directories(navmap_sheet PUBLIC .)
target_link_libraries(navmap_sheet PUBLIC navd_map_store opencv_core opencv_imgproc)
target_link_libraries(navmap PRIVATE navmap_sheet opencv_imgcodecs)
# locate: relocalisation through the pipeline's Relocaliser.
target_sources(navmap PRIVATE locate.cpp)
target_link_libraries(navmap PRIVATE navd_pipeline)
# teach: offline teaching through navd's own Teacher and journal.
target_sources(navmap PRIVATE teach.cpp)
target_link_libraries(navmap PRIVATE navd_pipeline)
# teach --confirm FILE: the operator's decisions, a library of its own so the tests can read files with it.
add_library(navmap_confirm STATIC confirm_file.cpp)
target_include_directories(navmap_confirm PUBLIC .)
target_link_libraries(navmap PRIVATE navmap_confirm)
