// navmap locate: see locate.hpp.
#include "locate.hpp"

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstdio>
#include <iostream>

#include "map_store/map_file.hpp"
#include "pipeline/camera_model.hpp"
#include "pipeline/relocaliser.hpp"

namespace navmap {

CLI::App* add_locate_command(CLI::App& app, LocateOptions& o) {
  auto* cmd = app.add_subcommand("locate",
                                 "Where am I: the key scene each image is proposed to be at, its score and the view's "
                                 "planar offset from it (the operator confirms)");
  cmd->add_option("MAP", o.map, "Map file")->required();
  cmd->add_option("--camera", o.camera, "Calibration YAML the images were taken with")->required();
  cmd->add_option("--images", o.images, "Image files (PGM, PNG, JPEG)")->required();
  cmd->add_flag("--json", o.json, "One JSON object (CONTRACTS.md, navmap locate)");
  return cmd;
}

int locate(const LocateOptions& o) {
  mapstore::Map map;
  mapstore::ReadReport report;
  if (const auto s = mapstore::read_map(o.map, map, report); !s.ok()) {
    std::cerr << "navmap: " << s.message << "\n";
    return 1;
  }
  if (!report.note.empty()) std::cerr << "navmap: " << report.note << "\n";
  auto camera = pipeline::load_camera(o.camera);
  if (!camera) {
    std::cerr << "navmap: " << camera.error().message << "\n";
    return 1;
  }
  pipeline::Relocaliser relocaliser(map, *camera);
  nlohmann::ordered_json images = nlohmann::ordered_json::array();
  for (const auto& path : o.images) {
    cv::Mat bgr;
    try {
      bgr = cv::imread(path, cv::IMREAD_COLOR);
    } catch (const cv::Exception& e) {
      std::cerr << "navmap: " << path << ": " << e.what() << "\n";
      return 1;
    }
    if (bgr.empty()) {
      std::cerr << "navmap: " << path << ": cannot read the image\n";
      return 1;
    }
    if (bgr.cols != camera->width || bgr.rows != camera->height) {
      std::cerr << "navmap: " << path << ": " << bgr.cols << " x " << bgr.rows << " pixels; " << o.camera << " is "
                << camera->width << " x " << camera->height << "\n";
      return 1;
    }
    cv::Mat grey;
    cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);
    const pipeline::Relocalisation r = relocaliser.locate(grey, bgr);
    nlohmann::ordered_json j = {{"path", path}};
    const mapstore::KeyScene* k = r.key_scene ? map.key_scene(*r.key_scene) : nullptr;
    j["key_scene"] = k ? nlohmann::ordered_json(k->id) : nlohmann::ordered_json(nullptr);
    j["frame"] = k ? nlohmann::ordered_json(k->frame.file) : nlohmann::ordered_json(nullptr);
    j["score"] = k ? nlohmann::ordered_json(r.score) : nlohmann::ordered_json(nullptr);
    j["matched"] = k ? nlohmann::ordered_json(r.ranked.front().matched) : nlohmann::ordered_json(nullptr);
    j["thumbnail_ncc"] = k ? nlohmann::ordered_json(r.ranked.front().thumbnail_ncc) : nlohmann::ordered_json(nullptr);
    if (k && r.offset) {
      auto metres = [](const std::optional<double>& v) {
        return v ? nlohmann::ordered_json(*v) : nlohmann::ordered_json(nullptr);
      };
      j["offset"] = {{"right_m", metres(r.offset->right_m)},
                     {"forward_m", metres(r.offset->forward_m)},
                     {"yaw_rad", r.offset->yaw_rad},
                     {"method", r.offset->method},
                     {"points", r.offset->points},
                     {"rms_px", r.offset->method == "depth" ? nlohmann::ordered_json(r.offset->rms_px)
                                                            : nlohmann::ordered_json(nullptr)}};
      if (r.offset->method == "depth")
        j["offset"]["sigma"] = {{"right_m", r.offset->sigma[0]},
                                {"forward_m", r.offset->sigma[1]},
                                {"yaw_rad", r.offset->sigma[2]}};
      else
        j["offset"]["reason"] = r.offset->reason;
    } else {
      j["offset"] = nullptr;
    }
    // The runner-up, so the operator sees how clear the proposal is.
    j["runner_up"] = nullptr;
    for (std::size_t i = k ? 1 : 0; i < r.ranked.size(); ++i) {
      j["runner_up"] = {{"key_scene", r.ranked[i].key_scene},
                        {"score", r.ranked[i].score},
                        {"thumbnail_ncc", r.ranked[i].thumbnail_ncc},
                        {"equivalent", r.ranked[i].equivalent}};
      break;
    }
    if (!o.json) {
      if (k == nullptr) {
        std::printf("%s: no equivalent key scene\n", path.c_str());
      } else {
        std::printf("%s: key scene %u (%s), score %.2f", path.c_str(), k->id,
                    k->frame.file.empty() ? "no file" : k->frame.file.c_str(), r.score);
        if (r.offset && r.offset->right_m)
          std::printf(", offset %.3f m right, %.3f m forward, %.2f deg left (%d points, %.2f px rms)\n",
                      *r.offset->right_m, *r.offset->forward_m, r.offset->yaw_rad * 180.0 / M_PI, r.offset->points,
                      r.offset->rms_px);
        else if (r.offset)
          std::printf(", turned %.2f deg left (from bearings only: %s)\n", r.offset->yaw_rad * 180.0 / M_PI,
                      r.offset->reason.c_str());
        else
          std::printf("\n");
      }
    }
    images.push_back(std::move(j));
  }
  if (o.json) std::cout << nlohmann::ordered_json{{"map", o.map}, {"images", images}}.dump(2) << "\n";
  return 0;
}

}  // namespace navmap
