// The teach journal: what the tracking loop hands over reaches the file in
// order and fdatasync'ed; the loop's side never allocates; a process killed
// with SIGKILL mid-teach keeps every key scene it was told was durable, and
// nothing half; and how long durability takes (measured, not asserted).
#include <doctest/doctest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <new>
#include <random>
#include <thread>

#include "map_fixtures.hpp"
#include "map_store/map_file.hpp"
#include "pipeline/map_journal.hpp"
#include "rt/clock.hpp"

// Counts allocations made by the current thread while counting is on: the
// proof that the producer side of the journal does not allocate.
namespace {
thread_local bool g_counting = false;
thread_local std::size_t g_allocations = 0;
}  // namespace

// GCC sees malloc'ed memory reach free() through the replaced operators and
// warns of a mismatch that replacing both sides makes impossible.
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
void* operator new(std::size_t n) {
  if (g_counting) ++g_allocations;
  if (void* p = std::malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }

namespace {

using fixtures::TempDir;
using mapstore::Map;
using pipeline::MapJournal;

std::unique_ptr<MapJournal> open_journal(const std::string& path, Map& map, std::string& note,
                                         const pipeline::MapJournalConfig& config = {}) {
  auto j = MapJournal::open(path, map, note, config);
  REQUIRE_MESSAGE(j.ok(), (j.ok() ? "" : j.error().message));
  return std::move(j.value());
}

// Waits for `ticket` to be durable; false after 30 s (a lost record, not a slow disk).
bool wait_durable(const MapJournal& j, uint64_t ticket) {
  const int64_t give_up = rt::now_ns() + 30 * rt::kNsPerSec;
  while (j.durable() < ticket) {
    if (rt::now_ns() > give_up) return false;
    std::this_thread::sleep_for(std::chrono::microseconds(50));
  }
  return true;
}

// The child of the kill -9 test: teaches key scene after key scene and
// writes each id to `fd` once the journal reports it durable.
[[noreturn]] void teach_until_killed(const std::string& path, int fd) {
  Map map;
  std::string note;
  auto opened = MapJournal::open(path, map, note);
  if (!opened.ok()) ::_exit(2);
  MapJournal& j = *opened.value();
  uint32_t reported = 0;
  for (uint32_t id = 1;; ++id) {
    const auto k = fixtures::sample_key_scene(id, 1);
    const auto trail = id == 1 ? mapstore::Trail{} : fixtures::sample_trail(id);
    while (j.key_scene(k, true, trail) == 0) ::usleep(1000);
    for (const uint64_t durable = j.durable(); reported < durable;) {
      ++reported;
      if (::write(fd, &reported, sizeof reported) != sizeof reported) ::_exit(3);
    }
    ::usleep(300);
  }
}

}  // namespace

TEST_CASE("journal: edits reach the file in order, durable, and replay to the same map") {
  TempDir dir;
  const std::string path = dir.file("taught.navmap");
  Map map, expected;
  std::string note;
  auto j = open_journal(path, map, note);
  CHECK(map.key_scenes.empty());
  uint64_t ticket = 0;
  for (uint32_t id = 1; id <= 4; ++id) {
    const auto k = fixtures::sample_key_scene(id, 1);
    const auto trail = id == 1 ? mapstore::Trail{} : fixtures::sample_trail(id);
    REQUIRE(expected.add_key_scene(k, true, trail).empty());
    const uint64_t t = j->key_scene(k, true, trail);
    CHECK(t == ticket + 1);
    ticket = t;
  }
  const mapstore::Place place{"charger", 3};
  const mapstore::Location loc{1, mapstore::LocationKind::Divergence, {2}};
  REQUIRE(expected.put_place(place).empty());
  REQUIRE(expected.put_location(loc).empty());
  REQUIRE(expected.split(1, 2, 2).empty());
  REQUIRE(expected.append(2, 1, fixtures::sample_trail(9)).empty());
  CHECK(j->place(place) == 5);
  CHECK(j->location(loc) == 6);
  CHECK(j->split(1, 2, 2) == 7);
  CHECK(j->append(2, 1, fixtures::sample_trail(9)) == 8);
  REQUIRE(wait_durable(*j, 8));
  // Durable means on disk now, before the writer stops.
  Map on_disk;
  mapstore::ReadReport r;
  REQUIRE(mapstore::read_map(path, on_disk, r).ok());
  CHECK(on_disk == expected);
  REQUIRE(j->close().ok());
  CHECK(j->stats().durable == 8);
  CHECK(j->stats().batches >= 1);

  // Reopening recovers the map and continues after it.
  auto again = open_journal(path, map, note);
  CHECK(map == expected);
  const auto k5 = fixtures::sample_key_scene(5, 1);
  REQUIRE(expected.add_key_scene(k5, true, {}).empty());
  CHECK(again->key_scene(k5, true, {}) == 1);
  REQUIRE(again->close().ok());
  REQUIRE(mapstore::read_map(path, on_disk, r).ok());
  CHECK(on_disk == expected);
  CHECK(r.vouched_seq == r.records);  // closed sealed: damage anywhere would be refused
}

TEST_CASE("journal: close() writes everything pushed before it") {
  TempDir dir;
  const std::string path = dir.file("burst.navmap");
  Map map;
  std::string note;
  pipeline::MapJournalConfig config;
  config.slots = 64;
  auto j = open_journal(path, map, note, config);
  uint64_t pushed = 0;
  for (uint32_t id = 1; id <= 40; ++id)
    if (j->key_scene(fixtures::sample_key_scene(id, 1), true, {}) != 0) pushed = id; else break;
  REQUIRE(pushed == 40);
  REQUIRE(j->close().ok());
  CHECK(j->durable() == 40);
  mapstore::ReadReport r;
  REQUIRE(mapstore::read_map(path, map, r).ok());
  CHECK(map.sequence(1)->key_scenes.size() == 40);
}

TEST_CASE("journal: a record larger than a slot is refused, counted, and leaves the slot free") {
  TempDir dir;
  Map map;
  std::string note;
  pipeline::MapJournalConfig config;
  config.slots = 1;
  config.slot_bytes = 4096;
  auto j = open_journal(dir.file("small.navmap"), map, note, config);
  CHECK(j->key_scene(fixtures::sample_key_scene(1, 1), true, {}) == 0);
  CHECK(j->stats().rejected_size == 1);
  const uint64_t t = j->place({"door", 1});  // would be an invalid edit on replay, but fits
  CHECK(t == 1);
  REQUIRE(j->close().ok());
}

TEST_CASE("journal: the producer side does not allocate") {
  TempDir dir;
  Map map;
  std::string note;
  auto j = open_journal(dir.file("noalloc.navmap"), map, note);
  const auto k1 = fixtures::sample_key_scene(1, 1), k2 = fixtures::sample_key_scene(2, 1);
  const auto trail = fixtures::sample_trail(2);
  const mapstore::Place place{"a name long enough to defeat the small-string buffer", 1};
  const mapstore::Location loc{1, mapstore::LocationKind::Both, {1, 2}};
  g_allocations = 0;
  g_counting = true;
  const uint64_t t1 = j->key_scene(k1, true, {});
  const uint64_t t2 = j->key_scene(k2, true, trail);
  const uint64_t t3 = j->place(place);
  const uint64_t t4 = j->location(loc);
  const uint64_t t5 = j->append(2, 1, trail);
  const uint64_t durable = j->durable();
  g_counting = false;
  CHECK(g_allocations == 0);
  CHECK(std::vector<uint64_t>{t1, t2, t3, t4, t5} == std::vector<uint64_t>{1, 2, 3, 4, 5});
  CHECK(durable <= t5);
  REQUIRE(j->close().ok());
}

TEST_CASE("journal: a child killed with SIGKILL mid-teach keeps every key scene reported durable, and nothing half") {
  std::mt19937 rng(20261214);
  uint64_t total_reported = 0;
  for (int run = 0; run < 30; ++run) {
    CAPTURE(run);
    TempDir dir;
    const std::string path = dir.file("killed.navmap");
    int fds[2];
    REQUIRE(::pipe(fds) == 0);
    const pid_t pid = ::fork();
    REQUIRE(pid >= 0);
    if (pid == 0) {
      ::close(fds[0]);
      teach_until_killed(path, fds[1]);
    }
    ::close(fds[1]);
    std::this_thread::sleep_for(std::chrono::milliseconds(std::uniform_int_distribution<int>(5, 150)(rng)));
    REQUIRE(::kill(pid, SIGKILL) == 0);
    int status = 0;
    REQUIRE(::waitpid(pid, &status, 0) == pid);
    CHECK((WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL));
    std::vector<uint32_t> reported;
    for (uint32_t id = 0; ::read(fds[0], &id, sizeof id) == sizeof id;) reported.push_back(id);
    ::close(fds[0]);
    total_reported += reported.size();

    if (!std::filesystem::exists(path)) {
      CHECK(reported.empty());  // killed before the map existed
      continue;
    }
    Map map;
    mapstore::ReadReport r;
    mapstore::MapFile f;
    const auto s = mapstore::MapFile::open(path, map, r, f);
    REQUIRE_MESSAGE(s.ok(), s.message);
    const uint32_t durable = reported.empty() ? 0 : reported.back();
    const auto* seq = map.sequence(1);
    const std::size_t kept = seq == nullptr ? 0 : seq->key_scenes.size();
    CHECK(kept >= durable);
    CHECK(map.key_scenes.size() == kept);
    for (std::size_t i = 0; i < kept; ++i) {
      const auto id = static_cast<uint32_t>(i + 1);
      REQUIRE(seq->key_scenes[i] == id);
      CHECK(*map.key_scene(id) == fixtures::sample_key_scene(id, 1));
      if (i > 0) CHECK(seq->trails[i - 1] == fixtures::sample_trail(id));
    }
  }
  CHECK(total_reported > 0);  // the runs did reach durable key scenes
}

TEST_CASE("journal: durability latency and bytes per key scene (measured, not asserted)") {
  TempDir dir;
  const std::string path = dir.file("latency.navmap");
  Map map;
  std::string note;
  auto j = open_journal(path, map, note);
  const uint64_t empty_bytes = fixtures::file_size(path);
  constexpr int kScenes = 200;
  std::vector<double> ms;
  for (uint32_t id = 1; id <= kScenes; ++id) {
    const auto k = fixtures::sample_key_scene(id, 1);
    const auto trail = id == 1 ? mapstore::Trail{} : fixtures::sample_trail(id, 10);
    const int64_t t0 = rt::now_ns();
    const uint64_t ticket = j->key_scene(k, true, trail);
    REQUIRE(ticket == id);
    REQUIRE(wait_durable(*j, ticket));
    ms.push_back(static_cast<double>(rt::now_ns() - t0) / rt::kNsPerMs);
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  REQUIRE(j->close().ok());
  std::sort(ms.begin(), ms.end());
  const double bytes = static_cast<double>(fixtures::file_size(path) - empty_bytes) / kScenes;
  const auto& k = fixtures::sample_key_scene(1, 1);
  MESSAGE("key scene push to durable over ", kScenes, " key scenes: p50 ", ms[kScenes / 2], " ms, p99 ",
          ms[kScenes * 99 / 100], " ms, max ", ms.back(), " ms; ", bytes, " bytes per key scene (",
          k.markers.size(), " markers, ", k.thumbnail.pixels.size(), "-byte thumbnail, 10 odometry samples)");
}

TEST_CASE("journal sink: after the first refused edit nothing more is forwarded, so the file stays a consistent prefix") {
  TempDir dir;
  const std::string path = dir.file("prefix.navmap");
  Map map;
  std::string note;
  pipeline::MapJournalConfig config;
  config.slot_bytes = 4096;  // the sample key scenes do not fit
  auto j = open_journal(path, map, note, config);
  pipeline::JournalSink sink(*j);
  auto small = fixtures::sample_key_scene(1, 1);
  small.markers.resize(1);
  small.thumbnail = {};
  sink.key_scene(small, true, {});
  CHECK(sink.last_ticket() == 1);
  sink.key_scene(fixtures::sample_key_scene(2, 1), true, {});  // refused: too big
  CHECK(sink.stalled());
  sink.place({"after", 2});  // names the refused key scene: must not reach the file
  sink.place({"before", 1});
  CHECK(sink.last_ticket() == 1);
  REQUIRE(j->close().ok());
  mapstore::ReadReport r;
  REQUIRE(mapstore::read_map(path, map, r).ok());
  CHECK(map.key_scenes.size() == 1);
  CHECK(map.places.empty());
}
