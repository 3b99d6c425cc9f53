// navmap locate: relocalisation, "where am I" (pipeline/relocaliser.hpp), on
// image files: for each, the key scene of the map the view is proposed to
// be at, its score and the view's planar offset from it, or none
// (CONTRACTS.md, "navmap locate"). It only proposes; the operator confirms.
#pragma once

#include <CLI/CLI.hpp>

#include <string>
#include <vector>

namespace navmap {

struct LocateOptions {
  std::string map;
  std::string camera;  // calibration YAML the images were taken with
  std::vector<std::string> images;
  bool json = false;
};

// Adds the `locate` subcommand to `app`, filling `options`.
CLI::App* add_locate_command(CLI::App& app, LocateOptions& options);

// Runs it: 0 when every image was read and located (a view with no
// equivalent key scene included), 1 with a one-line reason on standard
// error otherwise.
int locate(const LocateOptions& options);

}  // namespace navmap
