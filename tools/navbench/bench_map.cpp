// navbench map: what a taught map costs and how safely and quickly it is
// kept. Bytes per key scene, per metre of route (with and without
// thumbnails) and key scenes per metre from teaching each world's route in
// process; the teach journal's push-to-durable latency on real files; the
// time to open a 1 km map made of the worlds' taught key scenes, and a
// synthetic one (the worst case). Targets (issue 8): <= 8 KiB per metre
// including thumbnails, durable p99 <= 1 s, a 1 km map opens in under 1 s.
#include <fcntl.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <random>
#include <thread>
#include <vector>

#include "benches.hpp"
#include "map_store/map_file.hpp"
#include "map_store/records.hpp"
#include "map_store/thumbnail.hpp"
#include "pipeline/camera_model.hpp"
#include "pipeline/map_journal.hpp"
#include "pipeline/teacher.hpp"
#include "repeat_run.hpp"
#include "rt/clock.hpp"
#include "world.hpp"

namespace navbench {
namespace {

struct Options {
  std::string worlds = NAVD_SOURCE_DIR "/tools/nomad-sim/worlds";
  std::string camera = NAVD_SOURCE_DIR "/tools/nomad-sim/cameras/nomad-camera.yaml";
  bool no_worlds = false;       // skip the teaching runs (quick: journal and synthetic map only)
  int journal_scenes = 300;     // key scenes pushed through the journal
  double journal_pace_ms = 20;  // between pushes (teaching records a key scene every second or so)
  double km = 1.0;              // the synthetic map's route length
  double density = 0.0;         // its key scenes per metre; 0: the worlds' measured density (2 without)
  std::string dir;              // where the temporary files go (default: the system's temp dir)
};

// A scratch directory removed at scope exit.
class TempDir {
 public:
  explicit TempDir(const std::string& base) {
    std::string t = ((base.empty() ? std::filesystem::temp_directory_path() : std::filesystem::path(base)) /
                     "navbench-map-XXXXXX")
                        .string();
    if (::mkdtemp(t.data()) == nullptr) throw std::runtime_error("cannot make a temporary directory under " + t);
    path_ = t;
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  std::string file(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

// A synthetic key scene's markers: the taught worlds' mean mix when it was
// measured, else about what the Teacher keeps (16 SSD patches at most).
struct Mix {
  int ssd = 12, colour = 2, rectangles = 1;
  std::string text() const {
    return std::to_string(ssd) + " SSD, " + std::to_string(colour) + " colour, " + std::to_string(rectangles) +
           " rectangle, 64 x 48 thumbnail";
  }
};

// What the Teacher records at a marker event: SSD patches (21 x 21
// templates), colour patches, rectangles, a 64 x 48 thumbnail, the odometry
// since the last key scene at the trail's 0.1 m.
mapstore::KeyScene synthetic_key_scene(uint32_t id, uint32_t sequence, double x_m, std::mt19937& rng,
                                       int ssd_patches, int colour_patches, int rectangles) {
  std::uniform_int_distribution<int> byte(0, 255);
  std::uniform_real_distribution<float> px(20.0f, 600.0f);
  mapstore::KeyScene k;
  k.id = id;
  k.sequence = sequence;
  k.frame = {id * 15ull, id * 0.5, "frame_" + std::to_string(id * 15) + ".png"};
  k.pose = {x_m, 0.0, 0.0, 0.0};
  k.reason = id % 2 ? mapstore::Reason::Appeared : mapstore::Reason::Disappeared;
  k.servoable = true;
  uint32_t mid = id * 100;
  auto corners = [&](float half) {
    const float x = px(rng), y = px(rng) * 0.75f;
    return std::array<mapstore::Point2, 4>{{{x - half, y - half}, {x + half, y - half}, {x + half, y + half}, {x - half, y + half}}};
  };
  for (int i = 0; i < ssd_patches; ++i) {
    mapstore::Marker m;
    m.id = mid++;
    m.kind = mapstore::MarkerKind::SsdPatch;
    m.corners = corners(10.5f);
    // A view's template: a gradient with some texture and noise (random
    // bytes would be stored raw, and not cost the decoding real ones do).
    m.patch.side = 21;
    m.patch.pixels.resize(21 * 21);
    const int base = byte(rng) / 2, slope = byte(rng) % 7 - 3;
    for (int p = 0; p < 21 * 21; ++p)
      m.patch.pixels[static_cast<std::size_t>(p)] =
          static_cast<uint8_t>(std::clamp(base + slope * (p % 21) + (p / 21) * 2 + ((p * 7) % 13) + byte(rng) % 9, 0, 255));
    m.depth = {true, 3.0f, 0.05f, -0.2f, 0.01f};
    k.markers.push_back(std::move(m));
  }
  for (int i = 0; i < colour_patches; ++i) {
    mapstore::Marker m;
    m.id = mid++;
    m.kind = mapstore::MarkerKind::ColourPatch;
    m.corners = corners(15.0f);
    m.colour.hue_bins = 30;
    m.colour.saturation_bins = 32;
    m.colour.histogram.assign(30 * 32, 0.0f);
    for (int b = 0; b < 40; ++b) m.colour.histogram[static_cast<std::size_t>(byte(rng) * 3 + b) % 960] = 0.025f;
    m.colour.area_px = 500.0f;
    k.markers.push_back(std::move(m));
  }
  for (int i = 0; i < rectangles; ++i) {
    mapstore::Marker m;
    m.id = mid++;
    m.kind = mapstore::MarkerKind::Rectangle;
    m.corners = corners(40.0f);
    m.rectangle = {1.4f, 90.0f, 20.0f, 50.0f};
    k.markers.push_back(std::move(m));
  }
  k.thumbnail.width = 64;
  k.thumbnail.height = 48;
  k.thumbnail.pixels.resize(64 * 48);
  for (auto& p : k.thumbnail.pixels) p = static_cast<uint8_t>(byte(rng));
  // Coded as the Teacher codes it (its default quality), so opening decodes it.
  mapstore::compress_thumbnail(k.thumbnail, pipeline::TeachConfig{}.thumbnail_quality);
  return k;
}

mapstore::Trail synthetic_trail(double from_m, double to_m) {
  mapstore::Trail t;
  for (double x = from_m; x < to_m; x += 0.1)
    t.push_back({x, static_cast<float>(x), 0.0f, 0.0f, 0.0f});
  return t;
}

struct JournalFigures {
  std::vector<double> ms;  // push to durable, per key scene
  uint64_t batches = 0;
  uint64_t rejected = 0;
  double bytes_per_key_scene = 0;
};

// Key scenes pushed at a teaching pace from this thread while a watcher
// notes when each ticket became durable (MapJournal::durable()), as navd's
// operator display would: the latency the guide sees, on this disk.
JournalFigures journal_latency(const Options& opt, const Mix& mix, const TempDir& dir) {
  const std::string path = dir.file("journal.navmap");
  mapstore::Map map;
  std::string note;
  auto opened = pipeline::MapJournal::open(path, map, note);
  if (!opened) throw std::runtime_error(opened.error().message);
  auto& j = **opened;
  const int n = opt.journal_scenes;
  std::vector<int64_t> pushed(static_cast<std::size_t>(n) + 1, 0);
  std::vector<std::atomic<int64_t>> durable_at(static_cast<std::size_t>(n) + 1);
  for (auto& d : durable_at) d.store(0);
  std::atomic<bool> done{false};
  std::thread watcher([&] {
    uint64_t seen = 0;
    while (!done.load() || seen < static_cast<uint64_t>(n)) {
      const uint64_t d = std::min<uint64_t>(j.durable(), static_cast<uint64_t>(n));
      const int64_t now = rt::now_ns();
      for (; seen < d; ++seen) durable_at[seen + 1].store(now);
      if (j.failed()) break;
      std::this_thread::sleep_for(std::chrono::microseconds(100));
    }
  });
  std::mt19937 rng(1);
  std::vector<mapstore::KeyScene> scenes;
  for (int i = 1; i <= n; ++i)
    scenes.push_back(synthetic_key_scene(static_cast<uint32_t>(i), 1, 0.5 * i, rng, mix.ssd, mix.colour, mix.rectangles));
  const mapstore::Trail trail = synthetic_trail(0.0, 0.5);
  JournalFigures f;
  const auto start_bytes = std::filesystem::file_size(path);
  for (int i = 1; i <= n; ++i) {
    uint64_t ticket = 0;
    for (;;) {
      pushed[static_cast<std::size_t>(i)] = rt::now_ns();
      ticket = j.key_scene(scenes[static_cast<std::size_t>(i - 1)], true,
                           i == 1 ? std::span<const mapstore::OdometrySample>{} : std::span(trail));
      if (ticket != 0) break;
      ++f.rejected;  // every slot in flight: the loop keeps the edit and retries, as navd's does
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    if (ticket != static_cast<uint64_t>(i)) throw std::runtime_error("journal: tickets out of order");
    std::this_thread::sleep_for(std::chrono::microseconds(static_cast<int64_t>(opt.journal_pace_ms * 1000)));
  }
  done.store(true);
  watcher.join();
  if (j.failed()) throw std::runtime_error("journal: " + j.error());
  f.batches = j.stats().batches;
  for (int i = 1; i <= n; ++i)
    f.ms.push_back(static_cast<double>(durable_at[static_cast<std::size_t>(i)].load() - pushed[static_cast<std::size_t>(i)]) /
                   rt::kNsPerMs);
  (void)j.close();
  f.bytes_per_key_scene = static_cast<double>(std::filesystem::file_size(path) - start_bytes) / n;
  return f;
}

struct OpenFigures {
  double route_m = 0, density = 0;
  std::size_t key_scenes = 0;
  uint64_t bytes = 0;
  double cold_ms = 0, warm_ms = 0;  // MapFile::open as navd opens it, page cache dropped for the file / warm
  double warm_cpu_ms = 0;           // its thread CPU time, warm: what the load on this machine cannot inflate
  double decode_cpu_ms = 0;         // then decode_deferred's (navd: on the navigator's worker, after the open)
  double eager_cpu_ms = 0;          // the open decoding everything (Decode::Now: navmap, tests)
};

// Drops the file's pages from the page cache (they are clean once synced),
// so the open reads the disk as after a reboot.
void drop_cache(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return;
  (void)::fdatasync(fd);
  (void)::posix_fadvise(fd, 0, 0, POSIX_FADV_DONTNEED);
  ::close(fd);
}

// Opens the map file `path` (of n key scenes) as navd opens it, three times
// cold and three warm, and once decoding everything (see OpenFigures).
OpenFigures measure_open(const std::string& path, std::size_t n) {
  OpenFigures o;
  o.key_scenes = n;
  o.bytes = std::filesystem::file_size(path);
  double last_cpu_ms = 0, last_decode_cpu_ms = 0;
  auto thread_cpu_ms = [] {
    timespec c{};
    ::clock_gettime(CLOCK_THREAD_CPUTIME_ID, &c);
    return static_cast<double>(c.tv_sec) * 1e3 + static_cast<double>(c.tv_nsec) / 1e6;
  };
  mapstore::Map eager;
  // As navd opens it (RouteNavigator: templates and thumbnails left coded,
  // decoded next on its worker), or decoding everything at once.
  auto timed_open = [&](bool cold, mapstore::Decode decode) {
    if (cold) drop_cache(path);
    mapstore::Map map;
    mapstore::ReadReport report;
    mapstore::MapFile file;
    const double c0 = thread_cpu_ms();
    const int64_t t0 = rt::now_ns();
    const auto s = mapstore::MapFile::open(path, map, report, file, decode);
    const double ms = static_cast<double>(rt::now_ns() - t0) / rt::kNsPerMs;
    const double c1 = thread_cpu_ms();
    last_cpu_ms = c1 - c0;
    if (!s.ok()) throw std::runtime_error(s.message);
    if (map.key_scenes.size() != n) throw std::runtime_error(path + ": key scenes lost on open");
    if (decode == mapstore::Decode::Deferred) {
      if (const std::string e = mapstore::decode_deferred(map); !e.empty()) throw std::runtime_error(e);
      last_decode_cpu_ms = thread_cpu_ms() - c1;
      if (!eager.key_scenes.empty() && !(map == eager))
        throw std::runtime_error(path + ": the deferred open decodes to another map than the eager one");
    } else {
      eager = std::move(map);
    }
    return ms;
  };
  (void)timed_open(false, mapstore::Decode::Now);
  o.eager_cpu_ms = last_cpu_ms;
  std::vector<double> cold, warm, warm_cpu, decode_cpu;
  for (int r = 0; r < 3; ++r) cold.push_back(timed_open(true, mapstore::Decode::Deferred));
  for (int r = 0; r < 3; ++r) {
    warm.push_back(timed_open(false, mapstore::Decode::Deferred));
    warm_cpu.push_back(last_cpu_ms);
    decode_cpu.push_back(last_decode_cpu_ms);
  }
  o.warm_cpu_ms = percentile(warm_cpu, 0.5);
  o.decode_cpu_ms = percentile(decode_cpu, 0.5);
  o.cold_ms = percentile(cold, 0.5);
  o.warm_ms = percentile(warm, 0.5);
  return o;
}

// A map as teaching leaves it: a journal of key scenes appended in batches,
// sequences of 100 m joined end to start by locations, sealed. Every key
// scene's markers are new (none shares a descriptor) and its thumbnail is
// noise, the codec's worst case: an upper bound on a real map's open.
OpenFigures open_synthetic(const Options& opt, double density, const Mix& mix, const TempDir& dir) {
  const std::string path = dir.file("synthetic_1km.navmap");
  mapstore::MapFile f;
  if (auto s = mapstore::MapFile::create(path, f); !s.ok()) throw std::runtime_error(s.message);
  const double route_m = opt.km * 1000.0;
  const std::size_t n = static_cast<std::size_t>(std::lround(route_m * density));
  const double step = 1.0 / density;
  std::mt19937 rng(2);
  uint32_t seq = 1, in_seq = 0, last = 0, location = 1;
  for (std::size_t i = 1; i <= n; ++i) {
    const double x = step * static_cast<double>(i);
    if (in_seq > 0 && x > 100.0 * seq) {  // a new sequence every 100 m, converging on the last one's end
      ++seq;
      in_seq = 0;
    }
    const auto k = synthetic_key_scene(static_cast<uint32_t>(i), seq, x, rng, mix.ssd, mix.colour, mix.rectangles);
    const mapstore::Trail trail = in_seq == 0 ? mapstore::Trail{} : synthetic_trail(x - step, x);
    auto st = f.append(mapstore::RecordType::KeyScene, mapstore::encoded([&](std::span<uint8_t> out) {
                         return mapstore::encode_key_scene(out, k, true, trail);
                       }));
    if (in_seq == 0 && last != 0 && st.ok()) {
      const mapstore::Location l{location++, mapstore::LocationKind::Convergence, {last, k.id}};
      st = f.append(mapstore::RecordType::Location,
                    mapstore::encoded([&](std::span<uint8_t> out) { return mapstore::encode_location(out, l); }));
    }
    if (st.ok() && i % 64 == 0) st = f.sync();
    if (!st.ok()) throw std::runtime_error(st.message);
    last = k.id;
    ++in_seq;
  }
  if (auto s = f.seal(); !s.ok()) throw std::runtime_error(s.message);
  f = mapstore::MapFile{};
  OpenFigures o = measure_open(path, n);
  o.route_m = route_m;
  o.density = density;
  return o;
}

// One route of one world taught in process: the guide drives SimLoop, every
// frame goes through pipeline::Teacher into the journal (a real file), as
// navd teaches. Route length from the odometry the teacher was given.
struct Taught {
  std::string world, route;
  double route_m = 0.0;
  std::size_t key_scenes = 0;
  uint64_t bytes = 0, thumbnail_bytes = 0;  // file size; thumbnails as stored and their 9-byte headers
  // Of the key scene records (by their own encoder): the point markers'
  // descriptors (SSD templates, colour histograms, stored once per marker)
  // and every marker's image position, flags and depth.
  uint64_t descriptor_bytes = 0, marker_bytes = 0;
  double ssd = 0, colour = 0, rectangles = 0;  // markers per key scene, by kind
  double seconds = 0.0;  // simulated
  std::string error;
  mapstore::Map map;  // as taught (for the realistic 1 km map)
};

Taught teach(const sim::World& world, const sim::Route& route, const pipeline::CameraModel& cam, const TempDir& dir) {
  Taught t;
  t.world = world.name;
  t.route = route.name;
  const std::string path = dir.file(world.name + "-" + route.name + ".navmap");
  mapstore::Map map;
  std::string note;
  auto journal = pipeline::MapJournal::open(path, map, note);
  if (!journal) {
    t.error = journal.error().message;
    return t;
  }
  pipeline::JournalSink sink(**journal);
  // The closed loop's teaching (repeat_run.hpp), its edits into the journal.
  LoopConfig config;
  config.camera = cam;
  const navbench::Taught taught = teach_route(world, route, config, &sink);
  t.seconds = taught.seconds;
  t.route_m = taught.odometry_m;
  t.error = taught.error;
  if (sink.stalled()) t.error = "the journal refused an edit (every slot in flight): the file is a prefix";
  if (auto st = (*journal)->close(); !st.ok()) t.error = st.error().message;
  t.bytes = std::filesystem::file_size(path);
  const auto size_of = [](const mapstore::KeyScene& k) {
    return mapstore::encoded([&](std::span<uint8_t> out) { return mapstore::encode_key_scene(out, k, true, {}); }).size();
  };
  for (const auto& k : taught.map.key_scenes) {
    mapstore::KeyScene bare = k;
    for (auto& m : bare.markers) m.shared_descriptor = m.kind != mapstore::MarkerKind::Rectangle;
    const std::size_t full = size_of(k), shared = size_of(bare);
    bare.markers.clear();
    t.descriptor_bytes += full - shared;
    t.marker_bytes += shared - size_of(bare);
    // As the record stores it: size, codec and count fields, then the
    // codec's bytes (or the raw pixels).
    t.thumbnail_bytes += 9 + (k.thumbnail.coded.empty() ? k.thumbnail.pixels.size() : k.thumbnail.coded.size());
    for (const auto& m : k.markers) {
      if (m.kind == mapstore::MarkerKind::SsdPatch) ++t.ssd;
      else if (m.kind == mapstore::MarkerKind::ColourPatch) ++t.colour;
      else ++t.rectangles;
    }
  }
  t.key_scenes = taught.map.key_scenes.size();
  t.map = taught.map;
  if (t.key_scenes > 0) {
    t.ssd /= static_cast<double>(t.key_scenes);
    t.colour /= static_cast<double>(t.key_scenes);
    t.rectangles /= static_cast<double>(t.key_scenes);
  }
  return t;
}

std::vector<Taught> teach_worlds(const Options& opt, const TempDir& dir) {
  auto cam = pipeline::load_camera(opt.camera);
  if (!cam) throw std::runtime_error(cam.error().message);
  std::vector<std::string> files;
  for (const auto& e : std::filesystem::directory_iterator(opt.worlds))
    if (e.path().extension() == ".yaml") files.push_back(e.path().string());
  std::sort(files.begin(), files.end());
  std::vector<Taught> out;
  for (const auto& f : files) {
    auto world = sim::load_world(f);
    if (!world) throw std::runtime_error(world.error().message);
    for (const auto& r : world->routes) {
      std::fprintf(stderr, "navbench map: teaching %s, route %s ...\n", world->name.c_str(), r.name.c_str());
      out.push_back(teach(*world, r, *cam, dir));
      const Taught& t = out.back();
      std::fprintf(stderr, "navbench map: %s %s: %zu key scenes over %.2f m (odometry), %llu bytes%s%s\n",
                   t.world.c_str(), t.route.c_str(), t.key_scenes, t.route_m, static_cast<unsigned long long>(t.bytes),
                   t.error.empty() ? "" : "; ", t.error.c_str());
    }
  }
  return out;
}

// A realistic map of opt.km: the worlds' taught maps, key scene for key
// scene (their markers, shared descriptors, coded templates and thumbnails,
// odometry trails), repeated with new ids until the odometry they cover
// reaches the length; each route's copy one sequence, in the order taught,
// its locations kept. What opening costs per metre of a map teaching made.
OpenFigures open_taught(const Options& opt, const std::vector<Taught>& taught, const TempDir& dir) {
  const std::string path = dir.file("taught_1km.navmap");
  mapstore::MapFile f;
  if (auto s = mapstore::MapFile::create(path, f); !s.ok()) throw std::runtime_error(s.message);
  const double route_m = opt.km * 1000.0;
  double covered = 0.0;
  uint32_t key_offset = 0, marker_offset = 0, sequence = 0, location = 0;
  std::size_t n = 0;
  auto check = [](const mapstore::Status& st) {
    if (!st.ok()) throw std::runtime_error(st.message);
  };
  while (covered < route_m) {
    const double before = covered;
    for (const Taught& t : taught) {
      if (!t.error.empty() || t.map.key_scenes.empty() || covered >= route_m) continue;
      // Each key scene's trail from the sequence that holds it past its start.
      std::map<uint32_t, const mapstore::Trail*> trail_of;
      for (const auto& q : t.map.sequences)
        for (std::size_t i = 1; i < q.key_scenes.size(); ++i) trail_of.emplace(q.key_scenes[i], &q.trails[i - 1]);
      uint32_t max_key = 0, max_marker = 0;
      ++sequence;
      bool first = true;
      for (const auto& k : t.map.key_scenes) {  // in the order recorded: a shared descriptor follows its own
        mapstore::KeyScene c = k;
        c.id += key_offset;
        c.sequence = sequence;
        for (auto& m : c.markers) {
          max_marker = std::max(max_marker, m.id);
          m.id += marker_offset;
        }
        max_key = std::max(max_key, k.id);
        const auto it = trail_of.find(k.id);
        const std::span<const mapstore::OdometrySample> trail =
            first || it == trail_of.end() ? std::span<const mapstore::OdometrySample>{} : std::span(*it->second);
        check(f.append(mapstore::RecordType::KeyScene, mapstore::encoded([&](std::span<uint8_t> out) {
                         return mapstore::encode_key_scene(out, c, true, trail);
                       })));
        first = false;
        if (++n % 64 == 0) check(f.sync());
      }
      for (const auto& l : t.map.locations) {
        mapstore::Location c = l;
        c.id = ++location;
        for (auto& id : c.key_scenes) id += key_offset;
        check(f.append(mapstore::RecordType::Location,
                       mapstore::encoded([&](std::span<uint8_t> out) { return mapstore::encode_location(out, c); })));
      }
      key_offset += max_key;
      marker_offset += max_marker;
      covered += t.route_m;
    }
    if (!(covered > before)) throw std::runtime_error("no taught route to make the 1 km map of");
  }
  check(f.seal());
  f = mapstore::MapFile{};
  OpenFigures o = measure_open(path, n);
  o.route_m = covered;
  o.density = static_cast<double>(n) / covered;
  return o;
}

int run(const Options& opt, bool json) {
  const TempDir dir(opt.dir);
  Report rep("map: size per metre of taught route, journal durability, opening a 1 km map");

  const std::vector<Taught> taught = opt.no_worlds ? std::vector<Taught>{} : teach_worlds(opt, dir);
  // Per route, and the worst (the target is per metre of any route); a
  // ratio over no route is null.
  double worst_per_m = std::nan(""), worst_per_m_bare = std::nan(""), worst_per_key = std::nan(""),
         worst_density = std::nan("");
  double all_m = 0, all_bytes = 0, all_thumbs = 0, all_keys = 0, ssd = 0, colour = 0, rects = 0;
  nlohmann::ordered_json routes = nlohmann::ordered_json::array();
  auto worse = [](double& w, double v) {
    if (std::isfinite(v) && !(w >= v)) w = v;
  };
  for (const auto& t : taught) {
    const double ok_m = t.route_m > 0 ? t.route_m : std::nan("");
    const double per_key = t.key_scenes > 0 ? static_cast<double>(t.bytes) / t.key_scenes : std::nan("");
    const double per_m = t.bytes / ok_m, bare = (t.bytes - t.thumbnail_bytes) / ok_m, density = t.key_scenes / ok_m;
    nlohmann::ordered_json j = {{"world", t.world}, {"route", t.route}, {"route_m", t.route_m},
                                {"key_scenes", t.key_scenes}, {"bytes", t.bytes}};
    auto num = [](double v) { return std::isfinite(v) ? nlohmann::ordered_json(v) : nlohmann::ordered_json(nullptr); };
    j["bytes_per_key_scene"] = num(per_key);
    j["bytes_per_m"] = num(per_m);
    j["bytes_per_m_without_thumbnails"] = num(bare);
    j["key_scenes_per_m"] = num(density);
    j["descriptor_bytes_per_m"] = num(static_cast<double>(t.descriptor_bytes) / ok_m);
    j["marker_bytes_per_m"] = num(static_cast<double>(t.marker_bytes) / ok_m);
    j["thumbnail_bytes_per_m"] = num(static_cast<double>(t.thumbnail_bytes) / ok_m);
    j["markers_per_key_scene"] = {{"ssd", t.ssd}, {"colour", t.colour}, {"rectangle", t.rectangles}};
    j["error"] = t.error.empty() ? nlohmann::ordered_json(nullptr) : nlohmann::ordered_json(t.error);
    routes.push_back(std::move(j));
    if (!t.error.empty()) continue;
    worse(worst_per_m, per_m);
    worse(worst_per_m_bare, bare);
    worse(worst_per_key, per_key);
    worse(worst_density, density);
    all_m += t.route_m, all_bytes += static_cast<double>(t.bytes), all_thumbs += static_cast<double>(t.thumbnail_bytes);
    all_keys += static_cast<double>(t.key_scenes);
    ssd += t.ssd * t.key_scenes, colour += t.colour * t.key_scenes, rects += t.rectangles * t.key_scenes;
  }
  const double measured_density = all_m > 0 ? all_keys / all_m : std::nan("");
  const double density = opt.density > 0 ? opt.density : std::isfinite(measured_density) ? measured_density : 2.0;
  const std::string density_source = opt.density > 0 ? "--density"
                                     : std::isfinite(measured_density) ? "measured on the worlds' routes"
                                                                       : "assumed (1 per 0.5 m)";
  // The synthetic key scene: the worlds' mean marker mix when measured.
  Mix mix;
  if (all_keys > 0) {
    mix.ssd = static_cast<int>(std::lround(ssd / all_keys));
    mix.colour = static_cast<int>(std::lround(colour / all_keys));
    mix.rectangles = static_cast<int>(std::lround(rects / all_keys));
  }
  const JournalFigures j = journal_latency(opt, mix, dir);
  // The 1 km figures from a map teaching made when the worlds were taught;
  // the synthetic map (every marker new, noise thumbnails) is the worst case.
  const OpenFigures synthetic = open_synthetic(opt, density, mix, dir);
  const bool realistic = all_keys > 0;
  const OpenFigures o = realistic ? open_taught(opt, taught, dir) : synthetic;

  rep.add("bytes_per_key_scene", worst_per_key, "B (worst route)");
  rep.add("bytes_per_m", worst_per_m, "B/m (worst route; target <= 8192)");
  rep.add("bytes_per_m_without_thumbnails", worst_per_m_bare, "B/m (worst route)");
  rep.add("key_scenes_per_m", worst_density, "1/m (worst route)");
  rep.add("overall_bytes_per_m", all_m > 0 ? all_bytes / all_m : std::nan(""), "B/m (all routes)");
  rep.add("overall_bytes_per_m_without_thumbnails", all_m > 0 ? (all_bytes - all_thumbs) / all_m : std::nan(""),
          "B/m (all routes)");
  rep.add("overall_key_scenes_per_m", measured_density, "1/m (all routes)");
  rep.add("route_m", all_m > 0 ? all_m : std::nan(""), "m (odometry, all routes)");
  for (const auto& t : taught) {
    char line[320];
    std::snprintf(line, sizeof line,
                  "%s %s: %zu key scenes over %.1f m, %.0f B/m (%.0f without thumbnails; descriptors %.0f, marker "
                  "positions %.0f), %.2f per m%s%s",
                  t.world.c_str(), t.route.c_str(), t.key_scenes, t.route_m, t.bytes / t.route_m,
                  (t.bytes - t.thumbnail_bytes) / t.route_m, t.descriptor_bytes / t.route_m, t.marker_bytes / t.route_m,
                  t.key_scenes / t.route_m, t.error.empty() ? "" : ": ", t.error.c_str());
    rep.note(line);
  }
  rep.add_json("routes", routes);
  rep.add("durable_p50_ms", percentile(j.ms, 0.5), "ms (push to durable)");
  rep.add("durable_p99_ms", percentile(j.ms, 0.99), "ms");
  rep.add("durable_max_ms", percentile(j.ms, 1.0), "ms");
  rep.add("durable_key_scenes", static_cast<double>(j.ms.size()));
  rep.add("durable_batches", static_cast<double>(j.batches), "fdatasyncs");
  rep.add("durable_retries", static_cast<double>(j.rejected), "pushes refused (slots full)");
  rep.add("synthetic_bytes_per_key_scene", j.bytes_per_key_scene, "B (" + mix.text() + ")");
  rep.add("open_1km_ms", o.cold_ms, "ms (MapFile::open as navd opens it, decoding deferred; file evicted from the page cache)");
  rep.add("open_1km_warm_ms", o.warm_ms, "ms (page cache warm)");
  rep.add("open_1km_warm_cpu_ms", o.warm_cpu_ms, "ms (its thread CPU time)");
  rep.add("open_1km_decode_cpu_ms", o.decode_cpu_ms,
          "ms (then decode_deferred of its templates and thumbnails: navd's navigator worker, after the open)");
  rep.add("open_1km_eager_cpu_ms", o.eager_cpu_ms, "ms (MapFile::open decoding everything at once, once)");
  // The deferral moves the decoding, it does not remove it: navd takes no
  // teach start, repeat or where until both are done.
  rep.add("open_1km_ready_cpu_ms", o.warm_cpu_ms + o.decode_cpu_ms,
          "ms (open + decode: CPU before navd can teach, repeat or locate on it)");
  rep.add("open_1km_key_scenes", static_cast<double>(o.key_scenes));
  rep.add("open_1km_bytes", static_cast<double>(o.bytes), "B");
  rep.add("open_1km_route_m", o.route_m, "m (odometry of the routes repeated)");
  rep.add("open_1km_density", o.density, "key scenes per m");
  rep.add("open_1km_source", realistic ? "the worlds' taught key scenes, repeated" : "synthetic (--no-worlds)");
  rep.add("synthetic_1km_ms", synthetic.cold_ms, "ms (the worst case: every marker new, noise thumbnails; cold)");
  rep.add("synthetic_1km_ready_cpu_ms", synthetic.warm_cpu_ms + synthetic.decode_cpu_ms, "ms (its open + decode CPU)");
  rep.add("synthetic_1km_key_scenes", static_cast<double>(synthetic.key_scenes));
  rep.add("synthetic_1km_bytes", static_cast<double>(synthetic.bytes), "B");
  rep.add("synthetic_1km_density_source", density_source);
  char line[200];
  std::snprintf(line, sizeof line,
                "journal: %d key scenes pushed every %.1f ms into %s, durable per MapJournal::durable() (watched "
                "every 0.1 ms)",
                opt.journal_scenes, opt.journal_pace_ms, opt.dir.empty() ? "the temp dir" : opt.dir.c_str());
  rep.note(line);
  if (opt.no_worlds) rep.note("--no-worlds: bytes_per_* not measured (null)");
  rep.print(json);
  return 0;
}

}  // namespace

Runner add_map(CLI::App& sub) {
  auto opt = std::make_shared<Options>();
  sub.add_option("--worlds", opt->worlds, "a directory of world files whose routes are taught (default: the shipped)")
      ->check(CLI::ExistingDirectory);
  sub.add_option("--camera", opt->camera, "calibration YAML (default: the shipped turret camera)");
  sub.add_flag("--no-worlds", opt->no_worlds, "skip the teaching runs: journal latency and the synthetic map only");
  sub.add_option("--journal-scenes", opt->journal_scenes, "key scenes pushed through the journal (default 300)")
      ->check(tools::whole_in(1, 100000));
  sub.add_option("--journal-pace-ms", opt->journal_pace_ms, "pause between pushes (default 20)")
      ->check(tools::real_in(0, 10000));
  sub.add_option("--km", opt->km, "length of the maps opened (default 1)")->check(tools::real_in(0.01, 100));
  sub.add_option("--density", opt->density,
                 "key scenes per metre of the synthetic map (default: measured on the worlds; 2 without)")
      ->check(tools::real_in(0.01, 100));
  sub.add_option("--dir", opt->dir, "directory for the temporary map files (default: the system's)")
      ->check(CLI::ExistingDirectory);
  return [opt](bool json) { return run(*opt, json); };
}

}  // namespace navbench
