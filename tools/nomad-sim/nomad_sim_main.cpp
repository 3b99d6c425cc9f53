// nomad-sim: a simulated Nomad 200 as a separate process. It creates a pty,
// prints "pty: /dev/pts/N" as the first line of standard output, and serves
// the robot side of the host protocol on it, with synchro-drive kinematics,
// noisy odometry, the motion timeout, line-rate emulation, fault injection
// and a ground-truth log. Logs go to standard error. With --route and
// --record it instead drives itself along one of the world's routes with the
// simulated guide, in simulated time (SimLoop), records the run for offline
// teaching, and exits. With --route and --operate it is the robot as above
// and also its human guide: it teaches navd the route through navd's control
// socket in real time (operator_client.hpp). --plot with --paths draws
// recorded true paths over the world's plan and exits.
#include <fcntl.h>
#include <poll.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <mutex>
#include <numbers>
#include <optional>
#include <sstream>
#include <string>
#include <thread>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "camera_stream.hpp"
#include "cli.hpp"
#include "fio/nomad_protocol.hpp"
#include "guide.hpp"
#include "operator_client.hpp"
#include "plan_plot.hpp"
#include "pty_link.hpp"
#include "renderer.hpp"
#include "robot_model.hpp"
#include "rt/clock.hpp"
#include "sensor_effects.hpp"
#include "sim_loop.hpp"

namespace {

namespace nomad = fio::nomad;

constexpr const char* kAbout = R"(A simulated Nomad 200 that speaks the robot side of the host protocol on a
pty. First line of standard output: "pty: /dev/pts/N" (printed again, with a
new N, after an injected hang-up). With --world it also renders what the
turret camera sees and serves the frames on a Unix socket, announced on the
second line as "camera: PATH". Runs until SIGTERM/SIGINT or --duration.
With --route NAME --record DIR it serves nothing: the simulated guide drives
the robot along the world's route NAME in simulated time, as fast as it can
render, pressing MARK at the route's places; frames and poses.jsonl go to
DIR, and it exits when the route is done.
With --route NAME --operate SOCKET it is the live robot above and the guide
as navd's operator: once navd (on SOCKET) is idle with the link and camera
up, it teaches the route (teach start, drive, mark, junction answers, teach
stop) in real time, prints "taught: ..." on standard output and goes on
serving the robot; a refusal teaching needed ends it with exit status 1.
With --inject FIFO, faults come while it runs: each line written to FIFO
(`hangup S`, `camera-stall S`, `bumper S`) injects one at once, logged on
standard error with its time on the truth log's clock.
With --plot FILE --paths A.jsonl,B.jsonl it draws the world's plan with those
true paths (truth logs or poses.jsonl: x, y per line) to FILE and exits.)";

struct Options {
  sim::RobotModelConfig robot;
  sim::Faults faults;
  sim::SensorEffectsConfig effects;
  int baud = 9600;
  double duration = 0.0, truth_hz = 50.0, fps = 30.0, servo_hz = 10.0;
  int supersample = 1;
  bool colour = false;
  double start_heading_deg = 0.0;
  std::string truth_path, link_path, world_path, camera_path, socket_path, record_dir, snapshot, route, plot;
  std::string operate, marks_out, inject;
  std::vector<std::string> paths;
  bool start_given = false;  // any --start-*: overrides the world's (or the route's) start pose
  bool fps_given = false;
};

// Fills opt from argv; returns the exit code when nomad-sim should not run.
std::optional<int> parse_command_line(int argc, char** argv, Options& opt) {
  CLI::App app(kAbout, "nomad-sim");
  std::string group;
  auto add = [&](const char* name, auto& value, const char* type, const char* help) {
    return app.add_option(name, value, help)->type_name(type)->group(group);
  };
  auto& mc = opt.robot;
  auto& faults = opt.faults;
  group = "line";
  add("--baud", opt.baud, "B", "emulated line rate: each byte takes 10/B s (default 9600;\n0 = no emulation, bytes go as fast as the pty takes them)")
      ->check(tools::whole_in(0, 4000000));
  add("--link", opt.link_path, "PATH", "also make a symlink PATH -> the pty (follows hang-ups)");
  group = "robot";
  const std::vector<CLI::Option*> start = {
      add("--start-x", mc.start_x_m, "M", "start position x in metres (default 0)")->check(tools::real_in(-1e4, 1e4)),
      add("--start-y", mc.start_y_m, "M", "start position y in metres (default 0)")->check(tools::real_in(-1e4, 1e4)),
      add("--start-heading", opt.start_heading_deg, "DEG", "start steering and turret heading (default 0)")
          ->check(tools::real_in(-360, 360))};
  add("--odom-noise", mc.odom_noise, "F", "odometry distance noise, metres per sqrt(metre)\n(default 0)")
      ->check(tools::real_in(0, 1));
  add("--odom-slip", mc.odom_slip, "F", "wheel slip: odometry reads (1+F) x the true distance\n(default 0)")
      ->check(tools::real_in(-0.5, 0.5));
  add("--seed", mc.seed, "N", "random seed for noise and faults (default 1)")->check(tools::whole_in(0, 4294967295));
  group = "world and camera";
  add("--world", opt.world_path, "FILE", "a world file (tools/nomad-sim/worlds/); walls stop the\n"
      "robot and set its bumper bits; the start pose comes from\nthe world unless --start-* is given");
  add("--camera", opt.camera_path, "FILE", "OpenCV calibration YAML with the turret mount\n"
      "(default: the built-in 640x480 turret camera)");
  add("--camera-socket", opt.socket_path, "P", "where frames are served (default /tmp/nomad-sim-PID.camera)");
  CLI::Option* fps = add("--fps", opt.fps, "F", "frames per second (default 30; 15 with --route)")->check(tools::real_in(0.1, 1000));
  app.add_flag("--colour", opt.colour, "stream BGR frames instead of grey")->group(group);
  add("--supersample", opt.supersample, "K", "render at K x K samples per pixel (default 1)")->check(tools::whole_in(1, 4));
  add("--noise", opt.effects.noise_sigma, "SIGMA", "Gaussian sensor noise, grey levels (default 0)")
      ->check(tools::real_in(0, 255));
  add("--blur", opt.effects.blur_sigma, "SIGMA", "defocus blur, pixels (default 0)")->check(tools::real_in(0, 50));
  add("--exposure-drift", opt.effects.exposure_drift, "F", "gain swings by +-F over 8 s (default 0)")
      ->check(tools::real_in(0, 1));
  add("--drop-frames", opt.effects.drop_probability, "P", "drop each frame with probability P (default 0)")
      ->check(tools::real_in(0, 1));
  add("--snapshot", opt.snapshot, "FILE", "render the start view (colour) to FILE and exit");
  add("--record", opt.record_dir, "DIR", "write every frame (frame_NNNNNN.pgm/.png) and its ground\n"
      "truth and odometry (poses.jsonl) to DIR");
  add("--route", opt.route, "NAME", "with --world and --record: the guide drives the world's\n"
      "route NAME in simulated time and the run is recorded;\n"
      "poses.jsonl carries \"mark\": PLACE on the frame where the\n"
      "guide pressed MARK; exits when the route is done.\n"
      "With --world and --operate: the route the guide teaches navd");
  add("--plot", opt.plot, "FILE", "with --route: also draw the plan (walls, markers, routes)\n"
      "with the robot's true path to FILE (PNG); with --paths:\n"
      "draw those paths on the plan to FILE and exit");
  add("--paths", opt.paths, "A,B,...", "with --world and --plot: JSON-lines files of true\n"
      "positions (x, y: --truth logs, poses.jsonl), drawn in\n"
      "order (the first thick), labelled by file name")
      ->delimiter(',');
  group = "operator";
  add("--operate", opt.operate, "SOCKET", "with --world and --route: also be the guide that\n"
      "teaches navd the route through navd's control socket\n"
      "SOCKET, in real time (teach start, drive at 10 Hz, mark,\n"
      "junction accept|reject, teach stop)");
  add("--marks-out", opt.marks_out, "FILE", "with --operate: one JSON line per MARK with the robot's\n"
      "true pose: place, x, y, steer, turret (rad), t (truth clock)");
  add("--servo-hz", opt.servo_hz, "H", "with --route: guide commands per simulated second\n(default 10)")
      ->check(tools::real_in(1, 1000));
  group = "ground truth";
  add("--truth", opt.truth_path, "FILE", "write one JSON line per tick: t, x, y, steer, turret (rad),\n"
      "v, vs, vr, odom_x, odom_y, timed_out, bumpers");
  add("--truth-hz", opt.truth_hz, "H", "ticks per second of the truth log (default 50)")->check(tools::real_in(0.1, 10000));
  group = "faults";
  add("--drop-bytes", faults.drop_bytes, "P", "lose each reply byte with probability P")->check(tools::real_in(0, 1));
  add("--flip-bits", faults.flip_bits, "P", "flip one bit of each reply byte with probability P")
      ->check(tools::real_in(0, 1));
  add("--delay-ms", faults.delay_ms, "D", "delay every reply by D ms")->check(tools::whole_in(0, 60000));
  add("--hangup-at", faults.hangup_at_s, "S", "close the pty S seconds after start ...")->check(tools::real_in(0, 1e6));
  add("--hangup-for", faults.hangup_for_s, "S", "... and bring it back S seconds later (default 1)")
      ->check(tools::real_in(0, 1e6));
  add("--inject", opt.inject, "FIFO", "make FIFO and inject a fault for each line written to it:\n"
      "hangup S (the pty closed for S s), camera-stall S (no\n"
      "frames for S s), bumper S (bumper 0 closed for S s while\n"
      "the robot drives on); logged as 'nomad-sim: injected ...\n"
      "at t=T s' (T on the truth log's clock)");
  group = "other";
  add("--duration", opt.duration, "S", "exit after S seconds (default 0: until signalled)")
      ->check(tools::real_in(0, 1e9));
  app.set_help_flag("-h,--help", "this text")->group(group);
  if (auto code = tools::parse(app, argc, argv)) return code;
  if (opt.socket_path.empty()) opt.socket_path = "/tmp/nomad-sim-" + std::to_string(getpid()) + ".camera";
  mc.start_heading_rad = opt.start_heading_deg * std::numbers::pi / 180.0;
  opt.effects.seed = mc.seed + 31;
  for (const CLI::Option* o : start) opt.start_given = opt.start_given || o->count() > 0;
  opt.fps_given = fps->count() > 0;
  return std::nullopt;
}

// Rounds to a fixed number of decimals so that the logs carry the precision
// that means something, not the float's noise.
double fixed(double v, int decimals) {
  const double scale = std::pow(10.0, decimals);
  return std::round(v * scale) / scale;
}

nlohmann::ordered_json truth_line(const sim::Truth& t) {
  return {{"t", fixed(t.t, 4)},           {"x", fixed(t.x_m, 6)},          {"y", fixed(t.y_m, 6)},
          {"steer", fixed(t.steer_rad, 6)}, {"turret", fixed(t.turret_rad, 6)}, {"v", fixed(t.v_trans_mps, 6)},
          {"vs", fixed(t.v_steer_radps, 6)}, {"vr", fixed(t.v_turret_radps, 6)}, {"odom_x", fixed(t.odom_x_m, 6)},
          {"odom_y", fixed(t.odom_y_m, 6)}, {"timed_out", t.timed_out},     {"bumpers", t.bumpers},
          {"cmd_v", fixed(t.cmd_trans_mps, 6)}};
}

// A recorded frame's ground truth and odometry (poses.jsonl, after the
// recorder's frame, file and stamp_ns).
nlohmann::ordered_json pose_line(const sim::Truth& t, const sim::CameraPose& pose) {
  nlohmann::ordered_json R = nlohmann::ordered_json::array();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) R.push_back(fixed(pose.R_wc(r, c), 9));
  return {{"t", fixed(t.t, 4)},
          {"x", fixed(t.x_m, 6)},
          {"y", fixed(t.y_m, 6)},
          {"steer", fixed(t.steer_rad, 6)},
          {"turret", fixed(t.turret_rad, 6)},
          {"camera_position", {fixed(pose.position[0], 6), fixed(pose.position[1], 6), fixed(pose.position[2], 6)}},
          {"R_wc", R},
          {"odom_x", fixed(t.odom_x_m, 6)},
          {"odom_y", fixed(t.odom_y_m, 6)}};
}

std::atomic<bool> g_stop{false};
void on_signal(int) { g_stop = true; }

double seconds_since(int64_t start) { return static_cast<double>(rt::now_ns() - start) / rt::kNsPerSec; }

// --route: the guide drives the route in simulated time through SimLoop and
// every delivered frame is recorded; returns the exit code.
int record_route(const Options& opt, const sim::World& world, const pipeline::CameraModel& camera) {
  const sim::Route* route = world.route(opt.route);
  if (!route) {
    std::string names;
    for (const sim::Route& r : world.routes) names += (names.empty() ? "" : ", ") + r.name;
    std::fprintf(stderr, "nomad-sim: %s has no route '%s' (routes: %s)\n", world.file.c_str(), opt.route.c_str(),
                 names.empty() ? "none" : names.c_str());
    return 2;
  }
  sim::SimLoopConfig config;
  config.robot = opt.robot;
  if (!opt.start_given) {
    config.robot.start_x_m = route->start_x;
    config.robot.start_y_m = route->start_y;
    config.robot.start_heading_rad = route->start_heading_rad;
  }
  config.effects = opt.effects;
  config.camera_hz = opt.fps_given ? opt.fps : 15.0;
  config.servo_hz = opt.servo_hz;
  config.colour = opt.colour;
  config.supersample = opt.supersample;
  sim::Recorder recorder;
  if (auto st = recorder.open(opt.record_dir); !st) {
    std::fprintf(stderr, "nomad-sim: %s\n", st.error().message.c_str());
    return 1;
  }
  sim::SimLoop loop(world, camera, config);
  sim::Guide guide(*route, config.driver);
  std::fprintf(stderr, "nomad-sim: world '%s', route '%s' (%.1f m), camera %dx%d at %.1f fps, guide at %.1f Hz\n",
               world.name.c_str(), route->name.c_str(), route->length_m(), camera.width, camera.height,
               config.camera_hz, config.servo_hz);
  const int64_t wall_start = rt::now_ns();
  std::string pending_mark;  // pressed, not yet on a recorded frame
  sim::PlanPath path{{}, cv::Scalar(0, 0, 220), 2, "guided run (truth)"};
  uint64_t frames = 0, marks = 0;
  bool done = false;
  // Ten minutes of simulated time is far beyond any shipped route.
  constexpr double kGiveUpS = 1200.0;
  while (!done && !g_stop && loop.t() < kGiveUpS) {
    loop.step();
    const sim::SimTruth truth = loop.truth();
    if (loop.servo_tick()) {
      const sim::Truth& r = truth.robot;
      if (!opt.plot.empty()) path.points.emplace_back(r.x_m, r.y_m);
      const sim::GuideCommand g = guide.update(r.x_m, r.y_m, r.steer_rad, r.turret_rad, loop.t());
      loop.command(g.trans_mps, g.steer_radps, g.turret_radps);
      if (!g.mark.empty()) {
        pending_mark = g.mark;
        ++marks;
        std::fprintf(stderr, "nomad-sim: t=%.1f s MARK %s at (%.2f, %.2f)\n", loop.t(), pending_mark.c_str(), r.x_m,
                     r.y_m);
      }
      done = g.done;
    }
    if (loop.frame_ready()) {
      // The odometry fields are what navd would read off the wire; x, y,
      // camera_position and R_wc are the truth, for scoring.
      const fio::RobotState& odom = loop.odometry();
      nlohmann::ordered_json line = pose_line(loop.frame_truth().robot, loop.frame_truth().camera);
      line["t"] = fixed(static_cast<double>(loop.frame_stamp_ns()) * 1e-9, 4);
      line["steer"] = fixed(odom.steer_rad, 6);
      line["turret"] = fixed(odom.turret_rad, 6);
      line["odom_x"] = fixed(odom.x_m, 6);
      line["odom_y"] = fixed(odom.y_m, 6);
      if (!pending_mark.empty()) line["mark"] = pending_mark;
      pending_mark.clear();
      recorder.write(config.colour ? loop.bgr() : loop.grey(), loop.frame_seq(), loop.frame_stamp_ns(), line);
      ++frames;
    }
  }
  const double wall = seconds_since(wall_start);
  std::fprintf(stderr,
               "nomad-sim: route '%s' %s after %.1f s simulated: %llu frames, %llu marks, %llu bumper contacts; "
               "%.1f s wall clock (%.0f frames/s)\n",
               route->name.c_str(), done ? "done" : "NOT done", loop.t(), static_cast<unsigned long long>(frames),
               static_cast<unsigned long long>(marks), static_cast<unsigned long long>(loop.contacts()), wall,
               static_cast<double>(frames) / std::max(wall, 1e-9));
  if (!opt.plot.empty()) {
    if (!cv::imwrite(opt.plot, sim::Plan(world).draw({path}))) {
      std::fprintf(stderr, "nomad-sim: cannot write %s\n", opt.plot.c_str());
      return 1;
    }
    std::fprintf(stderr, "nomad-sim: wrote %s\n", opt.plot.c_str());
  }
  if (!done) return 1;
  return loop.contacts() == 0 ? 0 : 1;
}

// --plot with --paths: every file's true path over the plan; the exit code.
int plot_paths(const Options& opt, const sim::World& world) {
  // The taught path first and thick, repeated runs over it in turn.
  static const cv::Scalar kColours[] = {{0, 0, 200},   {220, 120, 0}, {0, 160, 0},    {0, 140, 255},
                                        {160, 0, 160}, {140, 140, 0}, {80, 80, 220}, {0, 90, 160}};
  std::vector<sim::PlanPath> paths;
  for (std::size_t i = 0; i < opt.paths.size(); ++i) {
    const std::string& file = opt.paths[i];
    std::FILE* f = std::fopen(file.c_str(), "r");
    if (!f) {
      std::perror(("nomad-sim: " + file).c_str());
      return 1;
    }
    std::string label = file.substr(file.find_last_of('/') + 1);
    label = label.substr(0, label.find('.'));
    sim::PlanPath path{{}, kColours[i % std::size(kColours)], i == 0 ? 4 : 2, label};
    char buf[4096];
    for (int n = 1; std::fgets(buf, sizeof buf, f); ++n) {
      const auto j = nlohmann::json::parse(buf, nullptr, false);
      if (!j.is_object() || !j.contains("x") || !j.contains("y") || !j["x"].is_number() || !j["y"].is_number()) {
        std::fprintf(stderr, "nomad-sim: %s:%d: not a JSON object with numbers x and y\n", file.c_str(), n);
        std::fclose(f);
        return 1;
      }
      path.points.emplace_back(j["x"].get<double>(), j["y"].get<double>());
    }
    std::fclose(f);
    std::fprintf(stderr, "nomad-sim: %s: %zu points\n", file.c_str(), path.points.size());
    paths.push_back(std::move(path));
  }
  if (!cv::imwrite(opt.plot, sim::Plan(world).draw(paths))) {
    std::fprintf(stderr, "nomad-sim: cannot write %s\n", opt.plot.c_str());
    return 1;
  }
  std::fprintf(stderr, "nomad-sim: wrote %s\n", opt.plot.c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  Options opt;
  if (auto code = parse_command_line(argc, argv, opt)) return *code;
  sim::RobotModelConfig& mc = opt.robot;
  const sim::Faults& faults = opt.faults;
  std::optional<sim::World> world;
  pipeline::CameraModel camera;
  if (!opt.world_path.empty()) {
    auto w = sim::load_world(opt.world_path);
    if (!w) {
      std::fprintf(stderr, "nomad-sim: %s\n", w.error().message.c_str());
      return 1;
    }
    world = std::move(*w);
    if (!opt.camera_path.empty()) {
      auto c = pipeline::load_camera(opt.camera_path);
      if (!c) {
        std::fprintf(stderr, "nomad-sim: %s\n", c.error().message.c_str());
        return 1;
      }
      camera = *c;
    }
    if (!opt.start_given) {
      mc.start_x_m = world->start_x;
      mc.start_y_m = world->start_y;
      mc.start_heading_rad = world->start_heading_rad;
    }
  }
  if (!opt.paths.empty()) {
    if (!world || opt.plot.empty()) {
      std::fprintf(stderr, "nomad-sim: --paths needs --world and --plot\n");
      return 2;
    }
    return plot_paths(opt, *world);
  }
  const sim::Route* route = nullptr;
  if (!opt.route.empty() && world) {
    if (!(route = world->route(opt.route))) {
      std::string names;
      for (const sim::Route& r : world->routes) names += (names.empty() ? "" : ", ") + r.name;
      std::fprintf(stderr, "nomad-sim: %s has no route '%s' (routes: %s)\n", world->file.c_str(), opt.route.c_str(),
                   names.empty() ? "none" : names.c_str());
      return 2;
    }
  }
  if (!opt.operate.empty() && !route) {
    std::fprintf(stderr, "nomad-sim: --operate needs --world and --route\n");
    return 2;
  }
  if (!opt.marks_out.empty() && opt.operate.empty()) {
    std::fprintf(stderr, "nomad-sim: --marks-out needs --operate\n");
    return 2;
  }
  if (!opt.route.empty() && opt.operate.empty()) {
    if (!world || opt.record_dir.empty()) {
      std::fprintf(stderr, "nomad-sim: --route needs --world and --record (or --operate)\n");
      return 2;
    }
    std::signal(SIGTERM, on_signal);
    std::signal(SIGINT, on_signal);
    return record_route(opt, *world, camera);
  }
  if (route && !opt.start_given) {
    // The guide teaches the route from its start.
    mc.start_x_m = route->start_x;
    mc.start_y_m = route->start_y;
    mc.start_heading_rad = route->start_heading_rad;
  }
  if (const std::string& snap = opt.snapshot; !snap.empty()) {
    if (!world) {
      std::fprintf(stderr, "nomad-sim: --snapshot needs --world\n");
      return 2;
    }
    sim::Renderer renderer(*world, camera, std::max(2, opt.supersample));
    cv::Mat frame(camera.height, camera.width, CV_8UC3);
    renderer.render(sim::camera_pose(camera, mc.start_x_m, mc.start_y_m, mc.start_heading_rad), frame);
    if (!cv::imwrite(snap, frame)) {
      std::fprintf(stderr, "nomad-sim: cannot write %s\n", snap.c_str());
      return 1;
    }
    std::fprintf(stderr, "nomad-sim: wrote %s\n", snap.c_str());
    return 0;
  }
  FILE* truth = nullptr;
  if (!opt.truth_path.empty() && !(truth = std::fopen(opt.truth_path.c_str(), "w"))) {
    std::perror(("nomad-sim: " + opt.truth_path).c_str());
    return 1;
  }
  std::signal(SIGTERM, on_signal);
  std::signal(SIGINT, on_signal);
  std::signal(SIGPIPE, SIG_IGN);

  sim::PtyLink link(opt.baud, faults, mc.seed + 17, opt.link_path);
  std::string error;
  const std::string pty = link.open(error);
  if (pty.empty()) {
    std::fprintf(stderr, "nomad-sim: %s\n", error.c_str());
    return 1;
  }
  std::printf("pty: %s\n", pty.c_str());
  std::fflush(stdout);

  sim::RobotModel model(mc);
  std::mutex mu;
  const int64_t start = rt::now_ns();
  // Lets a test put its own events (a request sent, a thread stopped) on the truth log's clock.
  std::fprintf(stderr, "nomad-sim: truth clock: t = 0 at CLOCK_MONOTONIC %lld ns\n", static_cast<long long>(start));

  // Injected faults (--inject), set by the injector thread.
  std::atomic<int64_t> camera_stalled_until_ns{0};
  std::atomic<double> hangup_request_s{0.0};
  std::atomic<double> bumper_release_t{-1.0};

  sim::CameraStream stream;
  sim::Recorder recorder;
  std::thread render;
  if (world) {
    std::vector<sim::RobotModel::Segment> segments;
    for (const auto& w : world->walls) segments.push_back({w.a.x, w.a.y, w.b.x, w.b.y});
    model.set_walls(std::move(segments));
    if (auto st = stream.listen(opt.socket_path); !st) {
      std::fprintf(stderr, "nomad-sim: %s\n", st.error().message.c_str());
      return 1;
    }
    if (!opt.record_dir.empty()) {
      if (auto st = recorder.open(opt.record_dir); !st) {
        std::fprintf(stderr, "nomad-sim: %s\n", st.error().message.c_str());
        return 1;
      }
    }
    std::printf("camera: %s\n", opt.socket_path.c_str());
    std::fflush(stdout);
    std::fprintf(stderr, "nomad-sim: world '%s' (%zu walls, %zu markers), camera %dx%d at %.1f fps\n",
                 world->name.c_str(), world->walls.size(), world->overlays.size(), camera.width, camera.height, opt.fps);
    render = std::thread([&] {
      sim::Renderer renderer(*world, camera, opt.supersample);
      sim::SensorEffects effects(opt.effects);
      cv::Mat frame(camera.height, camera.width, opt.colour ? CV_8UC3 : CV_8UC1);
      const int64_t period = static_cast<int64_t>(rt::kNsPerSec / opt.fps);
      int64_t next = rt::now_ns();
      uint64_t seq = 0;
      while (!g_stop) {
        next += period;
        rt::sleep_until(next);
        if (rt::now_ns() < camera_stalled_until_ns.load()) continue;
        sim::Truth t;
        {
          std::lock_guard<std::mutex> lock(mu);
          model.step_to(seconds_since(start));
          t = model.truth();
        }
        const sim::CameraPose pose = sim::camera_pose(camera, t.x_m, t.y_m, t.turret_rad);
        renderer.render(pose, frame);
        const int64_t stamp = rt::now_ns();
        ++seq;
        if (!effects.apply(frame, t.t)) continue;
        stream.offer(frame, seq, stamp);
        if (recorder.enabled()) recorder.write(frame, seq, stamp, pose_line(t, pose));
      }
    });
  }

  // Physics and ground truth, independent of the host's command rate.
  std::thread physics([&] {
    const int64_t period = static_cast<int64_t>(rt::kNsPerSec / opt.truth_hz);
    int64_t next = start;
    uint64_t timeouts_seen = 0;
    while (!g_stop) {
      next += period;
      rt::sleep_until(next);
      sim::Truth t;
      uint64_t timeouts = 0;
      {
        std::lock_guard<std::mutex> lock(mu);
        model.step_to(seconds_since(start));
        if (const double release = bumper_release_t.load(); release >= 0 && model.truth().t >= release) {
          model.press_bumpers(0);
          bumper_release_t = -1.0;
        }
        t = model.truth();
        timeouts = model.motion_timeouts();
      }
      if (timeouts != timeouts_seen) {
        std::fprintf(stderr, "nomad-sim: motion timeout (%u s without a command): robot stopped\n",
                     static_cast<unsigned>(model.conf_timeout_s()));
        timeouts_seen = timeouts;
      }
      if (truth) {
        std::fprintf(truth, "%s\n", truth_line(t).dump().c_str());
        std::fflush(truth);
      }
    }
  });

  // --inject: one fault per line, at once.
  std::thread injector;
  int inject_fd = -1;
  if (!opt.inject.empty()) {
    ::unlink(opt.inject.c_str());
    // Held open for reading and writing: a writer closing it is no end of file.
    if (::mkfifo(opt.inject.c_str(), 0600) != 0 ||
        (inject_fd = ::open(opt.inject.c_str(), O_RDWR | O_NONBLOCK | O_CLOEXEC)) < 0) {
      std::perror(("nomad-sim: --inject " + opt.inject).c_str());
      return 1;
    }
    injector = std::thread([&] {
      std::string pending;
      while (!g_stop) {
        pollfd p{inject_fd, POLLIN, 0};
        if (poll(&p, 1, 100) <= 0) continue;
        char buf[256];
        const ssize_t n = read(inject_fd, buf, sizeof buf);
        if (n <= 0) continue;
        pending.append(buf, static_cast<std::size_t>(n));
        for (std::size_t nl; (nl = pending.find('\n')) != std::string::npos; pending.erase(0, nl + 1)) {
          std::istringstream line(pending.substr(0, nl));
          std::string what;
          double seconds = -1.0;
          line >> what >> seconds;
          const double now = seconds_since(start);
          if (!(seconds > 0 && seconds < 1e6) || (what != "hangup" && what != "camera-stall" && what != "bumper")) {
            std::fprintf(stderr, "nomad-sim: --inject: ignored '%s' (want: hangup S, camera-stall S or bumper S)\n",
                         pending.substr(0, nl).c_str());
            continue;
          }
          // A hang-up is logged by the link loop when it closes the pty: on a
          // loaded machine that can be a while after the request, and the
          // robot takes commands until then.
          if (what != "hangup")
            std::fprintf(stderr, "nomad-sim: injected %s for %.2f s at t=%.4f s\n", what.c_str(), seconds, now);
          if (what == "hangup") {
            hangup_request_s = seconds;
          } else if (what == "camera-stall") {
            camera_stalled_until_ns = rt::now_ns() + static_cast<int64_t>(seconds * rt::kNsPerSec);
          } else {
            std::lock_guard<std::mutex> lock(mu);
            model.step_to(now);
            model.press_bumpers(1u);
            bumper_release_t = now + seconds;
          }
        }
      }
    });
  }

  // The guide as navd's operator, beside the robot: it sees the truth.
  std::atomic<int> operator_exit{0};
  std::thread guide;
  if (route) {
    guide = std::thread([&] {
      sim::OperatorConfig oc;
      oc.socket = opt.operate;
      oc.marks_out = opt.marks_out;
      sim::Operator op(*route, oc, [&] {
        std::lock_guard<std::mutex> lock(mu);
        model.step_to(seconds_since(start));
        const sim::Truth t = model.truth();
        return sim::TruePose{t.t, t.x_m, t.y_m, t.steer_rad, t.turret_rad};
      }, g_stop);
      const sim::OperatorResult r = op.run();
      if (!r.ok) {
        std::fprintf(stderr, "nomad-sim: operator: teaching route '%s' failed: %s\n", route->name.c_str(),
                     r.error.c_str());
        operator_exit = 1;
        g_stop = true;
        return;
      }
      std::printf("taught: route %s, %d marks, %d junctions accepted, %d rejected, %lld key scenes, "
                  "t %.2f to %.2f s\n", route->name.c_str(), r.marks, r.junctions_accepted, r.junctions_rejected,
                  static_cast<long long>(r.key_scenes), r.teach_start_t, r.teach_stop_t);
      std::fflush(stdout);
      std::fprintf(stderr, "nomad-sim: operator: route '%s' taught (%d refusals on the way, %d "
                   "proposals withdrawn before the answer); still serving the robot\n",
                   route->name.c_str(), r.refusals, r.junctions_withdrawn);
    });
  }

  nomad::Decoder decoder;
  uint64_t commands = 0, naks = 0, rejected = 0;
  bool hung_up = false;
  while (!g_stop) {
    const double now = seconds_since(start);
    if (opt.duration > 0 && now >= opt.duration) break;
    const double injected_hangup_s = hangup_request_s.exchange(0.0);
    if (injected_hangup_s > 0 || (faults.hangup_at_s > 0 && !hung_up && now >= faults.hangup_at_s)) {
      const double for_s = injected_hangup_s > 0 ? injected_hangup_s : faults.hangup_for_s;
      if (injected_hangup_s == 0) std::fprintf(stderr, "nomad-sim: injected hang-up for %.2f s\n", for_s);
      // An --inject line is logged in its own command word ("hangup"), as
      // camera-stall and bumper are: the fault tests find it by that word.
      else std::fprintf(stderr, "nomad-sim: injected hangup for %.2f s at t=%.4f s\n", for_s, seconds_since(start));
      link.close();
      hung_up = hung_up || injected_hangup_s == 0;
      rt::sleep_until(rt::now_ns() + static_cast<int64_t>(for_s * rt::kNsPerSec));
      const std::string again = link.open(error);
      if (again.empty()) {
        std::fprintf(stderr, "nomad-sim: %s\n", error.c_str());
        break;
      }
      decoder.reset();
      std::printf("pty: %s\n", again.c_str());
      std::fflush(stdout);
      continue;
    }
    pollfd p{link.master_fd(), POLLIN, 0};
    if (poll(&p, 1, 20) <= 0 || !(p.revents & POLLIN)) continue;
    uint8_t buf[512];
    const ssize_t n = read(link.master_fd(), buf, sizeof buf);
    if (n <= 0) continue;
    const int64_t arrived = rt::now_ns();
    decoder.feed(
        buf, static_cast<std::size_t>(n),
        [&](const nomad::Packet& cmd) {
          ++commands;
          // The command's bytes would still be on the wire: wait them out.
          rt::sleep_until(arrived + static_cast<int64_t>(link.line_seconds(cmd.size + nomad::kOverhead) * rt::kNsPerSec));
          sim::Action act;
          {
            std::lock_guard<std::mutex> lock(mu);
            act = model.handle(cmd, seconds_since(start));
          }
          while (!act.nak && act.reply_not_before > seconds_since(start) && !g_stop) {
            {
              std::lock_guard<std::mutex> lock(mu);
              model.step_to(seconds_since(start));
              if (act.wait_axes && model.axes_still(act.axes)) break;
            }
            rt::sleep_until(rt::now_ns() + 5 * rt::kNsPerMs);
          }
          nomad::Packet reply;
          if (act.nak) {
            ++naks;
            reply.type = nomad::kNak;
          } else {
            std::lock_guard<std::mutex> lock(mu);
            reply = model.reply(cmd.type);
          }
          uint8_t frame[nomad::kMaxFrame];
          link.send(frame, nomad::encode(reply, frame));
        },
        [&](nomad::Reject, std::size_t) { ++rejected; });
  }
  g_stop = true;
  if (injector.joinable()) injector.join();
  if (inject_fd >= 0) {
    ::close(inject_fd);
    ::unlink(opt.inject.c_str());
  }
  if (guide.joinable()) guide.join();
  physics.join();
  if (render.joinable()) render.join();
  if (world)
    std::fprintf(stderr, "nomad-sim: %llu frames sent, %llu dropped (client busy or absent)\n",
                 static_cast<unsigned long long>(stream.sent()), static_cast<unsigned long long>(stream.dropped_busy()));
  if (truth) std::fclose(truth);
  std::fprintf(stderr, "nomad-sim: %llu commands, %llu NAKs, %llu rejected frames, %llu bytes dropped, %llu flipped\n",
               static_cast<unsigned long long>(commands), static_cast<unsigned long long>(naks),
               static_cast<unsigned long long>(rejected), static_cast<unsigned long long>(link.bytes_dropped()),
               static_cast<unsigned long long>(link.bytes_flipped()));
  return operator_exit;
}
