// navmap: the operator's and engineer's window onto a map file. `info`
// (human or --json), `check` (verify every record; exit 1 naming the first
// bad one), `export --dot` (the graph of sequences, locations and places),
// `export --png` (the contact sheet, contact_sheet.hpp), `locate` (where am
// I, locate.hpp).
// Reads only: a torn tail is reported, never cut off here.
#include <CLI/CLI.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <cstdio>
#include <iostream>
#include <string>

#include "contact_sheet.hpp"
#include "locate.hpp"
#include "map_report.hpp"
#include "teach.hpp"
#include "map_store/map_file.hpp"

namespace {

// Reads `path`; false (with the reason on stderr) when it cannot be read.
bool load(const std::string& path, mapstore::Map& map, mapstore::ReadReport& report) {
  const mapstore::Status s = mapstore::read_map(path, map, report);
  if (!s.ok()) {
    std::cerr << "navmap: " << s.message << "\n";
    return false;
  }
  if (!report.note.empty()) std::cerr << "navmap: " << report.note << "\n";
  return true;
}

int info(const std::string& path, bool json) {
  mapstore::Map map;
  mapstore::ReadReport report;
  if (!load(path, map, report)) return 1;
  if (json)
    std::cout << navmap::info_json(path, map, report).dump(2) << "\n";
  else
    std::cout << navmap::info_text(path, map, report);
  return 0;
}

int check(const std::string& path, bool json) {
  const mapstore::CheckResult c = mapstore::check_map(path);
  if (json) {
    nlohmann::json j = {{"map", path}, {"ok", c.status.ok()}, {"records", c.report.records},
                        {"bytes", c.report.file_bytes}};
    j["bad_offset"] = c.status.ok() ? nlohmann::json(nullptr) : nlohmann::json(c.bad_offset);
    j["error"] = c.status.ok() ? nlohmann::json(nullptr) : nlohmann::json(c.status.message);
    std::cout << j.dump(2) << "\n";
  } else if (c.status.ok()) {
    std::cout << path << ": ok, " << c.report.records << " records, " << c.report.file_bytes << " bytes\n";
  } else {
    std::cout << path << ": first bad record at byte " << c.bad_offset << "\n";
    std::cerr << "navmap: " << c.status.message << "\n";
  }
  return c.status.ok() ? 0 : 1;
}

int export_dot(const std::string& path) {
  mapstore::Map map;
  mapstore::ReadReport report;
  if (!load(path, map, report)) return 1;
  std::cout << navmap::dot_graph(map);
  return 0;
}

// The contact sheet as a PNG; the camera file (optional) gives the image
// size the markers' corners are in.
int export_png(const std::string& path, const std::string& out, const std::string& camera, int per_row) {
  mapstore::Map map;
  mapstore::ReadReport report;
  if (!load(path, map, report)) return 1;
  navmap::ContactSheetOptions o;
  o.title = path;
  o.tiles_per_row = per_row;
  if (!camera.empty()) {
    try {
      cv::FileStorage fs(camera, cv::FileStorage::READ);
      if (!fs.isOpened() || fs["image_width"].empty() || fs["image_height"].empty()) {
        std::cerr << "navmap: " << camera << ": not a calibration file with image_width and image_height\n";
        return 1;
      }
      o.image_width = static_cast<int>(fs["image_width"]);
      o.image_height = static_cast<int>(fs["image_height"]);
    } catch (const cv::Exception& e) {
      std::cerr << "navmap: " << camera << ": " << e.what() << "\n";
      return 1;
    }
  }
  const navmap::ContactSheet sheet = navmap::contact_sheet(map, o);
  try {
    if (!cv::imwrite(out, sheet.image)) {
      std::cerr << "navmap: " << out << ": could not write the PNG\n";
      return 1;
    }
  } catch (const cv::Exception& e) {
    std::cerr << "navmap: " << out << ": " << e.what() << "\n";
    return 1;
  }
  std::cout << out << ": " << sheet.image.cols << " x " << sheet.image.rows << ", " << sheet.tiles.size()
            << " tiles\n";
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"navmap: inspect, verify and export navd map files"};
  app.require_subcommand(1);
  std::string path;
  bool json = false, dot = false;

  auto* info_cmd = app.add_subcommand("info", "Key scenes, sequences, locations and places of a map");
  info_cmd->add_option("MAP", path, "Map file")->required();
  info_cmd->add_flag("--json", json, "One JSON object (CONTRACTS.md, navmap info)");

  auto* check_cmd = app.add_subcommand(
      "check", "Verify every record: exit 0 when all verify, else 1 and the byte offset of the first bad record");
  check_cmd->add_option("MAP", path, "Map file")->required();
  check_cmd->add_flag("--json", json, "One JSON object: ok, records, bytes, bad_offset, error");

  auto* export_cmd = app.add_subcommand("export", "Export a map for other tools: --dot MAP or --png MAP OUT");
  bool png = false;
  std::string png_out, png_camera;
  int per_row = 8;
  auto* dot_flag = export_cmd->add_flag("--dot", dot, "Graphviz graph of the map on standard output");
  auto* png_flag = export_cmd->add_flag(
      "--png", png, "Contact sheet to OUT: every key scene's thumbnail, markers, sequence, locations and places");
  dot_flag->excludes(png_flag);
  export_cmd->add_option("MAP", path, "Map file")->required();
  export_cmd->add_option("OUT", png_out, "PNG file to write (with --png)");
  export_cmd->add_option("--camera", png_camera, "Calibration YAML: the image size of the markers' corners (default 640 x 480)");
  export_cmd->add_option("--tiles-per-row", per_row, "Key scenes per row before a sequence wraps (default 8)")
      ->check(CLI::Range(1, 100));

  navmap::LocateOptions locate_options;
  auto* locate_cmd = navmap::add_locate_command(app, locate_options);

  navmap::TeachOptions teach_options;
  auto* teach_cmd = navmap::add_teach_command(app, teach_options);

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    app.exit(e);
    return 2;
  }
  if (teach_cmd->parsed()) return navmap::teach(teach_options);
  if (info_cmd->parsed()) return info(path, json);
  if (check_cmd->parsed()) return check(path, json);
  if (locate_cmd->parsed()) return navmap::locate(locate_options);
  if (dot == png || png == png_out.empty()) {
    std::cerr << "navmap export: give --dot MAP, or --png MAP OUT\n";
    return 2;
  }
  if (png) return export_png(path, png_out, png_camera, per_row);
  return export_dot(path);
}
