// navbench repeat: the closed loop in simulation (repeat_run.hpp). A world's
// first route is taught with the guide, then repeated to every place from the
// route's start perturbed per seed (up to 0.2 m sideways, 5 degrees); every
// second seed adds a person crossing the view mid-traversal and exposure
// drift. Final errors against the true camera pose of the place's key scene
// while teaching; a trajectory plot on request. --chain repeats as the demo
// does: every place in the order marked, each from where the last ended.
// --map/--marks repeat on a map taught elsewhere (navd's, in the demo).
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <thread>

#include "benches.hpp"
#include "map_store/map_file.hpp"
#include "repeat_run.hpp"

namespace navbench {
namespace {

struct Options {
  std::string world;
  std::string camera = NAVD_SOURCE_DIR "/tools/nomad-sim/cameras/nomad-camera.yaml";
  int seeds = 20;
  std::string plot;
  bool no_faults = false;
  bool no_odometry_prior = false;
  double camera_hz = 15.0;
  int prediction_age = 1;        // frames
  double command_latency = 0.0;  // seconds
  int first_seed = 1;
  std::string place;  // only this place (default every place)
  std::string route;  // the route taught (default the world's first)
  bool trace = false;
  double trace_period = 1.0;  // seconds of simulated time
  bool chain = false;
  bool teach_grey = false;
  std::string map;    // repeat on this map instead of teaching one
  std::string marks;  // with --map: the places' true poses
  std::string save_map;  // keep the taught map here
  int jobs = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
};

void plot(const std::string& path, const sim::World& world, const Taught& taught, const std::vector<GoalRun>& runs) {
  double x0 = 1e9, y0 = 1e9, x1 = -1e9, y1 = -1e9;
  for (const auto& w : world.walls)
    for (const auto& p : {w.a, w.b}) x0 = std::min(x0, p.x), y0 = std::min(y0, p.y), x1 = std::max(x1, p.x), y1 = std::max(y1, p.y);
  const double scale = 1400.0 / std::max(1.0, std::max(x1 - x0, y1 - y0));
  const int margin = 30;
  const cv::Size size(static_cast<int>((x1 - x0) * scale) + 2 * margin, static_cast<int>((y1 - y0) * scale) + 2 * margin);
  cv::Mat img(size, CV_8UC3, cv::Scalar(255, 255, 255));
  auto px = [&](cv::Point2d p) {
    return cv::Point(static_cast<int>(margin + (p.x - x0) * scale), static_cast<int>(size.height - margin - (p.y - y0) * scale));
  };
  for (const auto& w : world.walls) cv::line(img, px(w.a), px(w.b), cv::Scalar(40, 40, 40), 3, cv::LINE_AA);
  auto polyline = [&](const std::vector<cv::Point2d>& pts, cv::Scalar colour, int width) {
    for (std::size_t i = 1; i < pts.size(); ++i) cv::line(img, px(pts[i - 1]), px(pts[i]), colour, width, cv::LINE_AA);
  };
  for (const auto& r : runs) polyline(r.path, r.reached ? cv::Scalar(200, 120, 30) : cv::Scalar(30, 30, 220), 1);
  polyline(taught.path, cv::Scalar(40, 170, 40), 2);
  for (const auto& [name, p] : taught.places) {
    cv::circle(img, px({p.x_m, p.y_m}), 6, cv::Scalar(0, 140, 255), 2, cv::LINE_AA);
    cv::putText(img, name, px({p.x_m, p.y_m}) + cv::Point(8, -8), cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 1,
                cv::LINE_AA);
  }
  cv::putText(img, "green: taught, blue: repeated (reached), red: not reached", {margin, 20}, cv::FONT_HERSHEY_SIMPLEX,
              0.5, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  cv::imwrite(path, img);
}

int run(const Options& opt, bool json) {
  auto world = sim::load_world(opt.world);
  if (!world) {
    std::fprintf(stderr, "navbench repeat: %s\n", world.error().message.c_str());
    return 1;
  }
  if (world->routes.empty()) {
    std::fprintf(stderr, "navbench repeat: %s has no route to teach\n", opt.world.c_str());
    return 1;
  }
  auto cam = pipeline::load_camera(opt.camera);
  if (!cam) {
    std::fprintf(stderr, "navbench repeat: %s\n", cam.error().message.c_str());
    return 1;
  }
  LoopConfig config;
  config.camera = *cam;
  config.camera_hz = opt.camera_hz;
  config.odometry_prior = !opt.no_odometry_prior;
  config.prediction_age_frames = opt.prediction_age;
  config.command_latency_s = opt.command_latency;
  config.teach_grey = opt.teach_grey;
  if (opt.trace) config.trace = stderr;
  config.trace_period_s = opt.trace_period;
  auto chosen = std::find_if(world->routes.begin(), world->routes.end(),
                             [&](const sim::Route& r) { return opt.route.empty() || r.name == opt.route; });
  if (chosen == world->routes.end()) {
    std::fprintf(stderr, "navbench repeat: %s has no route named %s\n", opt.world.c_str(), opt.route.c_str());
    return 1;
  }
  const sim::Route& route = *chosen;
  if (opt.map.empty()) std::fprintf(stderr, "navbench repeat: teaching %s route %s\n", world->name.c_str(), route.name.c_str());
  const Taught taught = opt.map.empty() ? teach_route(*world, route, config) : taught_elsewhere(opt.map, opt.marks, route, config);
  if (!taught.error.empty()) {
    std::fprintf(stderr, "navbench repeat: %s: %s\n", opt.map.empty() ? "teaching" : "--map", taught.error.c_str());
    return 1;
  }
  const std::string snapshot = !opt.save_map.empty() ? opt.save_map
      : (std::filesystem::temp_directory_path() / ("navbench-repeat-" + world->name + ".map")).string();
  double map_bytes = std::numeric_limits<double>::quiet_NaN();
  if (const auto written = mapstore::write_snapshot(snapshot, taught.map); written.ok()) {
    map_bytes = static_cast<double>(std::filesystem::file_size(snapshot));
    if (opt.save_map.empty()) std::filesystem::remove(snapshot);
  } else if (!opt.save_map.empty()) {
    std::fprintf(stderr, "navbench repeat: --save-map: %s\n", written.message.c_str());
    return 1;
  }
  // Every (seed, place) run is independent and deterministic on its own
  // (its own SimLoop, Repeater and seeds; the taught map is shared read-only),
  // so they run on --jobs threads and are reported in order.
  struct Job {
    int seed;
    std::string place;
  };
  std::vector<Job> jobs;
  for (int seed = opt.first_seed; seed < opt.first_seed + opt.seeds; ++seed)
    for (const auto& [place, truth] : taught.places)
      if (opt.place.empty() || place == opt.place) jobs.push_back({seed, place});
  std::vector<GoalRun> runs(jobs.size());
  std::vector<std::vector<GoalRun>> chains(opt.chain ? opt.seeds : 0);
  std::atomic<std::size_t> next_job{0};
  auto worker = [&] {
    if (opt.chain) {
      for (std::size_t c = next_job++; c < chains.size(); c = next_job++)
        chains[c] = repeat_chain(*world, route, taught, config, static_cast<uint64_t>(opt.first_seed) + c);
      return;
    }
    for (std::size_t j = next_job++; j < jobs.size(); j = next_job++) {
      double side = 0, heading = 0;
      perturbation(static_cast<uint64_t>(jobs[j].seed), side, heading);
      Faults faults;
      if (!opt.no_faults && jobs[j].seed % 2 == 0) faults.occluder = true, faults.exposure_drift = 0.15;
      runs[j] = repeat_to(*world, route, taught, jobs[j].place, config, side, heading, faults,
                          static_cast<uint64_t>(jobs[j].seed));
    }
  };
  const std::size_t tasks = opt.chain ? chains.size() : jobs.size();
  const int threads = opt.trace ? 1 : std::max(1, std::min<int>(opt.jobs, static_cast<int>(tasks)));
  std::vector<std::thread> pool;
  for (int i = 1; i < threads; ++i) pool.emplace_back(worker);
  worker();
  for (auto& th : pool) th.join();
  if (opt.chain) {
    jobs.clear(), runs.clear();
    for (std::size_t c = 0; c < chains.size(); ++c)
      for (auto& r : chains[c]) {
        jobs.push_back({opt.first_seed + static_cast<int>(c), r.place});
        runs.push_back(std::move(r));
      }
  }
  std::vector<double> err_cm, err_deg;
  int reached = 0, heading_only = 0, handoffs = 0, failures = 0, predicted = 0, unpredicted = 0, rejected = 0, stuck = 0,
      anchors = 0, gaps_anchored = 0, leg_replays = 0, sets_refused = 0, frame_views = 0, frame_views_refused = 0, predicted_after_gap = 0, unpredicted_after_gap = 0, odometry_predictions = 0, odometry_refused = 0;
  double blocked = 0.0, seconds = 0.0;
  std::vector<double> find_err, find_sigma;
  int within_3_sigma = 0;
  for (std::size_t j = 0; j < jobs.size(); ++j) {
    const GoalRun& r = runs[j];
    for (std::size_t i = 0; i < r.odometry_find_err_px.size(); ++i) {
      find_err.push_back(r.odometry_find_err_px[i]);
      find_sigma.push_back(r.odometry_find_sigma_px[i]);
      within_3_sigma += r.odometry_find_err_px[i] <= 3.0 * r.odometry_find_sigma_px[i] ? 1 : 0;
    }
    std::fprintf(stderr,
                 "  seed %d -> %s: %s, %.2f cm, %.3f deg, %.1f s, %d handoffs (%d failed), blocked %.1f s, finds %d predicted "
                 "%d not (after gaps %d / %d), %d rejected, %d stuck, %d anchors, %d leg replays, %d sets refused, off the trail at most %.3f m%s%s\n",
                 jobs[j].seed, r.place.c_str(), r.heading_only ? "reached by turning only" : r.reached ? "reached" : "NOT reached", r.err_cm, r.err_deg, r.seconds,
                 r.handoffs, r.handoff_failures, r.blocked_s, r.predicted_finds, r.unpredicted_finds, r.predicted_after_gap, r.unpredicted_after_gap, r.rejected, r.stuck, r.anchors, r.leg_replays,
                 r.sets_refused, r.max_off_trail_m, r.reached ? "" : ": ", r.reached ? "" : r.reason.c_str());
    reached += r.reached;
    heading_only += r.heading_only;
    handoffs += r.handoffs;
    failures += r.handoff_failures;
    predicted += r.predicted_finds;
    unpredicted += r.unpredicted_finds;
    predicted_after_gap += r.predicted_after_gap;
    unpredicted_after_gap += r.unpredicted_after_gap;
    odometry_predictions += r.odometry_predictions;
    odometry_refused += r.odometry_refused;
    rejected += r.rejected;
    stuck += r.stuck;
    anchors += r.anchors;
    gaps_anchored += r.gaps_anchored;
    leg_replays += r.leg_replays;
    sets_refused += r.sets_refused;
    frame_views += r.frame_views;
    frame_views_refused += r.frame_views_refused;
    blocked += r.blocked_s;
    seconds += r.seconds;
    err_cm.push_back(r.err_cm);
    err_deg.push_back(r.err_deg);
  }
  Report rep("repeat: " + world->name + " (" + route.name + "), " + std::to_string(opt.seeds) + " seeds" +
             (opt.map.empty() ? "" : ", on " + opt.map) +
             (opt.chain ? opt.map.empty() ? ", chained from the route's start, no faults" : ", chained from the last mark, no faults"
              : opt.no_faults ? "" : ", faults on even seeds"));
  rep.add("runs", opt.seeds);
  rep.add("prediction_age_frames", opt.prediction_age, "frames");
  rep.add("command_latency_s", opt.command_latency, "s");
  rep.add("goals", static_cast<double>(runs.size()));
  rep.add("goals_reached", reached);
  rep.add("goals_heading_only", heading_only, "(of those, arrived by turning only: the base may stand off the spot)");
  rep.add("err_cm_p50", percentile(err_cm, 0.5), "cm");
  rep.add("err_cm_max", err_cm.empty() ? std::numeric_limits<double>::quiet_NaN() : *std::max_element(err_cm.begin(), err_cm.end()), "cm");
  rep.add("err_deg_max", err_deg.empty() ? std::numeric_limits<double>::quiet_NaN() : *std::max_element(err_deg.begin(), err_deg.end()), "deg");
  rep.add("handoffs", handoffs);
  rep.add("handoff_failures", failures);
  rep.add("blocked_s", blocked, "s");
  rep.add("time_s", seconds, "s (simulated, every run from its start to arrival or failure)");
  rep.add("finds_predicted", predicted);
  rep.add("finds_unpredicted", unpredicted);
  rep.add("finds_predicted_after_gap", predicted_after_gap);
  rep.add("finds_unpredicted_after_gap", unpredicted_after_gap);
  rep.add("odometry_prediction_frames", odometry_predictions);
  rep.add("odometry_refused_frames", odometry_refused);
  // Markers found at an odometry-carried prediction: how far from it, and
  // how many inside its 3-sigma window (radius: the worst axis).
  rep.add("odometry_finds", static_cast<double>(find_err.size()));
  rep.add("odometry_find_err_px_p50", percentile(find_err, 0.5), "px");
  rep.add("odometry_find_sigma_px_p50", percentile(find_sigma, 0.5), "px");
  rep.add("odometry_find_err_px_max",
          find_err.empty() ? std::numeric_limits<double>::quiet_NaN() : *std::max_element(find_err.begin(), find_err.end()), "px");
  rep.add("odometry_find_within_3sigma",
          find_err.empty() ? std::numeric_limits<double>::quiet_NaN() : static_cast<double>(within_3_sigma) / find_err.size());
  rep.add("finds_rejected", rejected);
  rep.add("stuck", stuck);
  rep.add("anchors", anchors);
  rep.add("gaps_anchored", gaps_anchored, "(final gaps replayed from where the robot stood: the trail frame disagreed)");
  rep.add("leg_replays", leg_replays, "(legs whose set was lost while blocked, their rest replayed by odometry)");
  rep.add("sets_refused", sets_refused, "(next marker sets found but refused: their key scene too far from where the odometry put the robot)");
  rep.add("frame_views", frame_views, "(views that placed the trail frame)");
  rep.add("frame_views_refused", frame_views_refused, "(views refused as too far from it)");
  rep.add("key_scenes", static_cast<double>(taught.map.key_scenes.size()));
  rep.add("route_m", taught.route_m, "m");
  rep.add("map_bytes", map_bytes, "bytes");
  nlohmann::ordered_json goals = nlohmann::ordered_json::array();
  for (const auto& r : runs)
    goals.push_back({{"place", r.place}, {"reached", r.reached}, {"heading_only", r.heading_only}, {"err_cm", r.err_cm}, {"err_deg", r.err_deg},
                     {"time_s", r.seconds}, {"handoffs", r.handoffs}, {"handoff_failures", r.handoff_failures}, {"blocked_s", r.blocked_s},
                     {"finds_predicted", r.predicted_finds}, {"finds_unpredicted", r.unpredicted_finds},
                     {"finds_predicted_after_gap", r.predicted_after_gap},
                     {"finds_unpredicted_after_gap", r.unpredicted_after_gap},
                     {"finds_rejected", r.rejected}, {"stuck", r.stuck}, {"anchors", r.anchors},
                     {"gaps_anchored", r.gaps_anchored}, {"leg_replays", r.leg_replays}, {"sets_refused", r.sets_refused},
                     {"frame_views", r.frame_views},
                     {"frame_views_refused", r.frame_views_refused}, {"reason", r.reason}});
  rep.add_json("goal_runs", goals);
  if (!opt.plot.empty()) {
    plot(opt.plot, *world, taught, runs);
    rep.add("plot", opt.plot);
  }
  rep.print(json);
  return 0;
}

}  // namespace

Runner add_repeat(CLI::App& sub) {
  auto opt = std::make_shared<Options>();
  sub.add_option("--world", opt->world, "world file to teach and repeat")->required()->check(CLI::ExistingFile);
  sub.add_option("--camera", opt->camera, "calibration YAML (default: the shipped turret camera)");
  sub.add_option("--seeds", opt->seeds, "perturbed starts (default 20)")->check(tools::whole_in(1, 1000));
  sub.add_option("--plot", opt->plot, "write a trajectory plot PNG (walls, taught path, repeated paths)");
  sub.add_option("--camera-hz", opt->camera_hz, "camera frame rate (default 15)");
  sub.add_option("--first-seed", opt->first_seed, "the first seed (default 1)")->check(tools::whole_in(1, 1000000));
  sub.add_option("--route", opt->route, "teach this route (default the world's first)");
  sub.add_option("--place", opt->place, "repeat to this place only (default every place)");
  sub.add_option("--jobs", opt->jobs, "runs at once on this many threads (default: the cores; results do not depend on it)")
      ->check(tools::whole_in(1, 256));
  sub.add_flag("--trace", opt->trace,
               "log each traversal to stderr (handoffs; each --trace-period: pose, steering, turret, command, servo error)");
  sub.add_option("--trace-period", opt->trace_period, "seconds of simulated time between --trace lines (default 1; 0: every frame)")
      ->check(tools::real_in(0.0, 60.0));
  sub.add_flag("--chain", opt->chain,
               "as the demo: from the route's start, every place in the order marked, each repeat from where the "
               "last came to rest (one run per seed, no perturbation or faults; --place is ignored)");
  auto map = sub.add_option("--map", opt->map,
                             "with --chain: repeat on this map (e.g. the one navd taught in the demo) instead of "
                             "teaching the route, from its last mark; the route still sets the time limits")
                 ->check(CLI::ExistingFile);
  sub.add_option("--marks", opt->marks,
                 "with --map: the places' true poses (nomad-sim --marks-out); --chain then starts at the last mark")
      ->check(CLI::ExistingFile)
      ->needs(map);
  // A map taught elsewhere starts where its last mark is, which only the
  // chain's first repeat does; the other runs start at the route's start.
  map->needs("--marks");
  map->needs("--chain");
  sub.add_option("--save-map", opt->save_map,
                 "keep the taught map in this file (navmap info, export; --chain --map repeats on it)");
  sub.add_flag("--teach-grey", opt->teach_grey,
               "teach on grey frames only (no colour markers), as navd with a grey camera (the demo's) does");
  sub.add_flag("--no-faults", opt->no_faults, "no occluder or exposure drift on even seeds");
  sub.add_option("--prediction-age", opt->prediction_age,
                 "the Repeater gets the predictions made this many frames before (default 1, the last frame's; navd's "
                 "predictor thread gives 1-3; older than the Repeater's predict_max_age_frames, 8, it uses none)")
      ->check(tools::whole_in(1, pipeline::RepeatConfig{}.predict_max_age_frames));
  sub.add_option("--command-latency", opt->command_latency,
                 "seconds from a servo command to the robot (default 0; navd's is about 0.1)")
      ->check(tools::real_in(0.0, 1.0));
  sub.add_flag("--no-odometry-prior", opt->no_odometry_prior,
               "predict from tracked markers only, not from the last fix carried by odometry across gaps");
  return [opt](bool json) { return run(*opt, json); };
}

}  // namespace navbench
