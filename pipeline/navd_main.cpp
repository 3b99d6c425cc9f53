// navd: the onboard teach-and-repeat navigation daemon. Runs in the
// foreground (systemd Type=notify); SIGTERM or SIGINT stop it in order,
// servo first.
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

#include "fio/camera_source.hpp"
#include "fio/nomad_driver.hpp"
#include "pipeline/config.hpp"
#include "pipeline/daemon.hpp"
#include "rt/clock.hpp"

namespace {

constexpr const char* kUsage = R"(usage: navd [--config FILE] [--duration SECONDS] [--check-config]

navd drives a Nomad 200 by vision-only teach-and-repeat navigation.

options:
  --config FILE        YAML configuration (see systemd/navd.yaml); without it,
                       a dry run: synthetic camera, no robot. robot.port
                       names the Nomad 200's serial line (or nomad-sim's pty)
  --duration SECONDS   stop by itself after SECONDS (default: run until
                       SIGTERM/SIGINT)
  --check-config       validate the configuration and exit (0 = valid)
  --help               this text
  --version            print the version

On exit navd prints its loop statistics (wake latency, execution time,
overruns) to standard output. Logs go to standard error.
)";

int usage_error(const std::string& what) {
  std::fprintf(stderr, "navd: %s\n(try navd --help)\n", what.c_str());
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  std::string config_path;
  double duration_s = 0.0;
  bool check_only = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--help" || a == "-h") {
      std::fputs(kUsage, stdout);
      return 0;
    } else if (a == "--version") {
      std::printf("navd %s\n", NAVD_VERSION);
      return 0;
    } else if (a == "--config") {
      if (++i >= argc) return usage_error("--config needs a file");
      config_path = argv[i];
    } else if (a == "--duration") {
      if (++i >= argc) return usage_error("--duration needs a number of seconds");
      char* end = nullptr;
      duration_s = std::strtod(argv[i], &end);
      if (end == argv[i] || *end != '\0' || duration_s < 0)
        return usage_error(std::string("--duration: '") + argv[i] + "' is not a non-negative number");
    } else if (a == "--check-config") {
      check_only = true;
    } else {
      return usage_error("unknown argument '" + a + "'");
    }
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
  if (!config.robot.port.empty()) {
    fio::DriverConfig dc;
    dc.baud = config.robot.baud;
    dc.motion_timeout_s = config.robot.motion_timeout_s;
    dc.max_trans_mps = config.robot.max_trans_mps;
    dc.max_steer_radps = config.robot.max_steer_radps;
    dc.max_turret_radps = config.robot.max_turret_radps;
    robot = std::make_unique<fio::NomadDriver>(dc);
  }

  // Signals are taken synchronously by the control thread; block them before
  // any thread starts so every thread inherits the mask.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  pipeline::Daemon daemon(config, std::move(camera), std::make_unique<pipeline::HoldStillNavigator>(),
                          std::move(robot));
  if (auto st = daemon.start(); !st) {
    spdlog::error("start-up failed: {}", st.error().message);
    return 1;
  }
  spdlog::info("navd {} running ({}){}", NAVD_VERSION, config_path.empty() ? "dry run" : config_path,
               duration_s > 0 ? " for " + std::to_string(duration_s) + " s" : "");

  const int64_t started = rt::now_ns();
  const int64_t tick_ns = daemon.supervise_period_ns();
  int64_t next_tick = started + tick_ns;
  for (;;) {
    const int64_t now = rt::now_ns();
    if (duration_s > 0 && now - started >= static_cast<int64_t>(duration_s * rt::kNsPerSec)) break;
    const timespec wait = rt::to_timespec(std::max<int64_t>(0, next_tick - now));
    const int sig = sigtimedwait(&signals, nullptr, &wait);
    if (sig == SIGTERM || sig == SIGINT) {
      spdlog::info("{}: stopping", strsignal(sig));
      break;
    }
    if (rt::now_ns() >= next_tick) {
      daemon.supervise();
      next_tick += tick_ns;
    }
  }
  daemon.stop();
  std::fputs(daemon.stats_table().c_str(), stdout);
  return 0;
}
