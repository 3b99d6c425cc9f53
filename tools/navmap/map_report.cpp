// navmap's views of a map. Key scenes are the graph's nodes, sequences its
// directed edges, locations undirected dashed edges between equivalent key
// scenes, places labelled nodes pointing at their key scene.
#include "map_report.hpp"

#include <cstdio>
#include <sstream>

namespace navmap {

using nlohmann::json;

namespace {

std::size_t thumbnail_bytes(const mapstore::Map& map) {
  std::size_t n = 0;
  // What the file holds: the codec's bytes, or the raw pixels.
  for (const auto& k : map.key_scenes) n += k.thumbnail.coded.empty() ? k.thumbnail.pixels.size() : k.thumbnail.coded.size();
  return n;
}

std::size_t odometry_samples(const mapstore::Sequence& s) {
  std::size_t n = 0;
  for (const auto& t : s.trails) n += t.size();
  return n;
}

json marker_json(const mapstore::Marker& m) {
  json corners = json::array();
  for (const auto& c : m.corners) corners.push_back({c.x, c.y});
  json depth = nullptr;
  if (m.depth.known)
    depth = {{"depth_m", m.depth.depth_m}, {"depth_var", m.depth.depth_var}, {"height_m", m.depth.height_m},
             {"height_var", m.depth.height_var}};
  return {{"id", m.id}, {"kind", mapstore::name(m.kind)}, {"corners", corners}, {"depth", depth}};
}

std::string epoch_hex(uint64_t epoch) {
  char hex[20];
  std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(epoch));
  return hex;
}

// A Graphviz double-quoted string.
std::string quoted(const std::string& s) {
  std::string q = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') q += '\\';
    q += c == '\n' ? ' ' : c;
  }
  return q + "\"";
}

}  // namespace

json info_json(const std::string& path, const mapstore::Map& map, const mapstore::ReadReport& report) {
  json key_scenes = json::array();
  for (const auto& k : map.key_scenes) {
    json markers = json::array();
    for (const auto& m : k.markers) markers.push_back(marker_json(m));
    key_scenes.push_back({{"id", k.id},
                          {"sequence", k.sequence},
                          {"frame", k.frame.file},
                          {"frame_seq", k.frame.seq},
                          {"stamp_s", k.frame.stamp_s},
                          {"pose",
                           {{"x_m", k.pose.x_m},
                            {"y_m", k.pose.y_m},
                            {"steer_rad", k.pose.steer_rad},
                            {"turret_rad", k.pose.turret_rad}}},
                          {"reason", mapstore::name(k.reason)},
                          {"servoable", k.servoable},
                          {"markers", markers},
                          {"thumbnail", {k.thumbnail.width, k.thumbnail.height}}});
  }
  json sequences = json::array();
  for (const auto& s : map.sequences)
    sequences.push_back({{"id", s.id}, {"key_scenes", s.key_scenes}, {"odometry_samples", odometry_samples(s)}});
  json locations = json::array();
  for (const auto& l : map.locations)
    locations.push_back({{"id", l.id}, {"kind", mapstore::name(l.kind)}, {"key_scenes", l.key_scenes}});
  json places = json::array();
  for (const auto& p : map.places) places.push_back({{"name", p.name}, {"key_scene", p.key_scene}});
  return {{"map", path},
          {"version", report.header.version},
          {"epoch", epoch_hex(report.header.epoch)},
          {"records", report.records},
          {"bytes", report.file_bytes},
          {"thumbnail_bytes", thumbnail_bytes(map)},
          {"torn_tail", report.torn_tail},
          {"key_scenes", key_scenes},
          {"sequences", sequences},
          {"locations", locations},
          {"places", places}};
}

std::string info_text(const std::string& path, const mapstore::Map& map, const mapstore::ReadReport& report) {
  std::ostringstream o;
  o << path << ": format " << report.header.version << ", epoch " << epoch_hex(report.header.epoch) << ", "
    << report.records << " records, " << report.file_bytes << " bytes (" << thumbnail_bytes(map)
    << " in thumbnails)" << (report.torn_tail ? ", torn tail" : "") << "\n";
  o << map.key_scenes.size() << " key scenes, " << map.sequences.size() << " sequences, " << map.locations.size()
    << " locations, " << map.places.size() << " places\n";
  if (!map.key_scenes.empty()) o << "\n  key scene  sequence  reason       markers  servoable  frame\n";
  for (const auto& k : map.key_scenes) {
    char line[160];
    std::snprintf(line, sizeof line, "  %9u  %8u  %-11s  %7zu  %-9s  ", k.id, k.sequence, mapstore::name(k.reason),
                  k.markers.size(), k.servoable ? "yes" : "no");
    o << line;
    if (k.frame.file.empty())
      o << "#" << k.frame.seq << "\n";
    else
      o << k.frame.file << "\n";
  }
  for (const auto& s : map.sequences) {
    o << "sequence " << s.id << ":";
    for (uint32_t k : s.key_scenes) o << " " << k;
    o << " (" << odometry_samples(s) << " odometry samples)\n";
  }
  for (const auto& l : map.locations) {
    o << "location " << l.id << " (" << mapstore::name(l.kind) << "):";
    for (uint32_t k : l.key_scenes) o << " " << k;
    o << "\n";
  }
  for (const auto& p : map.places) o << "place '" << p.name << "': key scene " << p.key_scene << "\n";
  return o.str();
}

std::string dot_graph(const mapstore::Map& map) {
  std::ostringstream o;
  o << "digraph map {\n  rankdir=LR;\n  node [shape=box, fontname=\"Helvetica\"];\n";
  for (const auto& k : map.key_scenes) {
    std::string label = std::to_string(k.id) + "\\n" + mapstore::name(k.reason) + ", " +
                        std::to_string(k.markers.size()) + " markers";
    if (!k.frame.file.empty()) label += "\\n" + k.frame.file;
    o << "  k" << k.id << " [label=" << quoted(label) << (k.servoable ? "" : ", style=dashed") << "];\n";
  }
  for (const auto& s : map.sequences)
    for (std::size_t i = 0; i + 1 < s.key_scenes.size(); ++i)
      o << "  k" << s.key_scenes[i] << " -> k" << s.key_scenes[i + 1] << " [label=\"S" << s.id << "\"];\n";
  for (const auto& l : map.locations) {
    for (std::size_t i = 0; i + 1 < l.key_scenes.size(); ++i)
      o << "  k" << l.key_scenes[i] << " -> k" << l.key_scenes[i + 1] << " [dir=none, style=dashed, label=\"L"
        << l.id << " " << mapstore::name(l.kind) << "\"];\n";
    if (l.key_scenes.size() == 1)
      o << "  k" << l.key_scenes[0] << " [peripheries=2, xlabel=\"L" << l.id << " " << mapstore::name(l.kind)
        << "\"];\n";
  }
  for (std::size_t i = 0; i < map.places.size(); ++i) {
    const auto& p = map.places[i];
    o << "  p" << i << " [shape=ellipse, label=" << quoted(p.name) << "];\n";
    o << "  p" << i << " -> k" << p.key_scene << " [style=dotted];\n";
  }
  o << "}\n";
  return o.str();
}

}  // namespace navmap
