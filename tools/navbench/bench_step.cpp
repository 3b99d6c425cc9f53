// navbench step: the whole tracking-loop step on rendered frames, against
// the camera period: teaching (pipeline::Teacher: every tracker, the scene
// update, key scenes, depth) over a world's route driven by the guide, then
// repeating (pipeline::Repeater: tracking the marker set, schedule,
// handoffs, servo error) to the route's last place. One thread; each step
// is timed on the wall clock and in the thread's own CPU time, which is what
// one core does even on a loaded machine (the wall figure then includes the
// waits for a core). The simulator's rendering is not counted. Teaching's
// stages are timed too (TeacherConfig::time_stages): teach_<stage>_*.
// Target (issue 10): p99 <= 5 ms per frame.
#include <cmath>
#include <cstdio>

#include <opencv2/core/utility.hpp>

#include "benches.hpp"
#include "repeat_run.hpp"

namespace navbench {
namespace {

struct Options {
  std::string world = NAVD_SOURCE_DIR "/tools/nomad-sim/worlds/corridor.yaml";
  std::string camera = NAVD_SOURCE_DIR "/tools/nomad-sim/cameras/nomad-camera.yaml";
  double camera_hz = 15.0;
  bool teach_only = false;
  std::string stages_file;
};

// Each teaching stage's mean and p99, and its mean over the slowest 1% of
// teaching steps (by CPU time): what the tail is made of.
void add_stages(Report& rep, const std::vector<pipeline::TeachStageTimes>& stages, const std::vector<double>& cpu_ms) {
  const double tail_from = percentile(cpu_ms, 0.99);
  for (std::size_t k = 0; k < pipeline::TeachStageTimes::kStages; ++k) {
    std::vector<double> all, tail;
    double sum = 0.0;
    for (std::size_t i = 0; i < stages.size(); ++i) {
      const double v = stages[i].ms[k];
      all.push_back(v);
      sum += v;
      if (i < cpu_ms.size() && cpu_ms[i] >= tail_from) tail.push_back(v);
    }
    double tail_sum = 0.0;
    for (double v : tail) tail_sum += v;
    const std::string name = std::string("teach_") + pipeline::TeachStageTimes::names[k];
    rep.add(name + "_mean_ms", all.empty() ? std::nan("") : sum / static_cast<double>(all.size()), "ms");
    rep.add(name + "_p99_ms", percentile(all, 0.99), "ms");
    rep.add(name + "_tail_ms", tail.empty() ? std::nan("") : tail_sum / static_cast<double>(tail.size()),
            "ms (mean over the slowest 1% of teaching steps)");
  }
}

int run(const Options& opt, bool json) {
  // As navd runs it (navd_main.cpp): OpenCV's work on the calling thread, so
  // the step's thread CPU time is all of it.
  cv::setNumThreads(0);
  auto world = sim::load_world(opt.world);
  if (!world) {
    std::fprintf(stderr, "navbench step: %s\n", world.error().message.c_str());
    return 1;
  }
  if (world->routes.empty()) {
    std::fprintf(stderr, "navbench step: %s has no route to teach\n", opt.world.c_str());
    return 1;
  }
  auto cam = pipeline::load_camera(opt.camera);
  if (!cam) {
    std::fprintf(stderr, "navbench step: %s\n", cam.error().message.c_str());
    return 1;
  }
  LoopConfig config;
  config.camera = *cam;
  config.camera_hz = opt.camera_hz;
  std::vector<double> teach_ms, repeat_ms, teach_cpu_ms, repeat_cpu_ms;
  std::vector<pipeline::TeachStageTimes> teach_stages;
  config.teacher.time_stages = true;
  config.teach_stages = &teach_stages;
  const sim::Route& route = world->routes.front();
  std::fprintf(stderr, "navbench step: teaching %s's route '%s' (%.1f m)...\n", world->name.c_str(), route.name.c_str(),
               route.length_m());
  config.step_ms = &teach_ms;
  config.step_cpu_ms = &teach_cpu_ms;
  const Taught taught = teach_route(*world, route, config);
  if (!taught.error.empty()) {
    std::fprintf(stderr, "navbench step: teaching failed: %s\n", taught.error.c_str());
    return 1;
  }
  std::string goal;
  for (auto it = route.waypoints.rbegin(); it != route.waypoints.rend() && goal.empty(); ++it) goal = it->mark;
  if (!opt.teach_only) std::fprintf(stderr, "navbench step: repeating to '%s'...\n", goal.c_str());
  config.step_ms = &repeat_ms;
  config.step_cpu_ms = &repeat_cpu_ms;
  const GoalRun r = goal.empty() || opt.teach_only ? GoalRun{} : repeat_to(*world, route, taught, goal, config, 0.0, 0.0, Faults{}, 1);
  std::vector<double> all = teach_ms, all_cpu = teach_cpu_ms;
  all.insert(all.end(), repeat_ms.begin(), repeat_ms.end());
  all_cpu.insert(all_cpu.end(), repeat_cpu_ms.begin(), repeat_cpu_ms.end());

  Report rep("navbench step: the tracking loop's step per frame on rendered " + std::to_string(config.camera.width) +
             "x" + std::to_string(config.camera.height) + " frames, one core");
  rep.add("p50_ms", percentile(all, 0.5), "ms (teach and repeat frames)");
  rep.add("p99_ms", percentile(all, 0.99), "ms");
  rep.add("max_ms", percentile(all, 1.0), "ms");
  rep.add("camera_period_ms", 1000.0 / opt.camera_hz, "ms");
  rep.add("p99_of_period", percentile(all, 0.99) * opt.camera_hz / 1000.0);
  rep.add("cpu_p50_ms", percentile(all_cpu, 0.5), "ms (thread CPU time)");
  rep.add("cpu_p99_ms", percentile(all_cpu, 0.99), "ms");
  rep.add("cpu_max_ms", percentile(all_cpu, 1.0), "ms");
  rep.add("teach_frames", static_cast<double>(teach_ms.size()));
  rep.add("teach_p50_ms", percentile(teach_ms, 0.5), "ms");
  rep.add("teach_p99_ms", percentile(teach_ms, 0.99), "ms");
  rep.add("teach_cpu_p50_ms", percentile(teach_cpu_ms, 0.5), "ms");
  rep.add("teach_cpu_p99_ms", percentile(teach_cpu_ms, 0.99), "ms");
  add_stages(rep, teach_stages, teach_cpu_ms);
  if (!opt.stages_file.empty()) {
    // One line per teaching step: frame index, CPU ms, then each stage's ms.
    std::FILE* f = std::fopen(opt.stages_file.c_str(), "w");
    if (f == nullptr) {
      std::fprintf(stderr, "navbench step: cannot write %s\n", opt.stages_file.c_str());
      return 1;
    }
    std::fprintf(f, "# frame cpu_ms");
    for (const char* n : pipeline::TeachStageTimes::names) std::fprintf(f, " %s", n);
    std::fprintf(f, "\n");
    for (std::size_t i = 0; i < teach_stages.size() && i < teach_cpu_ms.size(); ++i) {
      std::fprintf(f, "%zu %.3f", i, teach_cpu_ms[i]);
      for (const float v : teach_stages[i].ms) std::fprintf(f, " %.3f", v);
      std::fprintf(f, "\n");
    }
    std::fclose(f);
  }
  rep.add("repeat_frames", static_cast<double>(repeat_ms.size()));
  rep.add("repeat_p50_ms", percentile(repeat_ms, 0.5), "ms");
  rep.add("repeat_p99_ms", percentile(repeat_ms, 0.99), "ms");
  rep.add("repeat_cpu_p50_ms", percentile(repeat_cpu_ms, 0.5), "ms");
  rep.add("repeat_cpu_p99_ms", percentile(repeat_cpu_ms, 0.99), "ms");
  rep.add_bool("repeat_reached", r.reached);
  rep.add("key_scenes", static_cast<double>(taught.map.key_scenes.size()));
  rep.add("target_p99_ms", 5.0, "ms");
  rep.note("world " + world->name + ", route '" + route.name + "', " +
           (opt.teach_only ? std::string("not repeated (--teach-only)")
                           : "repeated to '" + goal + "'" + (r.reached ? "" : " (not reached: " + r.reason + ")")));
  rep.print(json);
  return 0;
}

}  // namespace

Runner add_step(CLI::App& sub) {
  auto opt = std::make_shared<Options>();
  sub.add_option("--world", opt->world, "world whose first route is taught and repeated (default: the corridor)")
      ->check(CLI::ExistingFile);
  sub.add_option("--camera", opt->camera, "calibration YAML (default: the shipped turret camera)");
  sub.add_option("--camera-hz", opt->camera_hz, "camera frame rate, the period the step is held against (default 15)")
      ->check(tools::real_in(1, 120));
  sub.add_option("--stages", opt->stages_file, "write each teaching step's stage times to this file (one line a frame)");
  sub.add_flag("--teach-only", opt->teach_only, "teach only (no repeat; the repeat_* figures are null)");
  return [opt](bool json) { return run(*opt, json); };
}

}  // namespace navbench
