// navd: the onboard teach-and-repeat navigation daemon. Runs in the
// foreground (systemd Type=notify); SIGTERM or SIGINT stop it in order,
// servo first.
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <CLI/CLI.hpp>
#include <opencv2/core/utility.hpp>

#include <algorithm>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

#include "fio/camera_source.hpp"
#include "fio/nomad_driver.hpp"
#include "pipeline/config.hpp"
#include "pipeline/control_server.hpp"
#include "pipeline/daemon.hpp"
#include "pipeline/operator_control.hpp"
#include "pipeline/operator_input.hpp"
#include "pipeline/route_navigator.hpp"
#include "rt/clock.hpp"

namespace {

constexpr const char* kDescription = R"(navd drives a Nomad 200 by vision-only teach-and-repeat navigation.

Without --config: a dry run (synthetic camera, no robot). robot.port in the
configuration names the Nomad 200's serial line (or nomad-sim's pty). On exit
navd prints its loop statistics (wake latency, execution time, overruns) to
standard output. Logs go to standard error.)";

// --duration is converted to nanoseconds: beyond this it would overflow.
constexpr double kMaxDurationS = 1e8;

// The camera model teaching and repeating work with: the calibration file,
// which must match the configured frame size, or the Nomad camera's nominal
// model scaled to that size.
rt::Result<pipeline::CameraModel> camera_model(const pipeline::NavdConfig& config) {
  const pipeline::CameraConfig& cc = config.camera;
  const std::string file = config.file.empty() ? "(defaults)" : config.file;
  if (cc.calibration.empty()) {
    pipeline::CameraModel m;
    const double sx = static_cast<double>(cc.width) / m.width, sy = static_cast<double>(cc.height) / m.height;
    m.K = cv::Matx33d(m.K(0, 0) * sx, 0, (m.K(0, 2) + 0.5) * sx - 0.5, 0, m.K(1, 1) * sy, (m.K(1, 2) + 0.5) * sy - 0.5,
                      0, 0, 1);
    m.width = cc.width;
    m.height = cc.height;
    return m;
  }
  auto m = pipeline::load_camera(cc.calibration);
  if (!m) return rt::make_error(file + ": key 'camera.calibration': " + m.error().message);
  if (m->width != cc.width || m->height != cc.height)
    return rt::make_error(file + ": key 'camera.calibration' (" + cc.calibration + ") is for " +
                          std::to_string(m->width) + "x" + std::to_string(m->height) +
                          " images but keys 'camera.width'/'camera.height' say " + std::to_string(cc.width) + "x" +
                          std::to_string(cc.height));
  return m;
}

// The navigator over the configured map file. With a configuration a map
// that cannot be opened stops navd (an operator would teach into nothing);
// a dry run without one goes on holding still.
rt::Result<std::unique_ptr<pipeline::Navigator>> make_navigator(const pipeline::NavdConfig& config,
                                                                std::string& map_name) {
  auto camera = camera_model(config);
  if (!camera) return camera.error();
  pipeline::RouteNavigatorConfig rc;
  rc.map_file = config.map.file;
  rc.camera = *camera;
  rc.teacher.teach.appear_frames = config.teach.appear_frames;
  rc.teacher.teach.disappear_frames = config.teach.disappear_frames;
  if (config.teach.auto_confirm_score >= 0) rc.teacher.teach.auto_confirm_score = config.teach.auto_confirm_score;
  rc.teacher.search.colour_rectangles = config.search.colour_rectangles;
  rc.repeat.max_off_trail_m = config.repeat.max_off_trail_m;
  rc.repeat.refind_max_apart_m = config.repeat.refind_max_apart_m;
  rc.no_progress_s = config.repeat.no_progress_s;
  // An older map's upgrade happens at teach start (MapJournal::prepare, on the navigator's worker).
  rc.journal.log = [](const std::string& note) { spdlog::info("map: {}", note); };
  // A big map is usable for teach start, repeat and where only once its
  // templates are decoded (status shows map_loading until then).
  const int64_t opened_ns = rt::now_ns();
  rc.decoded = [opened_ns](std::size_t done, std::size_t of) {
    if (done == of)
      spdlog::info("map: loaded: the templates and thumbnails of {} key scenes decoded, {:.0f} ms after the open began",
                   of, static_cast<double>(rt::now_ns() - opened_ns) / rt::kNsPerMs);
  };
  std::string recovery;
  auto nav = pipeline::RouteNavigator::open(rc, recovery);
  if (!nav) {
    const std::string what = (config.file.empty() ? std::string("(defaults)") : config.file) +
                             ": key 'map.file': " + nav.error().message;
    if (!config.file.empty()) return rt::make_error(what);
    spdlog::warn("{}; dry run goes on without a map (it can neither teach nor repeat)", what);
    return std::unique_ptr<pipeline::Navigator>(std::make_unique<pipeline::HoldStillNavigator>());
  }
  const mapstore::Map& map = (*nav)->map();
  spdlog::info("map: {}: {} key scenes, {} sequences, {} locations, {} places", config.map.file,
               map.key_scenes.size(), map.sequences.size(), map.locations.size(), map.places.size());
  if (!recovery.empty()) spdlog::warn("map: recovered: {}", recovery);
  map_name = config.map.file;
  return std::unique_ptr<pipeline::Navigator>(std::move(*nav));
}

}  // namespace

int main(int argc, char** argv) {
  // Signals are taken synchronously by the control thread; block them from the
  // first instruction, before any thread starts, so every thread inherits the mask.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  // OpenCV would hand parts of a frame's work to its own worker pool, whose
  // threads are neither pinned nor real-time: the tracking loop's work stays
  // on the tracking thread, where its priority and CPU were set.
  cv::setNumThreads(0);
  std::string config_path;
  double duration_s = 0.0;
  bool check_only = false;
  CLI::App app{kDescription, "navd"};
  app.set_version_flag("--version", std::string("navd ") + NAVD_VERSION);
  app.add_option("--config", config_path, "YAML configuration (see systemd/navd.yaml)")->check(CLI::ExistingFile);
  app.add_option("--duration", duration_s, "stop by itself after SECONDS (default: until SIGTERM/SIGINT)")
      ->type_name("SECONDS")
      ->check(CLI::Validator(
          [](const std::string& text) -> std::string {
            char* end = nullptr;
            const double v = std::strtod(text.c_str(), &end);
            if (end == text.c_str() || *end != '\0' || !std::isfinite(v) || v < 0 || v > kMaxDurationS)
              return "must be a number of seconds from 0 to " + std::to_string(static_cast<long>(kMaxDurationS)) +
                     ", got '" + text + "'";
            return {};
          },
          "SECONDS", "finite"));
  app.add_flag("--check-config", check_only, "validate the configuration and exit (0 = valid)");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);
    std::fprintf(stderr, "navd: %s\n(try navd --help)\n", e.what());
    return 2;
  }

  spdlog::set_default_logger(spdlog::stderr_color_mt("navd"));
  pipeline::NavdConfig config = pipeline::default_config();
  if (!config_path.empty()) {
    auto loaded = pipeline::load_config(config_path);
    if (!loaded) {
      std::fprintf(stderr, "navd: %s\n", loaded.error().message.c_str());
      return 1;
    }
    config = *loaded;
  }
  if (check_only) {
    std::printf("%s: valid\n", config_path.empty() ? "(defaults)" : config_path.c_str());
    return 0;
  }
  spdlog::set_level(spdlog::level::from_str(config.log_level));

  const pipeline::CameraConfig& cc = config.camera;
  const fio::CameraSpec spec{cc.width, cc.height, cc.fps,
                             cc.format == "bgr" ? rt::PixelFormat::Bgr8 : rt::PixelFormat::Gray8};
  if (cc.source != "synthetic" && cc.device.empty()) {
    std::fprintf(stderr, "navd: %s: key 'camera.device' must name the %s to read\n", config.file.c_str(),
                 cc.source == "v4l2" ? "V4L2 device" : cc.source == "sim" ? "simulator's camera socket"
                                                                          : "image directory or video file");
    return 1;
  }
  std::unique_ptr<fio::CameraSource> camera;
  if (cc.source == "synthetic") camera = fio::make_synthetic_source(spec);
  else if (cc.source == "v4l2") camera = fio::make_v4l2_source(cc.device, spec, cc.fourcc);
  else if (cc.source == "sequence") camera = fio::make_sequence_source(cc.device, spec);
  else camera = fio::make_stream_source(cc.device, spec);
  std::unique_ptr<fio::NomadDriver> robot;
  if (!config.robot.port.empty()) robot = std::make_unique<fio::NomadDriver>(config.robot.link);

  std::string map_name;
  auto navigator = make_navigator(config, map_name);
  if (!navigator) {
    std::fprintf(stderr, "navd: %s\n", navigator.error().message.c_str());
    return 1;
  }
  pipeline::Daemon daemon(config, std::move(camera), std::move(*navigator), std::move(robot));
  daemon.set_map_name(map_name);
  // The operator's socket. With a configuration it must open (an operator
  // would otherwise have no way in); a dry run without one goes on without.
  pipeline::control::ControlServer control;
  control.set_log([](std::string_view line) { spdlog::warn("control: {}", line); });
  if (auto opened = control.open(config.control_socket); !opened) {
    const std::string what = (config.file.empty() ? std::string("(defaults)") : config.file) +
                             ": key 'control.socket': " + opened.error().message;
    if (!config.file.empty()) {
      std::fprintf(stderr, "navd: %s\n", what.c_str());
      return 1;
    }
    spdlog::warn("{}; dry run goes on without a control socket", what);
  } else {
    if (!opened->empty()) spdlog::info("control: {}", *opened);
    spdlog::info("control: listening on {}", config.control_socket);
  }
  if (auto st = daemon.start(); !st) {
    spdlog::error("start-up failed: {}", st.error().message);
    return 1;
  }
  spdlog::info("navd {} running ({}){}", NAVD_VERSION, config_path.empty() ? "dry run" : config_path,
               duration_s > 0 ? fmt::format(" for {:g} s", duration_s) : "");

  pipeline::OperatorInput input(config.input);
  if (input.enabled())
    spdlog::info("input: buttons {}, gamepad {}", config.input.device.empty() ? "none" : config.input.device,
                 config.input.gamepad.empty() ? "none" : config.input.gamepad);
  const int64_t started = rt::now_ns();
  const int64_t tick_ns = daemon.supervise_period_ns();
  int64_t next_tick = started + tick_ns;
  const timespec no_wait{};
  const auto handler = [&daemon](const pipeline::control::ControlRequest& q) {
    return pipeline::handle_request(daemon, q);
  };
  for (;;) {
    const int64_t now = rt::now_ns();
    if (duration_s > 0 && now - started >= static_cast<int64_t>(duration_s * rt::kNsPerSec)) break;
    // The control thread waits on the socket; signals are looked at between
    // waits, which are short enough that SIGTERM is taken within 50 ms.
    const int wait_ms = static_cast<int>(std::clamp<int64_t>((next_tick - now) / rt::kNsPerMs, 0, 50));
    // The wait also ends when a button is pressed, so STOP is acted on at once.
    if (control.is_open()) {
      if (auto st = control.poll_once(wait_ms, handler, input.fds()); !st)
        spdlog::error("control: {}", st.error().message);
    } else {
      rt::sleep_until(now + wait_ms * rt::kNsPerMs);
    }
    input.step(daemon, rt::now_ns());
    const int sig = sigtimedwait(&signals, nullptr, &no_wait);
    if (sig == SIGTERM || sig == SIGINT) {
      spdlog::info("{}: stopping", strsignal(sig));
      break;
    }
    if (rt::now_ns() >= next_tick) {
      daemon.supervise();
      next_tick = std::max(next_tick + tick_ns, rt::now_ns());
    }
  }
  daemon.stop();
  control.close();
  std::fputs(daemon.stats_table().c_str(), stdout);
  return 0;
}
