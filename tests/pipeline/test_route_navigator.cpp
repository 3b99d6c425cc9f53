// navd's navigator over a real map file: teaching through requests and
// rendered corridor frames journals key scenes that are on disk when status
// says so; a reopened map is the one taught; a teach session cut short (no
// stop) is closed at its last durable key scene on reopening and status says
// so; nonsense requests are refused with a reason and change nothing.
#include <doctest/doctest.h>

#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <thread>

#include "map_store/map_file.hpp"
#include "pipeline/route_navigator.hpp"
#include "renderer.hpp"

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

pipeline::ModeReply ask(pipeline::RouteNavigator& nav, ModeRequest::Kind kind, const char* name = "") {
  ModeRequest q;
  q.kind = kind;
  std::snprintf(q.name, sizeof q.name, "%s", name);
  pipeline::ModeReply r;
  nav.request(q, r, 0);
  return r;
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
    nav.on_frame(frame, seq, pipeline::Prediction{}, odo, static_cast<int64_t>(seq) * 100'000'000);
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
    REQUIRE_MESSAGE(nav.ok(), nav.error().message);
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
    drive(**nav, *world, config.camera, renderer, 4.0, 0.5, seq);
    REQUIRE(ask(**nav, ModeRequest::Mark).ok);
    CHECK(std::string(status_of(**nav).place) == "place-2");
    // No stop: the session is cut short (as by a crash after the last sync).
  }
  auto nav = pipeline::RouteNavigator::open(config, recovery);
  REQUIRE(nav.ok());
  CHECK(recovery.find("the teach session interrupted at key scene") != std::string::npos);
  CHECK(std::string(status_of(**nav).recovery) == recovery.substr(0, 159));
  CHECK(status_of(**nav).current_key_scene == 0);  // never assumed after a restart
  CHECK(std::string(ask(**nav, ModeRequest::Repeat, "poster").reason).find("is not known") != std::string::npos);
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
