// navd's real-time threads do not allocate once warm: the tracking loop and
// the servo thread are counted (by thread name) while the robot drives under
// teleop, dry and against nomad-sim over a real pty, and while navd teaches
// the corridor, teaches it again following the first session, and repeats
// it, its camera rendered by nomad-sim's renderer
// from where navd's own servo stage put the robot. A malloc replacement in
// this test binary counts every allocation, operator new, OpenCV's and C's,
// and names the call stack of each one it sees.
#include <doctest/doctest.h>

#include <opencv2/imgproc.hpp>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <csignal>
#include <string>
#include <thread>
#include <vector>

#include "alloc_counter.hpp"
#include "daemon_config.hpp"
#include "pipeline/daemon.hpp"
#include "pipeline/route_navigator.hpp"
#include "pipeline/ssd_tracker.hpp"
#include "renderer.hpp"
#include "rt/clock.hpp"
#include "rt/latest_value.hpp"
#include "test_paths.hpp"

namespace {

using namespace std::chrono_literals;

// Allocations the compiler may not elide (it may drop a new/delete pair).
void* volatile g_sink = nullptr;
void allocate_some(int n) {
  for (int i = 0; i < n; ++i) {
    g_sink = std::malloc(32);
    std::free(g_sink);
  }
}


// Drives for `seconds`, renewing the teleop command as an operator would,
// and returns the allocations the two real-time threads made meanwhile.
uint64_t allocations_while_driving(pipeline::Daemon& d, double seconds) {
  for (int i = 0; i < 10; ++i) {  // warm up: every path once (drive, deadman, holds)
    REQUIRE(d.drive(0.2, 0.1, 0.1).empty());
    std::this_thread::sleep_for(100ms);
  }
  testutil::CountAllocations count({"navd-servo", "navd-tracking"});
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  while (std::chrono::steady_clock::now() < end) {
    CHECK(d.drive(0.2, 0.1, 0.1).empty());
    std::this_thread::sleep_for(100ms);
  }
  return count.count();
}

}  // namespace

TEST_CASE("the counter sees allocations of the threads it is asked about, and only theirs") {
  if (!testutil::alloc_counting_available()) return;
  testutil::CountAllocations count({"navd-test-alloc"});
  std::thread named([] {
    pthread_setname_np(pthread_self(), "navd-test-alloc");
    allocate_some(5);
  });
  named.join();
  std::thread other([] { allocate_some(5); });
  other.join();
  CHECK(count.count() == 5);
}

TEST_CASE("the image pyramid builds cv::pyrDown's levels, and allocates nothing once sized") {
  cv::RNG rng(20261217);
  for (const cv::Size size : {cv::Size(320, 240), cv::Size(161, 97), cv::Size(34, 21), cv::Size(7, 5)}) {
    cv::Mat grey(size, CV_8UC1);
    rng.fill(grey, cv::RNG::UNIFORM, 0, 256);
    cv::GaussianBlur(grey, grey, cv::Size(3, 3), 0.0);  // texture of every scale, not only noise
    pipeline::ImagePyramid pyr;
    pyr.build(grey, 3);
    cv::Mat expected = grey;
    for (int l = 1; l < 3; ++l) {
      cv::pyrDown(expected, expected);
      CAPTURE(size);
      CAPTURE(l);
      REQUIRE(pyr.level(l).size() == expected.size());
      CHECK(cv::countNonZero(pyr.level(l) != expected) == 0);
    }
    if (!testutil::alloc_counting_available()) continue;
    testutil::CountAllocations count;
    pyr.build(grey, 3);
    CHECK(count.count() == 0);
  }
}

TEST_CASE("dry run: the tracking loop and the servo thread do not allocate while the robot drives") {
  if (!testutil::alloc_counting_available()) return;
  pipeline::Daemon d(testutil::small_daemon_config(), fio::make_synthetic_source({160, 120, 50.0}),
                     std::make_unique<pipeline::HoldStillNavigator>());
  REQUIRE(d.start().ok());
  const uint64_t n = allocations_while_driving(d, 2.0);
  CHECK(d.status().servo.moving);
  CHECK(d.status().tracking.frames_used > 50);
  CHECK(n == 0);
}

TEST_CASE("against nomad-sim over a pty: the servo thread's exchanges do not allocate") {
  if (!testutil::alloc_counting_available()) return;
  testutil::ChildProcess sim(testutil::bin("nomad-sim"), {"--baud", "38400"});
  const std::string line = sim.read_line(5000);
  REQUIRE(line.rfind("pty: ", 0) == 0);
  pipeline::NavdConfig c = testutil::small_daemon_config();
  c.robot.port = line.substr(5);
  c.robot.link.baud = 38400;
  c.robot.sonar_hold = false;
  c.robot.link.mask.sonar = 0;
  c.servo.rate_hz = 20;
  c.robot.link.reply_timeout_ms = 60;
  pipeline::Daemon d(c, fio::make_synthetic_source({160, 120, 50.0}), std::make_unique<pipeline::HoldStillNavigator>(),
                     std::make_unique<fio::NomadDriver>(c.robot.link));
  REQUIRE(d.start().ok());
  for (int i = 0; i < 100 && !d.status().servo.link_up; ++i) std::this_thread::sleep_for(50ms);
  REQUIRE(d.status().servo.link_up);
  const uint64_t n = allocations_while_driving(d, 2.0);
  const pipeline::DaemonStatus s = d.status();
  CHECK(s.servo.moving);
  CHECK(s.servo.exchanges > 30);
  CHECK(n == 0);
  d.stop();
  sim.signal(SIGTERM);
  sim.wait(3000);
}

namespace {

// The tracking loop's navigator, with the odometry each frame brings it (the
// dry servo stage's dead reckoning of what it commanded) published for the
// camera: the loop closes through navd's own threads.
class Observed final : public pipeline::Navigator {
 public:
  explicit Observed(std::unique_ptr<pipeline::RouteNavigator> inner) : inner_(std::move(inner)) {}
  pipeline::NavigatorOutput on_frame(const cv::Mat& frame, uint64_t seq, const pipeline::MarkerPredictions& prediction,
                                     const pipeline::OdometrySample& odometry, int64_t now_ns) override {
    odometry_.publish(odometry, now_ns);
    return inner_->on_frame(frame, seq, prediction, odometry, now_ns);
  }
  void request(const pipeline::ModeRequest& q, pipeline::ModeReply& reply, int64_t now_ns) override {
    inner_->request(q, reply, now_ns);
  }
  bool poll(pipeline::ModeReply& reply, int64_t now_ns) override { return inner_->poll(reply, now_ns); }
  void status(pipeline::NavigatorStatus& out) const override { inner_->status(out); }
  rt::LatestValue<pipeline::OdometrySample>& odometry() { return odometry_; }

 private:
  std::unique_ptr<pipeline::RouteNavigator> inner_;
  rt::LatestValue<pipeline::OdometrySample> odometry_;
};

// nomad-sim's renderer as navd's camera: the world, BGR, from the pose the
// tracking loop last saw, placed in the world by an offset that place() sets
// (the robot carried to a pose, as an operator would push it).
class SimCamera final : public fio::CameraSource {
 public:
  SimCamera(const sim::World& world, const pipeline::CameraModel& cam, double fps,
            rt::LatestValue<pipeline::OdometrySample>& odometry)
      : cam_(cam), renderer_(world, cam_), period_ns_(static_cast<int64_t>(1e9 / fps)), odometry_(odometry) {}
  rt::Status open() override { return rt::Ok{}; }
  // From now on the robot is at (x, y) with the turret at `turret` (world).
  void place(double x, double y, double turret) {
    px_ = x, py_ = y, pt_ = turret;
    place_.store(true, std::memory_order_release);
  }
  fio::GrabStatus grab(rt::FrameSlot& slot, int) override {
    next_ns_ = std::max(next_ns_ + period_ns_, rt::now_ns());
    while (rt::now_ns() < next_ns_) std::this_thread::sleep_for(std::chrono::milliseconds(2));
    const pipeline::OdometrySample o = odometry_.read().item->value;
    if (place_.exchange(false, std::memory_order_acquire)) {
      dt_ = pt_ - o.turret_rad;
      dx_ = px_ - (std::cos(dt_) * o.x_m - std::sin(dt_) * o.y_m);
      dy_ = py_ - (std::sin(dt_) * o.x_m + std::cos(dt_) * o.y_m);
    }
    const double x = dx_ + std::cos(dt_) * o.x_m - std::sin(dt_) * o.y_m;
    const double y = dy_ + std::sin(dt_) * o.x_m + std::cos(dt_) * o.y_m;
    cv::Mat out(cam_.height, cam_.width, CV_8UC3, slot.data);
    renderer_.render(sim::camera_pose(cam_, x, y, o.turret_rad + dt_), out);
    slot.meta.seq = ++n_;
    slot.meta.width = cam_.width;
    slot.meta.height = cam_.height;
    slot.meta.format = rt::PixelFormat::Bgr8;
    slot.meta.stamp_ns = rt::now_ns();
    return fio::GrabStatus::Frame;
  }
  std::string describe() const override { return "nomad-sim renderer, corridor"; }
  const std::string& last_error() const override { return error_; }

 private:
  pipeline::CameraModel cam_;
  sim::Renderer renderer_;
  int64_t period_ns_;
  int64_t next_ns_ = 0;
  rt::LatestValue<pipeline::OdometrySample>& odometry_;
  std::atomic<bool> place_{false};
  double px_ = 0, py_ = 0, pt_ = 0;  // written before place_ is set, read after
  double dx_ = 0, dy_ = 0, dt_ = 0;  // world = R(dt) odometry + (dx, dy)
  uint64_t n_ = 0;
  std::string error_;
};

constexpr const char* kThreads[2] = {"navd-tracking", "navd-servo"};

// What the two real-time threads allocated over one phase of the run.
struct Phase {
  uint64_t per_thread[2] = {};
  uint64_t frames = 0;  // frames the tracking loop used meanwhile
  std::vector<testutil::AllocationSite> sites;
  std::string report() const {
    std::string out;
    for (const auto& site : sites)
      out += std::to_string(site.count) + " allocations in " + (site.thread >= 0 ? kThreads[site.thread] : "?") +
             ", from:\n" + site.describe();
    return out;
  }
};

struct TeachRepeatRun {
  Phase teach, follow, repeat;
  uint32_t key_scenes = 0;
  std::string teach_state, repeat_state, where;
  int repeat_markers = 0;
  // The second session: the convergence it proposed, and the key scene it
  // was at and the map's size when its counting ended.
  bool proposed = false;
  uint32_t follow_key_scene = 0, follow_key_scenes = 0;
};

void renew_drive(pipeline::Daemon& d, double trans_mps, double seconds) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  while (std::chrono::steady_clock::now() < end) {
    CHECK(d.drive(trans_mps, 0.0, 0.0).empty());
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
}

std::string ask(pipeline::Daemon& d, pipeline::ModeRequest::Kind kind, const char* name = "") {
  pipeline::ModeRequest q;
  q.kind = kind;
  std::snprintf(q.name, sizeof q.name, "%s", name);
  return d.navigate(q);
}

// Teaches the corridor's first metres through navd's threads (teleop at
// 0.3 m/s, 320x240 BGR at 15 fps) and marks their end; carries the robot
// back to the start and teaches again, confirming the convergence navd
// proposes there, so that the second session follows the first (Figure 1's
// familiar branch: P = s_i+, the matcher and the re-finding of the taught
// markers every scene change); carries it back once more, lets navd find
// where it is, and repeats to the end. The tracking loop and the servo
// thread are counted over the last 4 s of teaching, 2.5 s of following and
// 4 s of repeating, each after its own warm-up. Run once for the cases below.
const TeachRepeatRun& teach_repeat_run() {
  static const TeachRepeatRun run = [] {
    TeachRepeatRun r;
    auto world = sim::load_world(std::string(NAVD_SOURCE_DIR) + "/tools/nomad-sim/worlds/corridor.yaml");
    REQUIRE(world.ok());
    const std::string map = "/tmp/navd-test-rt-paths-" + std::to_string(::getpid()) + ".navmap";
    std::remove(map.c_str());
    pipeline::NavdConfig c = testutil::small_daemon_config();
    c.camera.width = 320;
    c.camera.height = 240;
    c.camera.fps = 15;
    c.camera.format = "bgr";
    c.camera.stall_timeout_s = 1.0;
    c.tracking.rate_hz = 30;
    pipeline::RouteNavigatorConfig rc;
    rc.map_file = map;
    rc.camera.K = cv::Matx33d(260, 0, 159.5, 0, 260, 119.5, 0, 0, 1);
    rc.camera.width = 320;
    rc.camera.height = 240;
    std::string recovery;
    auto nav = pipeline::RouteNavigator::open(rc, recovery);
    REQUIRE_MESSAGE(nav.ok(), (nav.ok() ? std::string() : nav.error().message));
    auto observed = std::make_unique<Observed>(std::move(*nav));
    auto camera = std::make_unique<SimCamera>(*world, rc.camera, c.camera.fps, observed->odometry());
    SimCamera& cam = *camera;
    pipeline::Daemon d(c, std::move(camera), std::move(observed));
    REQUIRE(d.start().ok());
    const auto count_phase = [&](Phase& phase, double seconds, const auto& body) {
      const uint64_t frames = d.status().tracking.frames_used;
      {
        testutil::CountAllocations count({kThreads[0], kThreads[1]}, true);
        body(seconds);
        phase.per_thread[0] = count.count(0);
        phase.per_thread[1] = count.count(1);
        phase.sites = count.sites();
      }
      phase.frames = d.status().tracking.frames_used - frames;
    };
    REQUIRE(ask(d, pipeline::ModeRequest::TeachStart) == "");
    renew_drive(d, 0.3, 2.0);  // warm: markers acquired, the first key scenes recorded
    count_phase(r.teach, 4.0, [&](double s) { renew_drive(d, 0.3, s); });
    r.teach_state = d.status().state;
    CHECK(ask(d, pipeline::ModeRequest::Mark, "end") == "");
    CHECK(ask(d, pipeline::ModeRequest::TeachStop) == "");
    r.key_scenes = d.status().navigator.key_scenes;
    std::this_thread::sleep_for(std::chrono::milliseconds(800));  // the deadman stops the robot
    cam.place(0.0, 0.0, 0.0);
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    REQUIRE(ask(d, pipeline::ModeRequest::TeachStart) == "");
    // The first scene change of the second session is its start (markers
    // appear with the robot standing), proposed equivalent to the first's;
    // the operator confirms it. Standing, so that the whole second session
    // stays within the first's metres.
    for (int i = 0; i < 100 && !r.proposed; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
      r.proposed = d.status().navigator.proposal;
    }
    if (r.proposed) CHECK(ask(d, pipeline::ModeRequest::JunctionAccept) == "");
    renew_drive(d, 0.3, 0.5);  // warm: the first scene changes followed
    count_phase(r.follow, 2.5, [&](double s) { renew_drive(d, 0.3, s); });
    r.follow_key_scene = d.status().navigator.current_key_scene;
    r.follow_key_scenes = d.status().navigator.key_scenes;
    CHECK(ask(d, pipeline::ModeRequest::TeachStop) == "");
    std::this_thread::sleep_for(std::chrono::milliseconds(800));
    cam.place(0.0, 0.0, 0.0);
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    r.where = ask(d, pipeline::ModeRequest::Where);
    CHECK(ask(d, pipeline::ModeRequest::JunctionAccept) == "");
    CHECK(ask(d, pipeline::ModeRequest::Repeat, "end") == "");
    std::this_thread::sleep_for(std::chrono::milliseconds(1500));  // warm: the first set acquired
    count_phase(r.repeat, 4.0, [&](double s) {
      std::this_thread::sleep_for(std::chrono::duration<double>(s));
      const pipeline::DaemonStatus st = d.status();
      r.repeat_state = st.state;
      r.repeat_markers = st.navigator.markers;
    });
    d.stop();
    std::remove(map.c_str());
    return r;
  }();
  return run;
}

}  // namespace

namespace {

// Where the tracking loop still allocates, in code other engineers own and
// are fixing (issue 10, item 1): a site is one of these when the innermost
// navd function on its stack starts with `function` (and, when given, the
// stack also passes through `through`). Every other site fails the test.
struct KnownSite {
  const char* function;
  const char* through;
  const char* owner;
};
constexpr KnownSite kKnownSites[] = {
    {"pipeline::RectangleFinder::", "", "rectangle_finder.*: new window sizes"},
    {"pipeline::MarkerSearch::", "", "marker_search.*"},
};

// The innermost navd function of a stack (the pipeline's or the map
// store's), or its first frame past the allocator when there is none.
std::string innermost(const testutil::AllocationSite& site) {
  const std::vector<std::string> f = site.functions();
  for (const std::string& name : f)
    if (name.rfind("pipeline::", 0) == 0 || name.rfind("mapstore::", 0) == 0) return name;
  return f.size() > 3 ? f[3] : "?";
}

const KnownSite* known(const testutil::AllocationSite& site) {
  const std::string in = innermost(site);
  for (const KnownSite& k : kKnownSites) {
    if (in.rfind(k.function, 0) != 0) continue;
    if (!k.through[0]) return &k;
    for (const std::string& name : site.functions())
      if (name.rfind(k.through, 0) == 0) return &k;
  }
  return nullptr;
}

// "N from F (owner)" per site of the tracking loop, by innermost function.
std::string tally(const Phase& phase) {
  std::vector<std::pair<std::string, uint64_t>> rows;
  for (const auto& site : phase.sites) {
    if (site.thread != 0) continue;
    const KnownSite* k = known(site);
    const std::string key = innermost(site).substr(0, 90) + " (" + (k ? k->owner : "NOT KNOWN") + ")";
    auto it = std::find_if(rows.begin(), rows.end(), [&](const auto& r) { return r.first == key; });
    if (it == rows.end()) rows.emplace_back(key, site.count);
    else it->second += site.count;
  }
  std::string out;
  for (const auto& [key, n] : rows) out += "  " + std::to_string(n) + " from " + key + "\n";
  return out;
}

}  // namespace

TEST_CASE("teach and repeat through navd's threads: the servo thread does not allocate") {
  if (!testutil::alloc_counting_available()) return;
  const TeachRepeatRun& r = teach_repeat_run();
  MESSAGE("teaching: ", r.teach.per_thread[0], " allocations in navd-tracking, ", r.teach.per_thread[1],
          " in navd-servo over ", r.teach.frames, " frames, ", r.key_scenes, " key scenes\n", tally(r.teach));
  MESSAGE("repeating: ", r.repeat.per_thread[0], " allocations in navd-tracking, ", r.repeat.per_thread[1],
          " in navd-servo over ", r.repeat.frames, " frames (", r.repeat_state, ", ", r.repeat_markers,
          " markers)\n", tally(r.repeat));
  // The run did teach and repeat, or zero would prove nothing.
  CHECK(r.teach_state == "teach");
  CHECK(r.key_scenes > 3);
  CHECK(r.teach.frames > 30);
  CHECK((r.repeat_state == "repeat" || r.repeat_state == "blocked"));
  CHECK(r.repeat.frames > 30);
  CHECK(r.teach.per_thread[1] == 0);
  CHECK(r.repeat.per_thread[1] == 0);
}

TEST_CASE("teach and repeat through navd's threads: the tracking loop allocates only in the sites listed as not yet fixed") {
  if (!testutil::alloc_counting_available()) return;
  const TeachRepeatRun& r = teach_repeat_run();
  for (const Phase* phase : {&r.teach, &r.follow, &r.repeat})
    for (const auto& site : phase->sites) {
      if (site.thread != 0 || known(site)) continue;
      FAIL_CHECK(site.count, " allocations in navd-tracking ",
                 std::string(phase == &r.teach ? "teaching" : phase == &r.follow ? "following" : "repeating"),
                 " from a site not listed:\n", site.describe());
    }
}

// The whole claim of issue 10, item 1, for the tracking loop while teaching:
// recording key scenes and taking new markers included (room for them is
// made at teach start, TeachConfig::reserve_*; the run stays well inside it).
TEST_CASE("teach and repeat through navd's threads: the tracking loop does not allocate while teaching") {
  if (!testutil::alloc_counting_available()) return;
  const TeachRepeatRun& r = teach_repeat_run();
  CHECK(r.key_scenes > 3);
  CHECK(r.teach.per_thread[0] == 0);
}

// ... nor while a second session follows the first: it converged at the
// start once confirmed, and at the end of the counting it is still at a
// key scene of the first session, so every scene change went through the
// familiar branch's look-ahead, matcher and re-finding.
TEST_CASE("teach and repeat through navd's threads: the tracking loop does not allocate while teaching follows a taught sequence") {
  if (!testutil::alloc_counting_available()) return;
  const TeachRepeatRun& r = teach_repeat_run();
  MESSAGE("following: ", r.follow.per_thread[0], " allocations in navd-tracking over ", r.follow.frames,
          " frames, at key scene ", r.follow_key_scene, " of ", r.follow_key_scenes, " (the first session made ",
          r.key_scenes, ")\n", tally(r.follow));
  REQUIRE(r.proposed);
  CHECK(r.follow.frames > 20);
  CHECK(r.follow_key_scene > 0);
  CHECK(r.follow_key_scene <= r.key_scenes);
  CHECK(r.follow.per_thread[0] == 0);
}

// ... and while repeating: the searches for the next marker set included
// (the repeater's correlation, pipeline/ncc.hpp, works in room made at its
// construction).
TEST_CASE("teach and repeat through navd's threads: the tracking loop does not allocate while repeating") {
  if (!testutil::alloc_counting_available()) return;
  const TeachRepeatRun& r = teach_repeat_run();
  CHECK(r.repeat.per_thread[0] == 0);
}
