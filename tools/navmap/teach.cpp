// navmap teach: see teach.hpp. One frame after another in name order, the
// odometry fields of poses.jsonl (never its truth fields), MARK where the
// recording says the guide pressed it, STOP after the last frame.
#include "teach.hpp"

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <thread>

#include <unistd.h>

#include "pipeline/camera_model.hpp"
#include "pipeline/map_journal.hpp"
#include "pipeline/teacher.hpp"

#include "confirm_file.hpp"

namespace navmap {
namespace {

namespace fs = std::filesystem;

// The fields of one poses.jsonl line that teaching may read.
struct Odometry {
  std::optional<uint64_t> frame;
  double t = 0.0;
  mapstore::Pose pose;
  std::string mark;
};

bool fail(const std::string& message) {
  std::cerr << "navmap: " << message << "\n";
  return false;
}

double number(const nlohmann::json& j, const char* key, const std::string& where) {
  const auto it = j.find(key);
  if (it == j.end() || !it->is_number()) throw std::runtime_error(where + ": no number '" + key + "'");
  const double v = it->get<double>();
  if (!std::isfinite(v)) throw std::runtime_error(where + ": '" + key + "' is not finite");
  return v;
}

// poses.jsonl by image file name.
bool read_poses(const fs::path& dir, std::map<std::string, Odometry>& out) {
  const fs::path path = dir / "poses.jsonl";
  std::ifstream in(path);
  if (!in) return fail(path.string() + ": cannot be read; teaching needs the recording's odometry");
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    const std::string where = path.string() + ": line " + std::to_string(n);
    try {
      const nlohmann::json j = nlohmann::json::parse(line);
      if (!j.is_object() || !j.contains("file") || !j["file"].is_string()) return fail(where + ": no string 'file'");
      Odometry o;
      o.t = number(j, "t", where);
      o.pose = {number(j, "odom_x", where), number(j, "odom_y", where), number(j, "steer", where),
                number(j, "turret", where)};
      if (const auto f = j.find("frame"); f != j.end() && f->is_number_unsigned()) o.frame = f->get<uint64_t>();
      if (const auto m = j.find("mark"); m != j.end()) {
        if (!m->is_string() || m->get<std::string>().empty()) return fail(where + ": 'mark' must be a place name");
        o.mark = m->get<std::string>();
      }
      if (!out.emplace(j["file"].get<std::string>(), std::move(o)).second)
        return fail(where + ": file '" + j["file"].get<std::string>() + "' listed twice");
    } catch (const std::exception& e) {
      return fail(where + ": " + e.what());
    }
  }
  return true;
}

bool list_images(const fs::path& dir, std::vector<fs::path>& out) {
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    if (!e.is_regular_file()) continue;
    std::string ext = e.path().extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
    if (ext == ".pgm" || ext == ".png" || ext == ".jpg" || ext == ".jpeg") out.push_back(e.path());
  }
  if (ec) return fail(dir.string() + ": " + ec.message());
  std::sort(out.begin(), out.end(), [](const fs::path& a, const fs::path& b) { return a.filename() < b.filename(); });
  if (out.empty()) return fail(dir.string() + ": no images (PGM, PNG, JPEG)");
  return true;
}

// Who answers the builder's proposals (the paper's oracle).
struct Oracle {
  enum class Kind { Never, Score, File, Ask } kind = Kind::Never;
  Decisions decisions;  // Kind::File
};

// --confirm: never, always, score S, or a file of decisions, which is read
// and checked against the recording's images here, before the map is opened.
bool parse_confirm(const std::vector<std::string>& v, const std::vector<std::string>& images, Oracle& oracle,
                   std::optional<double>& score) {
  if (v.empty()) {
    oracle.kind = isatty(STDIN_FILENO) ? Oracle::Kind::Ask : Oracle::Kind::Never;
    return true;
  }
  if (v.size() == 1 && v[0] == "never") return true;
  if (v.size() == 1 && v[0] == "always") {
    oracle.kind = Oracle::Kind::Score;
    score = 0.0;
    return true;
  }
  if (v.size() == 2 && v[0] == "score") {
    try {
      std::size_t used = 0;
      const double s = std::stod(v[1], &used);
      if (used == v[1].size() && s >= 0.0 && s <= 1.0) {
        oracle.kind = Oracle::Kind::Score;
        score = s;
        return true;
      }
    } catch (const std::exception&) {
    }
  }
  if (v.size() != 1 || v[0] == "score")
    return fail("--confirm takes never, always, score S with S in 0..1, or a file of decisions");
  std::ifstream in(v[0]);
  if (!in) return fail(v[0] + ": cannot be read (--confirm FILE: the operator's decisions)");
  const auto is_frame = [&](const std::string& name) { return std::binary_search(images.begin(), images.end(), name); };
  if (const std::string e = read_decisions(in, v[0], is_frame, oracle.decisions); !e.empty()) return fail(e);
  oracle.kind = Oracle::Kind::File;
  return true;
}

// The operator at the terminal: yes or no, asked again until it is one.
// End of input answers no to this and every later question.
bool ask(const std::string& question) {
  for (;;) {
    std::cerr << question << "\naccept? [y/n] " << std::flush;
    std::string answer;
    if (!std::getline(std::cin, answer)) {
      std::cerr << "(end of input: rejected)\n";
      return false;
    }
    if (answer == "y" || answer == "yes") return true;
    if (answer == "n" || answer == "no") return false;
  }
}

// Key scenes recorded together, durable once the journal reaches the ticket
// of the last edit that came with them.
struct Pending {
  uint64_t ticket = 0;
  std::vector<uint32_t> ids;
};

class DurableReport {
 public:
  void add(uint64_t ticket, std::span<const uint32_t> ids) {
    if (!ids.empty()) pending_.push_back({ticket, {ids.begin(), ids.end()}});
  }
  void flush(uint64_t durable) {
    bool wrote = false;
    while (!pending_.empty() && pending_.front().ticket <= durable) {
      for (uint32_t id : pending_.front().ids) std::printf("durable %u\n", id);
      pending_.pop_front();
      wrote = true;
    }
    if (wrote) std::fflush(stdout);
  }
  std::size_t waiting() const { return pending_.size(); }

 private:
  std::deque<Pending> pending_;
};

void progress(std::size_t done, std::size_t total, std::size_t key_scenes) {
  constexpr int kWidth = 40;
  const int filled = static_cast<int>(kWidth * done / std::max<std::size_t>(total, 1));
  std::fprintf(stderr, "\rnavmap teach: [%-*s] %zu/%zu frames, %zu key scenes", kWidth,
               std::string(static_cast<std::size_t>(filled), '#').c_str(), done, total, key_scenes);
}

}  // namespace

CLI::App* add_teach_command(CLI::App& app, TeachOptions& o) {
  auto* cmd = app.add_subcommand("teach",
                                 "Teach a map from a recorded sequence through navd's Teacher and journal; prints "
                                 "'durable ID' on stdout as each key scene is saved");
  cmd->add_option("--sequence", o.sequence, "Recording directory: images in name order and poses.jsonl")
      ->required();
  cmd->add_option("--camera", o.camera, "Calibration YAML (CONTRACTS.md, \"Camera calibration\")")->required();
  cmd->add_option("--out", o.out, "Map file: created, or continued when it exists")->required();
  cmd->add_option("--confirm", o.confirm,
                  "Who answers a proposed convergence: FILE (the operator's decisions, one a line: 'accept|reject "
                  "FRAME KEY_SCENE', as each proposal is printed; any other proposal is rejected), never (nothing "
                  "merges), always (every proposal merges), or score S (proposals scoring S or more merge). "
                  "Default: asked on the terminal when standard input is one, else never")
      ->expected(1, 2);
  cmd->add_flag("--quiet", o.quiet, "No progress bar");
  return cmd;
}

int teach(const TeachOptions& o) {
  pipeline::TeacherConfig config;
  auto camera = pipeline::load_camera(o.camera);
  if (!camera) return fail(camera.error().message), 1;
  const fs::path dir(o.sequence);
  std::map<std::string, Odometry> poses;
  std::vector<fs::path> images;
  if (!fs::is_directory(dir)) return fail(o.sequence + ": not a directory"), 1;
  if (!read_poses(dir, poses) || !list_images(dir, images)) return 1;
  // Each image's name and odometry, found once before teaching: the frame
  // loop only views them (TeachFrame::file), it copies no name per frame.
  std::vector<std::pair<std::string, const Odometry*>> frames;
  frames.reserve(images.size());
  for (const fs::path& image : images) {
    std::string name = image.filename().string();
    const auto pose = poses.find(name);
    if (pose == poses.end()) return fail(o.sequence + ": " + name + " has no line in poses.jsonl"), 1;
    frames.emplace_back(std::move(name), &pose->second);
  }
  std::vector<std::string> names;  // in name order, as the images
  for (const auto& f : frames) names.push_back(f.first);
  std::sort(names.begin(), names.end());
  Oracle oracle;
  if (!parse_confirm(o.confirm, names, oracle, config.teach.auto_confirm_score)) return 1;

  mapstore::Map map;
  std::string note;
  pipeline::MapJournalConfig journal_config;
  journal_config.log = [](const std::string& line) { std::cerr << "navmap: " << line << "\n"; };
  auto opened = pipeline::MapJournal::open(o.out, map, note, journal_config);
  if (!opened) return fail(opened.error().message), 1;
  pipeline::MapJournal& journal = **opened;
  if (!note.empty()) std::cerr << "navmap: " << note << "\n";
  // A map of an older format is upgraded before teaching appends to it (its error is logged above).
  if (!journal.prepare()) return 1;
  if (!map.key_scenes.empty())
    std::cerr << "navmap: continuing " << o.out << " (" << map.key_scenes.size() << " key scenes)\n";
  pipeline::JournalSink sink(journal);
  pipeline::Teacher teacher(map, &sink, *camera, config);
  DurableReport report;
  const auto durable = [&](const pipeline::TeachStep& s) {
    // Once the journal refused an edit nothing after it reaches the file.
    if (!sink.stalled()) report.add(sink.last_ticket(), s.recorded);
    report.flush(journal.durable());
  };
  // A proposal stays open until the next scene change (navd's operator may
  // answer any time until then); here it is answered, or listed, at once.
  uint32_t answered = 0;
  // Key scenes of earlier sessions: their odometry began elsewhere, so the
  // distance between the two poses means nothing.
  uint32_t first_taught = 1;
  for (const auto& k : map.key_scenes) first_taught = std::max(first_taught, k.id + 1);
  const auto after = [&](const pipeline::TeachStep& s) {
    durable(s);
    if (!s.proposal || s.proposal->viewed == answered) return;
    const pipeline::Proposal p = *s.proposal;
    answered = p.viewed;
    const mapstore::KeyScene& viewed = *teacher.map().key_scene(p.viewed);
    const mapstore::KeyScene& candidate = *teacher.map().key_scene(p.candidate);
    char apart[64] = "taught in an earlier session";
    if (p.candidate >= first_taught)
      std::snprintf(apart, sizeof apart, "%.1f m apart by odometry",
                    std::hypot(viewed.pose.x_m - candidate.pose.x_m, viewed.pose.y_m - candidate.pose.y_m));
    char about[256];
    std::snprintf(about, sizeof about, "key scene %u looks like key scene %u (%s), score %.2f, %s", p.viewed,
                  p.candidate, candidate.frame.file.empty() ? "no image" : candidate.frame.file.c_str(),
                  static_cast<double>(p.score), apart);
    const auto line = [&](bool accept) { return decision_line(accept, viewed.frame.file, p.candidate, about); };
    if (!o.quiet) std::fputc('\n', stderr);
    bool accept = false;
    switch (oracle.kind) {
      case Oracle::Kind::Never:
      case Oracle::Kind::Score:
        std::cerr << "navmap teach: proposal, not merged: " << line(false) << "\n";
        return;
      case Oracle::Kind::File:
        if (const Decision* d = oracle.decisions.take(viewed.frame.file, p.candidate)) {
          accept = d->accept;
          std::cerr << "navmap teach: " << oracle.decisions.path << ": line " << d->line << ": " << line(accept) << "\n";
        } else {
          std::cerr << "navmap teach: proposal not in " << oracle.decisions.path << ", rejected: " << line(false)
                    << "\n";
        }
        break;
      case Oracle::Kind::Ask:
        accept = ask("navmap teach: " + std::string(about) + "; its image: " + (dir / viewed.frame.file).string());
        std::cerr << "navmap teach: " << line(accept) << "\n";
        break;
    }
    durable(accept ? teacher.confirm() : teacher.reject());
  };

  cv::Mat grey;
  double teach_ms = 0.0, route_m = 0.0;
  std::optional<mapstore::Pose> last;
  int status = 0;
  for (std::size_t i = 0; i < images.size() && status == 0; ++i) {
    const cv::Mat image = cv::imread(images[i].native(), cv::IMREAD_UNCHANGED);
    if (image.empty() || image.depth() != CV_8U || (image.channels() != 1 && image.channels() != 3)) {
      fail(images[i].string() + ": not an 8-bit grey or colour image");
      status = 1;
      break;
    }
    if (image.cols != camera->width || image.rows != camera->height) {
      fail(images[i].string() + ": " + std::to_string(image.cols) + " x " + std::to_string(image.rows) +
           ", but the calibration is for " + std::to_string(camera->width) + " x " + std::to_string(camera->height));
      status = 1;
      break;
    }
    const cv::Mat bgr = image.channels() == 3 ? image : cv::Mat();
    if (image.channels() == 3)
      cv::cvtColor(image, grey, cv::COLOR_BGR2GRAY);
    else
      grey = image;
    const Odometry& odo = *frames[i].second;
    pipeline::TeachFrame frame;
    frame.seq = odo.frame.value_or(i + 1);
    frame.stamp_s = odo.t;
    frame.file = frames[i].first;
    frame.pose = odo.pose;
    if (last) route_m += std::hypot(odo.pose.x_m - last->x_m, odo.pose.y_m - last->y_m);
    last = odo.pose;
    const auto t0 = std::chrono::steady_clock::now();
    after(teacher.step(grey, bgr, frame));
    teach_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    if (!odo.mark.empty()) after(teacher.mark(odo.mark));
    // Offline the frames come faster than a camera's: let the writer keep up
    // rather than fill every slot (the loop in navd never waits).
    while (journal.stats().queued - journal.durable() > journal_config.slots / 2 && !journal.failed()) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
      report.flush(journal.durable());
    }
    if (sink.stalled()) {
      fail(o.out + ": the journal refused a record (" + std::to_string(journal.stats().rejected_size) +
           " too large, " + std::to_string(journal.stats().rejected_full) + " with every slot in flight)");
      status = 1;
    } else if (journal.failed()) {
      fail(o.out + ": " + journal.error());
      status = 1;
    }
    if (!o.quiet && (i % 10 == 0 || i + 1 == images.size())) progress(i + 1, images.size(), map.key_scenes.size());
  }
  if (!o.quiet) std::fputc('\n', stderr);
  if (status == 0) after(teacher.stop());
  const rt::Status closed = journal.close();
  if (!closed.ok()) {
    fail(o.out + ": " + closed.error().message);
    return 1;
  }
  report.flush(journal.durable());
  if (status != 0) return status;
  std::size_t markers = 0;
  for (const auto& k : map.key_scenes) markers += k.markers.size();
  const std::size_t n = map.key_scenes.size();
  std::fprintf(stderr,
               "navmap teach: %zu frames, %.1f m by odometry, %.2f ms per frame teaching; %s: %zu key scenes "
               "(%.2f per m, %.1f markers each), %zu sequences, %zu locations, %zu places\n",
               images.size(), route_m, teach_ms / static_cast<double>(images.size()), o.out.c_str(), n,
               route_m > 0 ? static_cast<double>(n) / route_m : 0.0,
               n > 0 ? static_cast<double>(markers) / static_cast<double>(n) : 0.0, map.sequences.size(),
               map.locations.size(), map.places.size());
  // A decision no proposal met: the operator meant something this run did
  // not ask (an earlier decision changed what followed, or a typing error).
  for (const Decision& d : oracle.decisions.lines)
    if (!d.used) {
      fail(oracle.decisions.path + ": line " + std::to_string(d.line) + ": no proposal of key scene " +
           std::to_string(d.candidate) + " for " + d.frame + " came up; " + o.out + " was taught without it");
      status = 1;
    }
  return status;
}

}  // namespace navmap
