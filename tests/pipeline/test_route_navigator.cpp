// navd's navigator over a real map file: teaching through requests and
// rendered corridor frames journals key scenes that are on disk when status
// says so; a reopened map is the one taught; a teach session cut short (no
// stop) is closed at its last durable key scene on reopening and status says
// so; nonsense requests are refused with a reason and change nothing. In the
// closed loop (SimLoop, in process), a route taught through the navigator's
// requests is repeated through them: repeat, then idle on arrival.
#include <doctest/doctest.h>

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <functional>
#include <map>
#include <mutex>
#include <thread>
#include <vector>

#include "guide.hpp"
#include "map_store/crc32c.hpp"
#include "map_store/map_file.hpp"
#include "map_store/records.hpp"
#include "pipeline/predictor.hpp"
#include "pipeline/route_navigator.hpp"
#include "renderer.hpp"
#include "sim_loop.hpp"

namespace {

namespace fs = std::filesystem;
using pipeline::ModeRequest;
using pipeline::NavigatorStatus;

struct TempDir {
  fs::path path = fs::temp_directory_path() / ("navd-route-nav-" + std::to_string(::getpid()));
  TempDir() {
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~TempDir() { fs::remove_all(path); }
};

// The navigator's answer, waiting for one it works out off the loop
// (teach start, repeat, where) as the tracking loop would.
pipeline::ModeReply answer(pipeline::RouteNavigator& nav, const ModeRequest& q) {
  pipeline::ModeReply r;
  nav.request(q, r, 0);
  if (!r.pending) return r;
  for (int waited_ms = 0; waited_ms < 20000; ++waited_ms) {
    pipeline::ModeReply later;
    if (nav.poll(later, 0)) {
      CHECK(later.ticket == q.ticket);
      return later;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  FAIL("the navigator did not answer within 20 s");
  return r;
}

pipeline::ModeReply ask(pipeline::RouteNavigator& nav, ModeRequest::Kind kind, const char* name = "") {
  static uint64_t ticket = 0;
  ModeRequest q;
  q.kind = kind;
  q.ticket = ++ticket;
  std::snprintf(q.name, sizeof q.name, "%s", name);
  return answer(nav, q);
}

NavigatorStatus status_of(const pipeline::RouteNavigator& nav) {
  NavigatorStatus s;
  nav.status(s);
  return s;
}

// Drives the camera down the corridor at 10 fps and 0.3 m/s, rendering each
// frame, for `metres`.
void drive(pipeline::RouteNavigator& nav, const sim::World& world, const pipeline::CameraModel& cam,
           sim::Renderer& renderer, double from_x, double metres, uint64_t& seq) {
  cv::Mat frame(cam.height, cam.width, CV_8UC1);
  const double step = 0.03;
  for (double x = from_x; x < from_x + metres; x += step) {
    renderer.render(sim::camera_pose(cam, x, 0.0, 0.0), frame);
    pipeline::OdometrySample odo;
    odo.x_m = x;
    odo.seq = ++seq;
    nav.on_frame(frame, seq, pipeline::MarkerPredictions{}, odo, static_cast<int64_t>(seq) * 100'000'000);
  }
  (void)world;
}

bool wait_durable(const pipeline::RouteNavigator& nav) {
  for (int i = 0; i < 300; ++i) {
    const NavigatorStatus s = status_of(nav);
    if (s.durable_key_scenes == s.key_scenes) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return false;
}

}  // namespace

TEST_CASE("route navigator: teach down the corridor, mark, stop; the file holds what status reported durable") {
  TempDir dir;
  auto world = sim::load_world(std::string(NAVD_SOURCE_DIR) + "/tools/nomad-sim/worlds/corridor.yaml");
  REQUIRE(world.ok());
  pipeline::RouteNavigatorConfig config;
  config.map_file = (dir.path / "map.navmap").string();
  sim::Renderer renderer(*world, config.camera);
  std::string recovery;
  uint64_t seq = 0;
  std::size_t taught = 0;
  {
    auto nav = pipeline::RouteNavigator::open(config, recovery);
    REQUIRE_MESSAGE(nav.ok(), (nav.ok() ? std::string() : nav.error().message));
    CHECK(recovery.empty());
    pipeline::RouteNavigator& n = **nav;
    CHECK(status_of(n).mode == NavigatorStatus::Idle);
    CHECK(std::string(ask(n, ModeRequest::Mark).reason).find("not teaching") != std::string::npos);
    CHECK(std::string(ask(n, ModeRequest::Repeat, "door").reason).find("no places") != std::string::npos);
    REQUIRE(ask(n, ModeRequest::TeachStart).ok);
    CHECK(status_of(n).mode == NavigatorStatus::Teach);
    CHECK(std::string(ask(n, ModeRequest::TeachStart).reason).find("navd is in teach") != std::string::npos);
    CHECK(std::string(ask(n, ModeRequest::JunctionAccept).reason) == "junction accept: refused: no junction is proposed");
    drive(n, *world, config.camera, renderer, 0.0, 2.0, seq);
    CHECK(status_of(n).markers > 0);
    REQUIRE(ask(n, ModeRequest::Mark, "poster").ok);
    CHECK(std::string(status_of(n).place) == "poster");
    CHECK(std::string(ask(n, ModeRequest::Mark, "poster").reason).find("already names key scene") != std::string::npos);
    drive(n, *world, config.camera, renderer, 2.0, 2.0, seq);
    REQUIRE(ask(n, ModeRequest::Mark).ok);
    CHECK(std::string(status_of(n).place) == "place-1");
    REQUIRE(ask(n, ModeRequest::TeachStop).ok);
    const NavigatorStatus s = status_of(n);
    CHECK(s.mode == NavigatorStatus::Idle);
    CHECK(s.key_scenes >= 3);
    CHECK(std::string(s.note).rfind("teach -> idle: operator", 0) == 0);
    CHECK(wait_durable(n));
    taught = n.map().key_scenes.size();
    REQUIRE(n.close().ok());
  }
  mapstore::Map reread;
  mapstore::ReadReport report;
  REQUIRE(mapstore::read_map(config.map_file, reread, report).ok());
  CHECK(mapstore::check_map(config.map_file).status.ok());
  CHECK(reread.key_scenes.size() == taught);
  CHECK(reread.place("poster") != nullptr);
  CHECK(reread.place("place-1") != nullptr);
  CHECK(reread.key_scenes.back().reason == mapstore::Reason::End);
  {
    auto nav = pipeline::RouteNavigator::open(config, recovery);
    REQUIRE(nav.ok());
    CHECK(recovery.empty());
    // Place names go on from the map's: the next unnamed MARK is place-2.
    REQUIRE(ask(**nav, ModeRequest::TeachStart).ok);
    // Opened with its templates and thumbnails coded, decoded by the
    // worker before it built the Teacher: the map read whole.
    CHECK((**nav).map() == reread);
    std::size_t decoded = 0;
    for (const auto& k : (**nav).map().key_scenes) {
      CHECK(k.thumbnail.pixels.size() == std::size_t{k.thumbnail.width} * k.thumbnail.height);
      for (const auto& m : k.markers)
        if (m.kind == mapstore::MarkerKind::SsdPatch) {
          CHECK(m.patch.coded.empty());
          decoded += m.patch.pixels.size() == std::size_t{m.patch.side} * m.patch.side && m.patch.side > 0;
        }
    }
    CHECK(decoded > 0);
    drive(**nav, *world, config.camera, renderer, 4.0, 0.5, seq);
    REQUIRE(ask(**nav, ModeRequest::Mark).ok);
    CHECK(std::string(status_of(**nav).place) == "place-2");
    // No stop: the session is cut short (as by a crash after the last sync).
  }
  auto nav = pipeline::RouteNavigator::open(config, recovery);
  REQUIRE(nav.ok());
  CHECK(recovery.find("the last teach session has no end of its own") != std::string::npos);
  CHECK(std::string(status_of(**nav).recovery) == recovery.substr(0, 159));
  CHECK(status_of(**nav).current_key_scene == 0);  // never assumed after a restart
  CHECK(std::string(ask(**nav, ModeRequest::Repeat, "poster").reason).find("is not known") != std::string::npos);
}

TEST_CASE("route navigator: teach start, repeat and where are worked out off the loop; late or stopped answers change nothing") {
  TempDir dir;
  pipeline::RouteNavigatorConfig config;
  config.map_file = (dir.path / "map.navmap").string();
  std::string recovery;
  auto opened = pipeline::RouteNavigator::open(config, recovery);
  REQUIRE(opened.ok());
  pipeline::RouteNavigator& nav = **opened;
  // The worker's (empty) decoding first: this case is about the jobs; a
  // request meanwhile is the next case's.
  for (int i = 0; i < 20000 && status_of(nav).map_loading; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  REQUIRE_FALSE(status_of(nav).map_loading);
  ModeRequest q;
  q.kind = ModeRequest::TeachStart;
  q.ticket = 1000;
  pipeline::ModeReply r;
  nav.request(q, r, 0);
  REQUIRE(r.pending);
  // While it is worked out, only stop is taken.
  ModeRequest mark;
  mark.kind = ModeRequest::Mark;
  pipeline::ModeReply m;
  nav.request(mark, m, 0);
  CHECK_FALSE(m.ok);
  CHECK_FALSE(m.pending);
  CHECK(std::string(m.reason).find("still working out the last request") != std::string::npos);
  ModeRequest stop;
  stop.kind = ModeRequest::Stop;
  pipeline::ModeReply st;
  nav.request(stop, st, 0);
  CHECK(st.ok);
  pipeline::ModeReply later;
  for (int i = 0; i < 20000 && !nav.poll(later, 0); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  CHECK(later.ticket == 1000);
  CHECK_FALSE(later.ok);
  CHECK(std::string(later.reason) == "teach start: refused: stopped before it was ready");
  CHECK(status_of(nav).mode == NavigatorStatus::Idle);
  // An answer ready after the asker's deadline is discarded.
  q.ticket = 1001;
  q.deadline_ns = 1;
  nav.request(q, r, 0);
  REQUIRE(r.pending);
  later = {};
  for (int i = 0; i < 20000 && !nav.poll(later, 1000); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  CHECK(later.ticket == 1001);
  CHECK(std::string(later.reason).find("took longer than the asker waits; nothing changed") != std::string::npos);
  CHECK(status_of(nav).mode == NavigatorStatus::Idle);
  // In time, it is applied.
  q.ticket = 1002;
  q.deadline_ns = 0;
  CHECK(answer(nav, q).ok);
  CHECK(status_of(nav).mode == NavigatorStatus::Teach);
  CHECK(ask(nav, ModeRequest::TeachStop).ok);
  // Nothing to poll once answered.
  CHECK_FALSE(nav.poll(later, 0));
}

TEST_CASE("route navigator: a request waiting for the map's decoding is refused when its asker stops waiting, saying how far it came") {
  TempDir dir;
  pipeline::RouteNavigatorConfig config;
  config.map_file = (dir.path / "map.navmap").string();
  {
    mapstore::MapFile f;
    REQUIRE(mapstore::MapFile::create(config.map_file, f).ok());
    for (uint32_t id = 1; id <= 4; ++id) {
      mapstore::KeyScene k;
      k.id = id;
      k.sequence = 1;
      k.reason = id == 1 ? mapstore::Reason::Start : id == 4 ? mapstore::Reason::End : mapstore::Reason::Appeared;
      REQUIRE(f.append(mapstore::RecordType::KeyScene, mapstore::encoded([&](std::span<uint8_t> o) {
                         return mapstore::encode_key_scene(o, k, true, {});
                       })).ok());
    }
    REQUIRE(f.seal().ok());
  }
  // The worker's decoding is held after its first key scene, as a big
  // map's would still be running, until the test lets it go on.
  std::mutex m;
  std::condition_variable cv;
  bool go_on = false;
  std::vector<std::pair<std::size_t, std::size_t>> calls;
  config.decoded = [&](std::size_t done, std::size_t of) {
    std::unique_lock lock(m);
    calls.emplace_back(done, of);
    cv.wait(lock, [&] { return go_on; });
  };
  auto let_go = [&] {
    std::lock_guard lock(m);
    go_on = true;
    cv.notify_all();
  };
  std::string recovery;
  auto opened = pipeline::RouteNavigator::open(config, recovery);
  REQUIRE(opened.ok());
  pipeline::RouteNavigator& nav = **opened;
  struct LetGo {  // before the navigator's destructor waits for the worker
    std::function<void()> f;
    ~LetGo() { f(); }
  } guard{let_go};
  for (int i = 0; i < 20000 && status_of(nav).decoded_key_scenes < 1; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  NavigatorStatus s = status_of(nav);
  CHECK(s.map_loading);
  CHECK(s.decoded_key_scenes == 1);
  CHECK(s.key_scenes == 4);

  ModeRequest q;
  q.kind = ModeRequest::TeachStart;
  q.ticket = 2000;
  q.deadline_ns = 1000;
  pipeline::ModeReply r;
  nav.request(q, r, 0);
  REQUIRE(r.pending);
  pipeline::ModeReply later;
  CHECK_FALSE(nav.poll(later, 999));  // the asker still waits
  ModeRequest mark;
  mark.kind = ModeRequest::Mark;
  pipeline::ModeReply mr;
  nav.request(mark, mr, 0);
  CHECK_FALSE(mr.ok);
  CHECK(std::string(mr.reason) ==
        "refused: navd is still working out the last request (it waits for the map to load); ask again, or `stop`");
  REQUIRE(nav.poll(later, 1001));
  CHECK(later.ticket == 2000);
  CHECK_FALSE(later.ok);
  CHECK(std::string(later.reason) ==
        "teach start: refused: the map is still loading (1 of 4 key scenes decoded, 25%); nothing changed; ask again "
        "when `status` no longer shows map_loading");
  CHECK(status_of(nav).mode == NavigatorStatus::Idle);
  CHECK(status_of(nav).map_loading);
  CHECK_FALSE(nav.poll(later, 2000));  // answered once

  // STOP withdraws one at once, while the decoding goes on.
  q.ticket = 2001;
  q.deadline_ns = 0;
  nav.request(q, r, 0);
  REQUIRE(r.pending);
  ModeRequest stop;
  stop.kind = ModeRequest::Stop;
  pipeline::ModeReply st;
  nav.request(stop, st, 0);
  CHECK(st.ok);
  REQUIRE(nav.poll(later, 0));
  CHECK(later.ticket == 2001);
  CHECK(std::string(later.reason) == "teach start: refused: stopped before it was ready");
  CHECK(status_of(nav).map_loading);

  // One asked in time waits for the decoding and is worked out after it.
  q.ticket = 2002;
  nav.request(q, r, 0);
  REQUIRE(r.pending);
  CHECK_FALSE(nav.poll(later, 0));
  let_go();
  for (int i = 0; i < 20000 && !nav.poll(later, 0); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  CHECK(later.ticket == 2002);
  CHECK(later.ok);
  s = status_of(nav);
  CHECK(s.mode == NavigatorStatus::Teach);
  CHECK_FALSE(s.map_loading);
  {
    std::lock_guard lock(m);
    CHECK(calls == std::vector<std::pair<std::size_t, std::size_t>>{{1, 4}, {2, 4}, {3, 4}, {4, 4}});
  }
  CHECK(ask(nav, ModeRequest::TeachStop).ok);
}

namespace {

std::vector<uint8_t> file_bytes(const std::string& path) {
  std::vector<uint8_t> b(fs::file_size(path));
  std::FILE* f = std::fopen(path.c_str(), "rb");
  REQUIRE(f != nullptr);
  REQUIRE(std::fread(b.data(), 1, b.size(), f) == b.size());
  std::fclose(f);
  return b;
}

// A map as a version-3 navd left it: two key scenes of one sequence, the
// second its end, and a place; its bytes.
std::vector<uint8_t> version_3_map(const std::string& path) {
  {
    mapstore::MapFile f;
    REQUIRE(mapstore::MapFile::create(path, f).ok());
    for (uint32_t id = 1; id <= 2; ++id) {
      mapstore::KeyScene k;
      k.id = id;
      k.sequence = 1;
      k.reason = id == 1 ? mapstore::Reason::Start : mapstore::Reason::End;
      const mapstore::Trail trail = id == 1 ? mapstore::Trail{} : mapstore::Trail{{1.0, 0.5f, 0.0f, 0.0f, 0.0f}};
      REQUIRE(f.append(mapstore::RecordType::KeyScene, mapstore::encoded([&](std::span<uint8_t> o) {
                         return mapstore::encode_key_scene_v3(o, k, true, trail);
                       })).ok());
    }
    REQUIRE(f.append(mapstore::RecordType::Place, mapstore::encoded([](std::span<uint8_t> o) {
                       return mapstore::encode_place(o, {"end", 2});
                     })).ok());
    REQUIRE(f.seal().ok());
  }
  std::vector<uint8_t> b = file_bytes(path);
  const uint32_t version = 3;
  std::memcpy(b.data() + 8, &version, 4);
  const uint32_t crc = mapstore::mask_crc(mapstore::crc32c(std::span<const uint8_t>(b.data(), 60)));
  std::memcpy(b.data() + 60, &crc, 4);
  std::FILE* f = std::fopen(path.c_str(), "wb");
  REQUIRE(f != nullptr);
  REQUIRE(std::fwrite(b.data(), 1, b.size(), f) == b.size());
  std::fclose(f);
  return b;
}

}  // namespace

TEST_CASE("route navigator: teach start upgrades an older map before teaching; a failed upgrade refuses it, the file byte for byte") {
  TempDir dir;
  pipeline::RouteNavigatorConfig config;
  config.map_file = (dir.path / "map.navmap").string();
  std::vector<std::string> logged;
  config.journal.log = [&](const std::string& line) { logged.push_back(line); };
  const std::vector<uint8_t> v3 = version_3_map(config.map_file);
  std::string recovery;
  auto opened = pipeline::RouteNavigator::open(config, recovery);
  REQUIRE(opened.ok());
  pipeline::RouteNavigator& nav = **opened;
  CHECK(file_bytes(config.map_file) == v3);  // opening (a session that may only repeat) writes nothing
  // The upgrade's temp file cannot be made (as on a full disk or a
  // read-only directory, which root would write anyway).
  const std::string tmp = mapstore::snapshot_temp_path(config.map_file);
  REQUIRE(fs::create_directory(tmp));
  pipeline::ModeReply r = ask(nav, ModeRequest::TeachStart);
  CHECK_FALSE(r.ok);
  CHECK(std::string(r.reason) ==
        "teach start: refused: the version-3 map cannot be upgraded to version 4 (it is left as it was): File exists");
  CHECK(status_of(nav).mode == NavigatorStatus::Idle);
  REQUIRE(logged.size() == 1);
  CHECK(logged[0].find(config.map_file + ": cannot upgrade from map format version 3") == 0);
  CHECK(file_bytes(config.map_file) == v3);
  CHECK_FALSE(fs::exists(config.map_file + ".v3"));
  // A second try is the operator's: the next teach start, with room again.
  fs::remove(tmp);
  r = ask(nav, ModeRequest::TeachStart);
  REQUIRE_MESSAGE(r.ok, r.reason);
  CHECK(status_of(nav).mode == NavigatorStatus::Teach);
  CHECK(std::string(status_of(nav).note).find("map upgraded to format 4") != std::string::npos);
  REQUIRE(logged.size() == 2);
  CHECK(logged[1].find("kept as " + config.map_file + ".v3 for an older navd") != std::string::npos);
  CHECK(file_bytes(config.map_file + ".v3") == v3);
  mapstore::Map m;
  mapstore::ReadReport report;
  REQUIRE(mapstore::read_map(config.map_file, m, report).ok());
  CHECK(report.header.version == 4);
  CHECK(m.key_scenes.size() == 2);
  CHECK(ask(nav, ModeRequest::TeachStop).ok);
  REQUIRE(nav.close().ok());
}

TEST_CASE("route navigator: a map file that cannot be opened is refused by name") {
  TempDir dir;
  pipeline::RouteNavigatorConfig config;
  config.map_file = (dir.path / "missing-dir" / "map.navmap").string();
  std::string recovery;
  auto nav = pipeline::RouteNavigator::open(config, recovery);
  REQUIRE_FALSE(nav.ok());
  CHECK(nav.error().message.find(config.map_file) != std::string::npos);
  // A file that is not a map.
  config.map_file = (dir.path / "garbage.navmap").string();
  std::FILE* f = std::fopen(config.map_file.c_str(), "wb");
  std::fputs("this is not a navd map file, just some bytes of text........................", f);
  std::fclose(f);
  nav = pipeline::RouteNavigator::open(config, recovery);
  REQUIRE_FALSE(nav.ok());
  CHECK(nav.error().message.find("garbage.navmap") != std::string::npos);
}

namespace {

// The camera at half resolution (quick), intrinsics scaled.
pipeline::CameraModel half(pipeline::CameraModel c) {
  c.width /= 2;
  c.height /= 2;
  c.K = cv::Matx33d(c.K(0, 0) / 2, 0, (c.K(0, 2) + 0.5) / 2 - 0.5, 0, c.K(1, 1) / 2, (c.K(1, 2) + 0.5) / 2 - 0.5, 0, 0, 1);
  return c;
}

}  // namespace

TEST_CASE("route navigator, closed loop: a corridor route taught by requests is repeated by them") {
  TempDir dir;
  auto world = sim::load_world(std::string(NAVD_SOURCE_DIR) + "/tools/nomad-sim/worlds/corridor.yaml");
  REQUIRE(world.ok());
  // The corridor's first 6 m, two places.
  sim::Route route;
  route.name = "short";
  route.waypoints = {{{3.0, 0.0}, std::nullopt, "first"}, {{6.0, 0.0}, std::nullopt, "second"}};
  pipeline::RouteNavigatorConfig config;
  config.map_file = (dir.path / "map.navmap").string();
  config.camera = half(config.camera);
  std::string recovery;
  auto opened = pipeline::RouteNavigator::open(config, recovery);
  REQUIRE(opened.ok());
  pipeline::RouteNavigator& nav = **opened;
  sim::SimLoopConfig sc;
  sc.camera_hz = 7.5;
  sc.servo_hz = 10;
  sim::SimLoop loop(*world, config.camera, sc);
  sim::Guide guide(route, sc.driver);
  pipeline::NavigatorOutput out;
  REQUIRE(ask(nav, ModeRequest::TeachStart).ok);
  std::map<std::string, cv::Point2d> taught;
  while (!guide.done() && loop.t() < 120) {
    loop.step();
    if (loop.frame_ready())
      out = nav.on_frame(loop.grey(), loop.frame_seq(), pipeline::MarkerPredictions{}, pipeline::odometry_sample(loop.odometry()),
                         loop.frame_stamp_ns());
    if (!loop.servo_tick()) continue;
    const sim::SimTruth t = loop.truth();
    const sim::GuideCommand g = guide.update(t.robot.x_m, t.robot.y_m, t.robot.steer_rad, t.robot.turret_rad, loop.t());
    if (!g.mark.empty()) {
      REQUIRE(ask(nav, ModeRequest::Mark, std::string(g.mark).c_str()).ok);
      taught[std::string(g.mark)] = {t.camera.position[0], t.camera.position[1]};
    }
    loop.command(g.trans_mps, g.steer_radps, g.turret_radps);
  }
  REQUIRE(guide.done());
  REQUIRE(ask(nav, ModeRequest::TeachStop).ok);
  REQUIRE(taught.size() == 2);
  MESSAGE("taught: ", nav.map().key_scenes.size(), " key scenes");
  // Back at the end of the route, the robot is known to be at its last key
  // scene; repeat to the first place means driving back: refused or driven,
  // the planner says. Repeat instead from a fresh start: restart the loop.
  sim::SimLoop again(*world, config.camera, sc);
  // The navigator knows where the route began only through `where`.
  for (int i = 0; i < 3; ++i) {
    again.step();
    while (!again.frame_ready()) again.step();
    out = nav.on_frame(again.grey(), again.frame_seq(), pipeline::MarkerPredictions{}, pipeline::odometry_sample(again.odometry()),
                       again.frame_stamp_ns());
  }
  const pipeline::ModeReply w = ask(nav, ModeRequest::Where);
  REQUIRE_MESSAGE(w.ok, w.reason);
  CHECK(w.key_scene != 0);
  REQUIRE(ask(nav, ModeRequest::JunctionAccept).ok);
  CHECK(status_of(nav).current_key_scene == w.key_scene);
  const pipeline::ModeReply r = ask(nav, ModeRequest::Repeat, "second");
  REQUIRE_MESSAGE(r.ok, r.reason);
  CHECK(status_of(nav).mode == NavigatorStatus::Repeat);
  CHECK(std::string(status_of(nav).goal) == "second");
  // The predictor stage as navd runs it, here in step with the frames: each
  // frame's PredictorInput gives the predictions the next frame gets. Its
  // accuracy is checked leaving out, in turn, each marker the Repeater
  // tracks: predicted from the others, against where it is tracked.
  const pipeline::CameraModel& cam = config.camera;
  pipeline::KeyScenePredictor predictor(pipeline::PredictorConfig{.focal_px = cam.focal_px()});
  pipeline::KnownScene scratch;
  pipeline::MarkerPredictions predictions;
  std::vector<double> left_out_px;
  int within_3_sigma = 0, predicted_frames = 0;
  while (again.t() < 120) {
    again.step();
    if (again.frame_ready()) {
      out = nav.on_frame(again.grey(), again.frame_seq(), predictions, pipeline::odometry_sample(again.odometry()),
                         again.frame_stamp_ns());
      pipeline::predict_markers(out.predictor_input, cam, predictor, scratch, predictions);
      if (predictions.key_scene != 0 && predictions.failure == 0) ++predicted_frames;
      const pipeline::PredictorInput& in = out.predictor_input;
      for (int i = 0; i < in.count; ++i) {
        if (!in.seen[i] || !in.depth_known[i]) continue;
        pipeline::PredictorInput without = in;
        without.seen[i] = false;
        pipeline::MarkerPredictions p;
        pipeline::predict_markers(without, cam, predictor, scratch, p);
        const auto tracked = cam.pixel_from_level({in.u[i], in.v[i]});
        for (int k = 0; k < p.count && tracked; ++k) {
          if (p.id[k] != in.id[i]) continue;
          const double e = std::hypot(p.x[k] - tracked->x, p.y[k] - tracked->y);
          left_out_px.push_back(e);
          within_3_sigma += e <= 3.0 * p.sigma_px[k] ? 1 : 0;
        }
      }
    }
    if (status_of(nav).mode == NavigatorStatus::Idle) break;
    if (again.servo_tick()) {
      if (out.command.hold) again.stop();
      else again.command(out.command.trans_mps, out.command.steer_radps, out.command.turret_radps);
    }
  }
  const NavigatorStatus s = status_of(nav);
  INFO(s.note);
  CHECK(s.mode == NavigatorStatus::Idle);
  CHECK(std::string(s.note).rfind("repeat -> idle: arrived at 'second'", 0) == 0);
  CHECK(std::string(s.place) == "second");
  const cv::Vec3d p = again.truth().camera.position;
  const double err_cm = 100 * std::hypot(p[0] - taught["second"].x, p[1] - taught["second"].y);
  MESSAGE("repeat to 'second': ", err_cm, " cm from the taught camera position, ", again.t(), " s simulated");
  CHECK(err_cm < 2.0);
  REQUIRE(!left_out_px.empty());
  std::sort(left_out_px.begin(), left_out_px.end());
  const double median = left_out_px[left_out_px.size() / 2];
  const double covered = static_cast<double>(within_3_sigma) / static_cast<double>(left_out_px.size());
  MESSAGE("predictor, each tracked marker left out in turn: ", left_out_px.size(), " predictions, median ", median,
          " px, p90 ", left_out_px[left_out_px.size() * 9 / 10], " px, ", 100 * covered, "% within 3 sigma; ",
          predicted_frames, " frames located");
  CHECK(predicted_frames > 0);
  CHECK(median < 3.0);
  CHECK(covered > 0.8);
}

TEST_CASE("route navigator: a repeat servoing while the robot stands or dithers, no key scene passed, fails after repeat.no_progress_s") {
  // The base standing, or dithering about a spot (the demo's repeat to
  // home stood so for 190 s, at up to 3 cm/s either way): the odometry
  // alternates 2 cm and a third of a degree of turret about the start each
  // frame.
  // Creeping, 6 cm every 4 s, the robot makes progress however slowly: the
  // repeat is left alone.
  enum { Standing, Dithering, Creeping } motion = Standing;
  SUBCASE("standing") {}
  SUBCASE("dithering") { motion = Dithering; }
  SUBCASE("creeping") { motion = Creeping; }
  TempDir dir;
  auto world = sim::load_world(std::string(NAVD_SOURCE_DIR) + "/tools/nomad-sim/worlds/corridor.yaml");
  REQUIRE(world.ok());
  pipeline::RouteNavigatorConfig config;
  config.map_file = (dir.path / "map.navmap").string();
  config.camera = half(config.camera);
  // A servo law that asks for no motion at all: the Repeater servos on a
  // set it tracks and commands nothing, as it did for 100 s, 40 cm short of
  // building_loop's crossing in the demo. The robot stands where it is.
  config.repeat.servo.gain = 0.0;
  config.no_progress_s = 5.0;
  std::string recovery;
  auto opened = pipeline::RouteNavigator::open(config, recovery);
  REQUIRE(opened.ok());
  pipeline::RouteNavigator& nav = **opened;
  sim::Renderer renderer(*world, config.camera);
  uint64_t seq = 0;
  REQUIRE(ask(nav, ModeRequest::TeachStart).ok);
  drive(nav, *world, config.camera, renderer, 0.0, 3.0, seq);
  REQUIRE(ask(nav, ModeRequest::Mark, "far").ok);
  drive(nav, *world, config.camera, renderer, 3.0, 0.5, seq);
  REQUIRE(ask(nav, ModeRequest::TeachStop).ok);
  // Back at the start: `where` there, confirmed, then the repeat.
  cv::Mat frame(config.camera.height, config.camera.width, CV_8UC1);
  renderer.render(sim::camera_pose(config.camera, 0.0, 0.0, 0.0), frame);
  pipeline::OdometrySample odo;
  auto step = [&] {
    odo.seq = ++seq;
    const double side = motion == Dithering ? (seq % 2 ? 1.0 : -1.0) : 0.0;
    odo.x_m = motion == Creeping ? 0.06 * static_cast<double>(seq / 40) : 0.02 * side;
    odo.turret_rad = 0.006 * side;
    return nav.on_frame(frame, seq, pipeline::MarkerPredictions{}, odo, static_cast<int64_t>(seq) * 100'000'000);
  };
  step();
  const pipeline::ModeReply w = ask(nav, ModeRequest::Where);
  REQUIRE_MESSAGE(w.ok, w.reason);
  REQUIRE(ask(nav, ModeRequest::JunctionAccept).ok);
  const pipeline::ModeReply r = ask(nav, ModeRequest::Repeat, "far");
  REQUIRE_MESSAGE(r.ok, r.reason);
  // 10 frames a second; the last frame with the Repeater servoing, and
  // since when the last key scene reached has not changed.
  double servoing_s = -1.0, still_since_s = -1.0, ended_s = -1.0;
  uint32_t key_scene = 0;
  for (int i = 0; i < 300 && ended_s < 0; ++i) {
    const pipeline::NavigatorOutput out = step();
    const double t_s = static_cast<double>(seq) * 0.1;
    const NavigatorStatus s = status_of(nav);
    CHECK(out.command.trans_mps == 0.0);
    CHECK(out.command.turret_radps == 0.0);
    if (s.mode == NavigatorStatus::Idle) {
      ended_s = t_s;
      break;
    }
    if (s.servoable) servoing_s = t_s;
    if (s.current_key_scene != key_scene || still_since_s < 0) still_since_s = t_s;
    key_scene = s.current_key_scene;
  }
  const NavigatorStatus s = status_of(nav);
  INFO(s.note);
  if (motion == Creeping) {
    // Six times no_progress_s, servoing all along.
    CHECK(ended_s < 0);
    CHECK(s.servoable);
    return;
  }
  REQUIRE(ended_s > 0);
  CHECK_FALSE(s.servoable);  // idle: nothing is servoed on
  CHECK(s.markers == 0);
  CHECK(std::string(s.note).rfind("repeat -> idle: no progress: servoing, the robot still for 5 s", 0) == 0);
  CHECK(std::string(s.note).find("(repeat.no_progress_s)") != std::string::npos);
  // It was servoing to the end, and it stood still the whole 5 s first.
  CHECK(servoing_s == doctest::Approx(ended_s - 0.1));
  CHECK(ended_s - still_since_s >= 5.0);
  // Where it stood is where the next repeat starts.
  CHECK(s.current_key_scene != 0);
  CHECK(s.goal[0] == '\0');
}
