// nomad-sim: a simulated Nomad 200 as a separate process. It creates a pty,
// prints "pty: /dev/pts/N" as the first line of standard output, and serves
// the robot side of the host protocol on it, with synchro-drive kinematics,
// noisy odometry, the motion timeout, line-rate emulation, fault injection
// and a ground-truth log. Logs go to standard error.
#include <poll.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <mutex>
#include <numbers>
#include <optional>
#include <string>
#include <thread>

#include <opencv2/imgcodecs.hpp>

#include "camera_stream.hpp"
#include "cli_args.hpp"
#include "fio/nomad_protocol.hpp"
#include "pty_link.hpp"
#include "renderer.hpp"
#include "robot_model.hpp"
#include "rt/clock.hpp"
#include "sensor_effects.hpp"

namespace {

namespace nomad = fio::nomad;

constexpr const char* kUsage = R"(usage: nomad-sim [flags]

A simulated Nomad 200 that speaks the robot side of the host protocol on a
pty. First line of standard output: "pty: /dev/pts/N" (printed again, with a
new N, after an injected hang-up). With --world it also renders what the
turret camera sees and serves the frames on a Unix socket, announced on the
second line as "camera: PATH". Runs until SIGTERM/SIGINT or --duration.

line:
  --baud B            emulated line rate: each byte takes 10/B s (default 9600;
                      0 = no emulation, bytes go as fast as the pty takes them)
  --link PATH         also make a symlink PATH -> the pty (follows hang-ups)
robot:
  --start-x M         start position x in metres (default 0)
  --start-y M         start position y in metres (default 0)
  --start-heading DEG start steering and turret heading (default 0)
  --odom-noise F      odometry distance noise, metres per sqrt(metre) (default 0)
  --odom-slip F       wheel slip: odometry reads (1+F) x the true distance (default 0)
  --seed N            random seed for noise and faults (default 1)
world and camera:
  --world FILE        a world file (tools/nomad-sim/worlds/); walls stop the
                      robot and set its bumper bits; the start pose comes from
                      the world unless --start-* is given
  --camera FILE       OpenCV calibration YAML with the turret mount
                      (default: the built-in 640x480 turret camera)
  --camera-socket P   where frames are served (default /tmp/nomad-sim-PID.camera)
  --fps F             frames per second (default 30)
  --colour            stream BGR frames instead of grey
  --supersample K     render at K x K samples per pixel (default 1)
  --noise SIGMA       Gaussian sensor noise, grey levels (default 0)
  --blur SIGMA        defocus blur, pixels (default 0)
  --exposure-drift F  gain swings by +-F over 8 s (default 0)
  --drop-frames P     drop each frame with probability P (default 0)
  --snapshot FILE     render the start view (colour) to FILE and exit
  --record DIR        write every frame (frame_NNNNNN.pgm/.png) and its ground
                      truth and odometry (poses.jsonl) to DIR
ground truth:
  --truth FILE        write one JSON line per tick: t, x, y, steer, turret (rad),
                      v, vs, vr, odom_x, odom_y, timed_out
  --truth-hz H        ticks per second of the truth log (default 50)
faults:
  --drop-bytes P      lose each reply byte with probability P
  --flip-bits P       flip one bit of each reply byte with probability P
  --delay-ms D        delay every reply by D ms
  --hangup-at S       close the pty S seconds after start ...
  --hangup-for S      ... and bring it back S seconds later (default 1)
other:
  --duration S        exit after S seconds
  --help              this text
)";

std::atomic<bool> g_stop{false};
void on_signal(int) { g_stop = true; }

double seconds_since(int64_t start) { return static_cast<double>(rt::now_ns() - start) / rt::kNsPerSec; }

}  // namespace

int main(int argc, char** argv) {
  tools::Args args(argc, argv, 1);
  if (args.has("--help")) {
    std::fputs(kUsage, stdout);
    return 0;
  }
  const std::string bad = args.unknown({"--baud", "--link", "--start-x", "--start-y", "--start-heading", "--odom-noise",
                                        "--odom-slip", "--seed", "--truth", "--truth-hz", "--drop-bytes", "--flip-bits",
                                        "--delay-ms", "--hangup-at", "--hangup-for", "--duration", "--world",
                                        "--camera", "--camera-socket", "--fps", "--colour", "--supersample",
                                        "--noise", "--blur", "--exposure-drift", "--drop-frames", "--record",
                                        "--snapshot"});
  if (!bad.empty()) {
    std::fprintf(stderr, "nomad-sim: unknown flag '%s' (see nomad-sim --help)\n", bad.c_str());
    return 2;
  }
  sim::RobotModelConfig mc;
  sim::Faults faults;
  int baud = 9600;
  double duration = 0.0, truth_hz = 50.0;
  std::string truth_path, link_path, world_path, camera_path, socket_path, record_dir;
  double fps = 30.0;
  int supersample = 1;
  sim::SensorEffectsConfig effects_cfg;
  try {
    world_path = args.text("--world", "");
    camera_path = args.text("--camera", "");
    socket_path = args.text("--camera-socket", "/tmp/nomad-sim-" + std::to_string(getpid()) + ".camera");
    record_dir = args.text("--record", "");
    fps = args.number("--fps", 30.0);
    supersample = static_cast<int>(args.number("--supersample", 1));
    effects_cfg.noise_sigma = args.number("--noise", 0.0);
    effects_cfg.blur_sigma = args.number("--blur", 0.0);
    effects_cfg.exposure_drift = args.number("--exposure-drift", 0.0);
    effects_cfg.drop_probability = args.number("--drop-frames", 0.0);
    baud = static_cast<int>(args.number("--baud", 9600));
    link_path = args.text("--link", "");
    mc.start_x_m = args.number("--start-x", 0.0);
    mc.start_y_m = args.number("--start-y", 0.0);
    mc.start_heading_rad = args.number("--start-heading", 0.0) * std::numbers::pi / 180.0;
    mc.odom_noise = args.number("--odom-noise", 0.0);
    mc.odom_slip = args.number("--odom-slip", 0.0);
    mc.seed = static_cast<uint64_t>(args.number("--seed", 1));
    truth_path = args.text("--truth", "");
    truth_hz = args.number("--truth-hz", 50.0);
    faults.drop_bytes = args.number("--drop-bytes", 0.0);
    faults.flip_bits = args.number("--flip-bits", 0.0);
    faults.delay_ms = static_cast<int>(args.number("--delay-ms", 0));
    faults.hangup_at_s = args.number("--hangup-at", 0.0);
    faults.hangup_for_s = args.number("--hangup-for", 1.0);
    duration = args.number("--duration", 0.0);
    effects_cfg.seed = mc.seed + 31;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "nomad-sim: %s\n", e.what());
    return 2;
  }
  if (baud < 0 || truth_hz <= 0 || faults.drop_bytes < 0 || faults.drop_bytes > 1 || faults.flip_bits < 0 ||
      faults.flip_bits > 1 || faults.delay_ms < 0) {
    std::fprintf(stderr, "nomad-sim: --baud >= 0, --truth-hz > 0, probabilities in [0, 1], --delay-ms >= 0\n");
    return 2;
  }
  if (fps <= 0 || fps > 1000 || supersample < 1 || supersample > 4 || effects_cfg.drop_probability < 0 ||
      effects_cfg.drop_probability > 1) {
    std::fprintf(stderr, "nomad-sim: --fps in (0, 1000], --supersample 1..4, --drop-frames in [0, 1]\n");
    return 2;
  }
  std::optional<sim::World> world;
  sim::CameraModel camera;
  if (!world_path.empty()) {
    auto w = sim::load_world(world_path);
    if (!w) {
      std::fprintf(stderr, "nomad-sim: %s\n", w.error().message.c_str());
      return 1;
    }
    world = std::move(*w);
    if (!camera_path.empty()) {
      auto c = sim::load_camera(camera_path);
      if (!c) {
        std::fprintf(stderr, "nomad-sim: %s\n", c.error().message.c_str());
        return 1;
      }
      camera = *c;
    }
    if (!args.has("--start-x")) mc.start_x_m = world->start_x;
    if (!args.has("--start-y")) mc.start_y_m = world->start_y;
    if (!args.has("--start-heading")) mc.start_heading_rad = world->start_heading_rad;
  }
  if (const std::string snap = args.text("--snapshot", ""); !snap.empty()) {
    if (!world) {
      std::fprintf(stderr, "nomad-sim: --snapshot needs --world\n");
      return 2;
    }
    sim::Renderer renderer(*world, camera, std::max(2, supersample));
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
  if (!truth_path.empty() && !(truth = std::fopen(truth_path.c_str(), "w"))) {
    std::perror(("nomad-sim: " + truth_path).c_str());
    return 1;
  }
  std::signal(SIGTERM, on_signal);
  std::signal(SIGINT, on_signal);
  std::signal(SIGPIPE, SIG_IGN);

  sim::PtyLink link(baud, faults, mc.seed + 17, link_path);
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

  sim::CameraStream stream;
  sim::Recorder recorder;
  std::thread render;
  if (world) {
    std::vector<sim::RobotModel::Segment> segments;
    for (const auto& w : world->walls) segments.push_back({w.a.x, w.a.y, w.b.x, w.b.y});
    model.set_walls(std::move(segments));
    if (auto st = stream.listen(socket_path); !st) {
      std::fprintf(stderr, "nomad-sim: %s\n", st.error().message.c_str());
      return 1;
    }
    if (!record_dir.empty()) {
      if (auto st = recorder.open(record_dir); !st) {
        std::fprintf(stderr, "nomad-sim: %s\n", st.error().message.c_str());
        return 1;
      }
    }
    std::printf("camera: %s\n", socket_path.c_str());
    std::fflush(stdout);
    std::fprintf(stderr, "nomad-sim: world '%s' (%zu walls, %zu markers), camera %dx%d at %.1f fps\n",
                 world->name.c_str(), world->walls.size(), world->overlays.size(), camera.width, camera.height, fps);
    render = std::thread([&] {
      sim::Renderer renderer(*world, camera, supersample);
      sim::SensorEffects effects(effects_cfg);
      cv::Mat frame(camera.height, camera.width, args.has("--colour") ? CV_8UC3 : CV_8UC1);
      const int64_t period = static_cast<int64_t>(rt::kNsPerSec / fps);
      int64_t next = rt::now_ns();
      uint64_t seq = 0;
      while (!g_stop) {
        next += period;
        rt::sleep_until(next);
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
        if (recorder.enabled()) {
          char pose_json[512];
          const auto& R = pose.R_wc;
          std::snprintf(pose_json, sizeof pose_json,
                        "\"t\": %.4f, \"x\": %.6f, \"y\": %.6f, \"steer\": %.6f, \"turret\": %.6f, "
                        "\"camera_position\": [%.6f, %.6f, %.6f], \"R_wc\": [%.9f, %.9f, %.9f, %.9f, %.9f, %.9f, "
                        "%.9f, %.9f, %.9f], \"odom_x\": %.6f, \"odom_y\": %.6f",
                        t.t, t.x_m, t.y_m, t.steer_rad, t.turret_rad, pose.position[0], pose.position[1],
                        pose.position[2], R(0, 0), R(0, 1), R(0, 2), R(1, 0), R(1, 1), R(1, 2), R(2, 0), R(2, 1),
                        R(2, 2), t.odom_x_m, t.odom_y_m);
          recorder.write(frame, seq, stamp, pose_json);
        }
      }
    });
  }

  // Physics and ground truth, independent of the host's command rate.
  std::thread physics([&] {
    const int64_t period = static_cast<int64_t>(rt::kNsPerSec / truth_hz);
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
        t = model.truth();
        timeouts = model.motion_timeouts();
      }
      if (timeouts != timeouts_seen) {
        std::fprintf(stderr, "nomad-sim: motion timeout (%u s without a command): robot stopped\n",
                     static_cast<unsigned>(model.conf_timeout_s()));
        timeouts_seen = timeouts;
      }
      if (truth) {
        std::fprintf(truth,
                     "{\"t\": %.4f, \"x\": %.6f, \"y\": %.6f, \"steer\": %.6f, \"turret\": %.6f, \"v\": %.6f, "
                     "\"vs\": %.6f, \"vr\": %.6f, \"odom_x\": %.6f, \"odom_y\": %.6f, \"timed_out\": %s}\n",
                     t.t, t.x_m, t.y_m, t.steer_rad, t.turret_rad, t.v_trans_mps, t.v_steer_radps, t.v_turret_radps,
                     t.odom_x_m, t.odom_y_m, t.timed_out ? "true" : "false");
        std::fflush(truth);
      }
    }
  });

  nomad::Decoder decoder;
  uint64_t commands = 0, naks = 0, rejected = 0;
  bool hung_up = false;
  while (!g_stop) {
    const double now = seconds_since(start);
    if (duration > 0 && now >= duration) break;
    if (faults.hangup_at_s > 0 && !hung_up && now >= faults.hangup_at_s) {
      std::fprintf(stderr, "nomad-sim: injected hang-up for %.2f s\n", faults.hangup_for_s);
      link.close();
      hung_up = true;
      rt::sleep_until(rt::now_ns() + static_cast<int64_t>(faults.hangup_for_s * rt::kNsPerSec));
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
  return 0;
}
