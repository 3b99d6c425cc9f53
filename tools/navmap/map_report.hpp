// What navmap prints about a map: the JSON of `navmap info --json`
// (CONTRACTS.md, "navmap"), its human-readable form, and the Graphviz graph
// of `navmap export --dot`.
#pragma once

#include <nlohmann/json.hpp>

#include <string>

#include "map_store/map_file.hpp"

namespace navmap {

nlohmann::json info_json(const std::string& path, const mapstore::Map& map, const mapstore::ReadReport& report);
std::string info_text(const std::string& path, const mapstore::Map& map, const mapstore::ReadReport& report);
std::string dot_graph(const mapstore::Map& map);

}  // namespace navmap
