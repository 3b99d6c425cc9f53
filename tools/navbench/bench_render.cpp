// navbench render: frames per second of nomad-sim's renderer at the shipped
// camera's 640x480, on one core, grey and colour, over a drive down each
// shipped world. The simulator must never compete with navd for the CPU.
#include <opencv2/core.hpp>

#include <filesystem>
#include <numbers>

#include "benches.hpp"
#include "renderer.hpp"
#include "rt/clock.hpp"
#include "rt/thread_policy.hpp"

namespace navbench {
namespace {

struct Options {
  std::string worlds = NAVD_SOURCE_DIR "/tools/nomad-sim/worlds";
  std::string camera = NAVD_SOURCE_DIR "/tools/nomad-sim/cameras/nomad-camera.yaml";
  int frames = 300;
};

int run(const Options& opt, bool json) {
  const auto& [dir, cam_path, frames] = opt;
  auto cam = pipeline::load_camera(cam_path);
  if (!cam) {
    std::fprintf(stderr, "navbench render: %s\n", cam.error().message.c_str());
    return 1;
  }
  rt::apply_thread_policy({"bench-render", 0, 0});
  std::vector<std::string> files;
  for (const auto& e : std::filesystem::directory_iterator(dir))
    if (e.path().extension() == ".yaml") files.push_back(e.path().string());
  std::sort(files.begin(), files.end());
  if (files.empty()) {
    std::fprintf(stderr, "navbench render: no worlds in %s\n", dir.c_str());
    return 1;
  }
  double grey_s = 0, colour_s = 0;
  int grey_n = 0, colour_n = 0;
  std::string names;
  for (const auto& f : files) {
    auto world = sim::load_world(f);
    if (!world) {
      std::fprintf(stderr, "navbench render: %s\n", world.error().message.c_str());
      return 1;
    }
    names += (names.empty() ? "" : ", ") + world->name;
    sim::Renderer r(*world, *cam);
    cv::Mat grey(cam->height, cam->width, CV_8UC1), colour(cam->height, cam->width, CV_8UC3);
    for (int pass = 0; pass < 2; ++pass) {
      cv::Mat& out = pass == 0 ? grey : colour;
      const int64_t t0 = rt::now_ns();
      for (int i = 0; i < frames; ++i) {
        // Drive 3 m forward while the turret sweeps +-25 degrees.
        const double d = 3.0 * i / frames;
        const double yaw = world->start_heading_rad + 0.44 * std::sin(2 * std::numbers::pi * i / frames);
        r.render(sim::camera_pose(*cam, world->start_x + d * std::cos(world->start_heading_rad),
                                  world->start_y + d * std::sin(world->start_heading_rad), yaw),
                 out);
      }
      const double s = static_cast<double>(rt::now_ns() - t0) / rt::kNsPerSec;
      (pass == 0 ? grey_s : colour_s) += s;
      (pass == 0 ? grey_n : colour_n) += frames;
    }
  }
  Report rep("render: " + std::to_string(cam->width) + "x" + std::to_string(cam->height) + ", one core, worlds: " +
             names);
  rep.add("frames_per_s", grey_n / grey_s, "frames/s (grey)");
  rep.add("colour_frames_per_s", colour_n / colour_s, "frames/s (BGR)");
  rep.add("grey_ms_per_frame", 1e3 * grey_s / grey_n, "ms");
  rep.add("colour_ms_per_frame", 1e3 * colour_s / colour_n, "ms");
  rep.add("frames", grey_n + colour_n);
  rep.print(json);
  return 0;
}

}  // namespace

Runner add_render(CLI::App& sub) {
  auto opt = std::make_shared<Options>();
  sub.add_option("--worlds", opt->worlds, "a directory of world files (default: the shipped worlds)")
      ->check(CLI::ExistingDirectory);
  sub.add_option("--camera", opt->camera, "calibration YAML (default: the shipped turret camera)");
  sub.add_option("--frames", opt->frames, "frames per world and pass (default 300)")->check(tools::whole_in(1, 1000000));
  return [opt](bool json) { return run(*opt, json); };
}

}  // namespace navbench
