// navbench track: our SSD patch tracker beside ViSP's
// vpTemplateTrackerSSDInverseCompositional (similarity warp, its own
// pyramid) and OpenCV's calcOpticalFlowPyrLK, on the same patches and the
// same frames: a rendered drive down the corridor and a rendered 3 m
// approach toward a wall, both scored against the simulator's ground truth,
// and any real sequence given with --sequence scored by forward-backward
// error.
//
// Fairness: every tracker has a failure signal and is scored on its own
// tracked patch-frames and on the subset all of them hold; a patch a
// tracker rejects at init is lost on every frame; ViSP, which cannot report
// a wrong lock, is put through our own test (NCC of the warped template);
// LK gets a forward-backward check. Each method's pyramid is built once per
// frame where its API allows (ViSP builds its own on every call: it is timed
// both through its API and fed a crop around its patch). Time per patch is
// the frame's tracking time over the patches actually tracked in it, both
// on the wall clock and in the process's CPU time (which counts OpenCV's
// worker threads for LK, and not the time others' processes take the core:
// on a shared loaded machine the wall figure is mostly preemption).
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include <algorithm>
#include <filesystem>
#include <functional>
#include <memory>
#include <numbers>

#include <ctime>

#include "benches.hpp"
#include "pipeline/ssd_tracker.hpp"
#include "renderer.hpp"
#include "rt/clock.hpp"
#include "rt/thread_policy.hpp"
#include "visp_peer.hpp"

namespace navbench {
namespace {

constexpr int kPatch = 21;
constexpr double kBadPx = 3.0;     // an error over this is a wrong lock
constexpr double kMinNcc = 0.8;    // ours: SsdTrackerConfig::min_ncc
constexpr double kLkFbPx = 1.0;    // LK: forward-backward distance over this is a failure
constexpr int kVispLevels = 4;     // its best here: with 3, diverged locks pass the NCC test (1.8 px mean)
constexpr int kVispCrop = 96;      // covers the patch at ViSP's coarsest level plus the motion

// [frame][patch]: where a method puts each patch, NaN when it has lost it.
using Track = std::vector<std::vector<cv::Point2f>>;

struct Timing {
  double seconds = 0;  // tracking time, pyramids included
  double cpu_seconds = 0;  // the same in process CPU time
  long tracked = 0;    // patch-frames attempted (patch alive at the frame's start)
  long iterations = 0; // Gauss-Newton iterations, where the method says
  double ms_per_patch() const { return tracked ? 1e3 * seconds / static_cast<double>(tracked) : NAN; }
  double cpu_ms_per_patch() const { return tracked ? 1e3 * cpu_seconds / static_cast<double>(tracked) : NAN; }
};

double cpu_now() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

Track blank(std::size_t frames, const std::vector<cv::Point2f>& pts) {
  Track out(frames, std::vector<cv::Point2f>(pts.size(), cv::Point2f(NAN, NAN)));
  out[0] = pts;
  return out;
}

bool lost(cv::Point2f p) { return std::isnan(p.x); }

Track run_ours(const std::vector<cv::Mat>& frames, const std::vector<cv::Point2f>& pts, Timing& tm) {
  pipeline::ImagePyramid pyr;
  pyr.build(frames[0], 3);
  std::vector<pipeline::SsdPatchTracker> trackers(pts.size(), pipeline::SsdPatchTracker({kPatch}));
  std::vector<char> alive(pts.size());
  Track out = blank(frames.size(), pts);
  for (std::size_t i = 0; i < pts.size(); ++i) {
    alive[i] = trackers[i].init(pyr, pts[i]);
    if (!alive[i]) out[0][i] = cv::Point2f(NAN, NAN);  // rejected at init: lost throughout
  }
  for (std::size_t f = 1; f < frames.size(); ++f) {
    if (std::none_of(alive.begin(), alive.end(), [](char a) { return a; })) break;
    const int64_t t0 = rt::now_ns();
    const double c0 = cpu_now();
    pyr.build(frames[f], 3);
    for (std::size_t i = 0; i < pts.size(); ++i) {
      if (!alive[i]) continue;
      ++tm.tracked;
      const auto r = trackers[i].track(pyr);
      tm.iterations += r.iterations;
      if (r.ok) out[f][i] = r.centre;
      else alive[i] = false;
    }
    tm.seconds += static_cast<double>(rt::now_ns() - t0) / rt::kNsPerSec;
    tm.cpu_seconds += cpu_now() - c0;
  }
  return out;
}

// Our own failure test put to a peer: the correlation of the acquisition
// template with the current image under the peer's similarity warp.
double warped_ncc(const cv::Mat& ref, cv::Point2f origin, const cv::Mat& cur, const VispPose& p) {
  const double h = kPatch / 2.0;
  if (p.centre.x - h < 0 || p.centre.y - h < 0 || p.centre.x + h > cur.cols - 1 || p.centre.y + h > cur.rows - 1)
    return 0.0;
  cv::Mat tmpl, warped, score;
  cv::getRectSubPix(ref, cv::Size(kPatch, kPatch), origin, tmpl, CV_32F);
  const double sc = p.scale * std::cos(p.angle), ss = p.scale * std::sin(p.angle);
  // Output pixel (x, y) samples centre + sR (x - h, y - h).
  const cv::Matx23d M(sc, -ss, p.centre.x - sc * h + ss * h, ss, sc, p.centre.y - ss * h - sc * h);
  cv::warpAffine(cur, warped, M, cv::Size(kPatch, kPatch), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP);
  warped.convertTo(warped, CV_32F);
  cv::matchTemplate(warped, tmpl, score, cv::TM_CCOEFF_NORMED);
  return score.at<float>(0, 0);
}

Track run_visp(const std::vector<cv::Mat>& frames, const std::vector<cv::Point2f>& pts, bool crop, Timing& tm) {
  VispFrame frame;
  frame.set(frames[0]);
  std::vector<std::unique_ptr<VispSsdTracker>> t;
  std::vector<char> alive(pts.size(), 1);
  for (const auto& p : pts) {
    t.push_back(std::make_unique<VispSsdTracker>(kPatch, kVispLevels));
    t.back()->init(frame, p);
  }
  Track out = blank(frames.size(), pts);
  for (std::size_t f = 1; f < frames.size(); ++f) {
    if (std::none_of(alive.begin(), alive.end(), [](char a) { return a; })) break;
    const int64_t t0 = rt::now_ns();
    const double c0 = cpu_now();
    if (!crop) frame.set(frames[f]);
    for (std::size_t i = 0; i < pts.size(); ++i) {
      if (!alive[i]) continue;
      ++tm.tracked;
      VispPose pose;
      const bool ok = crop ? t[i]->track_crop(frames[f], kVispCrop, pose) : t[i]->track(frame, pose);
      if (ok && warped_ncc(frames[0], pts[i], frames[f], pose) >= kMinNcc) out[f][i] = pose.centre;
      else alive[i] = false;
    }
    tm.seconds += static_cast<double>(rt::now_ns() - t0) / rt::kNsPerSec;
    tm.cpu_seconds += cpu_now() - c0;
  }
  return out;
}

// Frame to frame, as LK is used; one pyramid per frame, shared by the
// forward and the backward flow.
Track run_lk(const std::vector<cv::Mat>& frames, const std::vector<cv::Point2f>& pts, int max_level, Timing& tm) {
  const cv::Size win(kPatch, kPatch);
  Track out = blank(frames.size(), pts);
  std::vector<cv::Mat> prev_pyr, cur_pyr;
  cv::buildOpticalFlowPyramid(frames[0], prev_pyr, win, max_level);
  std::vector<std::size_t> live(pts.size());
  for (std::size_t i = 0; i < pts.size(); ++i) live[i] = i;
  std::vector<cv::Point2f> from, to, back;
  std::vector<uchar> st_fwd, st_back;
  std::vector<float> err;
  for (std::size_t f = 1; f < frames.size() && !live.empty(); ++f) {  // LK asserts on no points
    const int64_t t0 = rt::now_ns();
    const double c0 = cpu_now();
    from.clear();
    for (std::size_t i : live) from.push_back(out[f - 1][i]);
    cv::buildOpticalFlowPyramid(frames[f], cur_pyr, win, max_level);
    cv::calcOpticalFlowPyrLK(prev_pyr, cur_pyr, from, to, st_fwd, err, win, max_level);
    cv::calcOpticalFlowPyrLK(cur_pyr, prev_pyr, to, back, st_back, err, win, max_level);
    tm.seconds += static_cast<double>(rt::now_ns() - t0) / rt::kNsPerSec;
    tm.cpu_seconds += cpu_now() - c0;
    tm.tracked += static_cast<long>(live.size());
    std::vector<std::size_t> still;
    for (std::size_t k = 0; k < live.size(); ++k) {
      if (!st_fwd[k] || !st_back[k] || cv::norm(back[k] - from[k]) > kLkFbPx) continue;
      out[f][live[k]] = to[k];
      still.push_back(live[k]);
    }
    live.swap(still);
    std::swap(prev_pyr, cur_pyr);
  }
  return out;
}

struct Method {
  std::string key;
  std::function<Track(const std::vector<cv::Mat>&, const std::vector<cv::Point2f>&, Timing&)> run;
};

std::vector<Method> methods() {
  using Frames = const std::vector<cv::Mat>&;
  using Pts = const std::vector<cv::Point2f>&;
  return {
      {"ours", [](Frames f, Pts p, Timing& t) { return run_ours(f, p, t); }},
      {"visp", [](Frames f, Pts p, Timing& t) { return run_visp(f, p, false, t); }},
      {"visp_crop", [](Frames f, Pts p, Timing& t) { return run_visp(f, p, true, t); }},
      {"lk", [](Frames f, Pts p, Timing& t) { return run_lk(f, p, 3, t); }},
      {"lk_max2", [](Frames f, Pts p, Timing& t) { return run_lk(f, p, 2, t); }},
  };
}

// Error figures over a set of patch-frames; NaN (null) over an empty set.
void add_errors(Report& rep, const std::string& prefix, std::vector<double> e, const std::string& unit) {
  std::sort(e.begin(), e.end());
  const auto n = static_cast<double>(e.size());
  double sum = 0, over = 0;
  for (double v : e) sum += v, over += v > kBadPx;
  const auto at = [&](double q) { return e.empty() ? NAN : e[static_cast<std::size_t>(q * (n - 1) + 0.5)]; };
  rep.add(prefix + "_n", n, unit);
  rep.add(prefix + "_err_px", e.empty() ? NAN : sum / n, "px");
  rep.add(prefix + "_median_err_px", at(0.5), "px");
  rep.add(prefix + "_p90_err_px", at(0.9), "px");
  rep.add(prefix + "_over3px", e.empty() ? NAN : over / n, "of those");
}

// Of every patch-frame after the first (init rejections included), or of
// those where `in_view` has the patch, the fraction the method still holds.
double tracked_fraction(const Track& t, const Track* in_view = nullptr) {
  long held = 0, all = 0;
  for (std::size_t f = 1; f < t.size(); ++f)
    for (std::size_t i = 0; i < t[f].size(); ++i) {
      if (in_view && lost((*in_view)[f][i])) continue;
      ++all;
      held += !lost(t[f][i]);
    }
  return all ? static_cast<double>(held) / static_cast<double>(all) : NAN;
}

// Per tracker, the errors on its own scored patch-frames and on those every
// tracker holds. err(m, f, i) is NaN where unscored.
using ErrorOf = std::function<double(std::size_t, std::size_t, std::size_t)>;
void add_scored(Report& rep, const std::vector<Method>& ms, const std::string& suffix, const ErrorOf& err,
                std::size_t frames, std::size_t patches, const std::string& unit) {
  std::vector<std::vector<double>> own(ms.size()), common(ms.size());
  std::vector<double> e(ms.size());
  for (std::size_t f = 0; f < frames; ++f)
    for (std::size_t i = 0; i < patches; ++i) {
      bool all = true;
      for (std::size_t m = 0; m < ms.size(); ++m) {
        e[m] = err(m, f, i);
        all = all && !std::isnan(e[m]);
        if (!std::isnan(e[m])) own[m].push_back(e[m]);
      }
      if (all)
        for (std::size_t m = 0; m < ms.size(); ++m) common[m].push_back(e[m]);
    }
  for (std::size_t m = 0; m < ms.size(); ++m) {
    add_errors(rep, ms[m].key + suffix, own[m], unit);
    add_errors(rep, ms[m].key + suffix + "_common", common[m], unit);
  }
}

// On a machine shared with other work one run's time is mostly noise: every
// method runs `repeat` times, interleaved, and keeps the median time (the
// tracks are deterministic; the first run's are scored).
std::vector<Track> run_all(const std::vector<Method>& ms, const std::vector<cv::Mat>& frames,
                           const std::vector<cv::Point2f>& pts, int repeat, std::vector<Timing>& times) {
  std::vector<Track> tracks(ms.size());
  std::vector<std::vector<double>> seconds(ms.size()), cpu(ms.size());
  times.assign(ms.size(), {});
  for (int r = 0; r < repeat; ++r)
    for (std::size_t m = 0; m < ms.size(); ++m) {
      Timing t;
      Track tr = ms[m].run(frames, pts, t);
      seconds[m].push_back(t.seconds);
      cpu[m].push_back(t.cpu_seconds);
      if (r == 0) tracks[m] = std::move(tr), times[m] = t;
    }
  const auto median = [](std::vector<double>& v) {
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
    return v[v.size() / 2];
  };
  for (std::size_t m = 0; m < ms.size(); ++m) {
    times[m].seconds = median(seconds[m]);
    times[m].cpu_seconds = median(cpu[m]);
  }
  return tracks;
}

std::vector<cv::Mat> read_sequence(const std::string& dir, int max_frames) {
  std::vector<std::string> files;
  for (const auto& e : std::filesystem::directory_iterator(dir)) {
    std::string ext = e.path().extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), ::tolower);
    if (ext == ".pgm" || ext == ".png" || ext == ".jpg" || ext == ".jpeg") files.push_back(e.path().string());
  }
  std::sort(files.begin(), files.end());
  std::vector<cv::Mat> frames;
  for (const auto& f : files) {
    if (static_cast<int>(frames.size()) >= max_frames) break;
    cv::Mat m = cv::imread(f, cv::IMREAD_GRAYSCALE);
    if (!m.empty()) frames.push_back(m);
  }
  return frames;
}

// The approach: straight at a photograph on the wall "end", from 4.5 m to
// 1.5 m, 2.5 cm a frame, so its image grows 3x (the survival test: a
// patch should stay tracked while it is in view up to 3x its scale). A
// patch-frame is in view while the patch's window, grown by the approach,
// lies inside the image; the patches are those of the photograph.
constexpr double kApproachFromM = 4.5, kApproachToM = 1.5, kApproachStepM = 0.025;

int add_approach(Report& rep, const std::vector<Method>& ms, int n_patches, int repeat) {
  auto world = sim::load_world(NAVD_SOURCE_DIR "/tools/nomad-sim/worlds/bench/approach.yaml");
  if (!world) {
    std::fprintf(stderr, "navbench track: %s\n", world.error().message.c_str());
    return 1;
  }
  const auto end = std::find_if(world->walls.begin(), world->walls.end(), [](const sim::Wall& w) { return w.name == "end"; });
  if (end == world->walls.end() || world->overlays.empty()) {
    std::fprintf(stderr, "navbench track: %s: no wall \"end\" with a photograph\n", world->file.c_str());
    return 1;
  }
  const pipeline::CameraModel cam;
  sim::Renderer renderer(*world, cam, 2);
  const int n = static_cast<int>(std::lround((kApproachFromM - kApproachToM) / kApproachStepM)) + 1;
  std::vector<cv::Mat> frames;
  std::vector<sim::CameraPose> poses;
  std::vector<double> scale;  // of a patch on the wall against the first frame
  for (int f = 0; f < n; ++f) {
    const double d = kApproachFromM - kApproachStepM * f;
    poses.push_back(sim::camera_pose(cam, end->a.x - d - cam.mount_forward_m, 0.0, 0.0));
    scale.push_back(kApproachFromM / d);
    cv::Mat g(cam.height, cam.width, CV_8UC1);
    renderer.render(poses.back(), g);
    frames.push_back(g);
  }
  std::vector<cv::Point> outline;
  for (const auto& c : world->corners(world->overlays.front()))
    if (const auto px = renderer.project(poses[0], c)) outline.emplace_back(cvRound(px->x), cvRound(px->y));
  const auto pts = pipeline::select_patches(frames[0], n_patches, kPatch, 15.0, cv::boundingRect(outline));
  Track in_view = blank(frames.size(), pts);
  for (std::size_t i = 0; i < pts.size(); ++i) {
    const auto w = renderer.backproject(poses[0], pts[i]);
    for (std::size_t f = 0; w && f < frames.size(); ++f) {
      const auto px = renderer.project(poses[f], *w);
      const double half = scale[f] * kPatch / 2.0;
      if (px && px->x - half >= 0 && px->y - half >= 0 && px->x + half <= cam.width - 1 && px->y + half <= cam.height - 1)
        in_view[f][i] = cv::Point2f(*px);
      else
        in_view[f][i] = cv::Point2f(NAN, NAN);
    }
  }
  std::vector<Timing> times;
  const std::vector<Track> tracks = run_all(ms, frames, pts, repeat, times);
  rep.add("approach_patches", static_cast<double>(pts.size()), "on the photograph");
  rep.add("approach_frames", static_cast<double>(frames.size()), "4.5 m to 1.5 m from the wall, image scale 1 to 3");
  for (std::size_t m = 0; m < ms.size(); ++m) {
    rep.add(ms[m].key + "_approach_tracked_in_view", tracked_fraction(tracks[m], &in_view),
            "of the patch-frames in view (target >= 0.9 for ours)");
    rep.add(ms[m].key + "_approach_cpu_ms_per_patch", times[m].cpu_ms_per_patch(), "ms of process CPU");
  }
  add_scored(rep, ms, "_approach",
             [&](std::size_t m, std::size_t f, std::size_t i) {
               const cv::Point2f p = tracks[m][f][i], q = in_view[f][i];
               return f == 0 || lost(p) || lost(q) ? NAN : cv::norm(p - q);
             },
             frames.size(), pts.size(), "patch-frames in view");
  return 0;
}

struct Options {
  std::string sequence;
  int frames = 60, patches = 20, repeat = 1;
};

int run(const Options& opt, bool json) {
  rt::apply_thread_policy({"bench-track", 0, 0});
  const int n_frames = opt.frames;
  const int n_patches = opt.patches;
  // Rendered: forward down the corridor at 0.5 m/s, 30 fps, the turret
  // sweeping +-15 degrees; truth from the simulator's projection.
  auto world = sim::load_world(NAVD_SOURCE_DIR "/tools/nomad-sim/worlds/corridor.yaml");
  if (!world) {
    std::fprintf(stderr, "navbench track: %s\n", world.error().message.c_str());
    return 1;
  }
  const pipeline::CameraModel cam;
  sim::Renderer renderer(*world, cam, 2);
  std::vector<cv::Mat> frames;
  std::vector<sim::CameraPose> poses;
  for (int f = 0; f < n_frames; ++f) {
    const double t = f / 30.0;
    const double yaw = 0.25 + 0.26 * std::sin(2 * std::numbers::pi * t / 2.0);
    poses.push_back(sim::camera_pose(cam, 1.0 + 0.5 * t, 0.2, yaw));
    cv::Mat g(cam.height, cam.width, CV_8UC1);
    renderer.render(poses.back(), g);
    frames.push_back(g);
  }
  const auto pts = pipeline::select_patches(frames[0], n_patches, kPatch, 30.0);
  Track truth = blank(frames.size(), pts);
  for (std::size_t i = 0; i < pts.size(); ++i) {
    const auto w = renderer.backproject(poses[0], pts[i]);
    if (!w) continue;
    for (std::size_t f = 0; f < frames.size(); ++f)
      if (const auto px = renderer.project(poses[f], *w)) truth[f][i] = cv::Point2f(*px);
  }
  const auto ms = methods();
  std::vector<Timing> times;
  const std::vector<Track> tracks = run_all(ms, frames, pts, opt.repeat, times);

  Report rep("track: " + std::to_string(pts.size()) + " patches of " + std::to_string(kPatch) + "x" +
             std::to_string(kPatch) + " px over " + std::to_string(frames.size()) +
             " rendered corridor frames (ground truth); errors where tracked, and on the patch-frames all hold");
  rep.note("lk: OpenCV maxLevel 3, lk_max2: maxLevel 2, both failed when forward-backward > " +
           std::to_string(static_cast<int>(kLkFbPx)) + " px; visp: its API on the whole frame, visp_crop: fed a " +
           std::to_string(kVispCrop) + " px crop; ViSP failed when NCC < 0.8 as ours");
  for (std::size_t m = 0; m < ms.size(); ++m) {
    rep.add(ms[m].key + "_ms_per_patch", times[m].ms_per_patch(), "ms");
    rep.add(ms[m].key + "_cpu_ms_per_patch", times[m].cpu_ms_per_patch(), "ms of process CPU");
    rep.add(ms[m].key + "_tracked", tracked_fraction(tracks[m]), "of the patch-frames");
    rep.add(ms[m].key + "_lost", 1.0 - tracked_fraction(tracks[m]), "of the patch-frames");
    rep.add(ms[m].key + "_tracked_in_view", tracked_fraction(tracks[m], &truth), "of the patch-frames in view");
  }
  add_scored(rep, ms, "",
             [&](std::size_t m, std::size_t f, std::size_t i) {
               const cv::Point2f p = tracks[m][f][i], q = truth[f][i];
               return f == 0 || lost(p) || lost(q) ? NAN : cv::norm(p - q);
             },
             frames.size(), pts.size(), "patch-frames");
  rep.add("ours_iterations_per_patch",
          times[0].tracked ? static_cast<double>(times[0].iterations) / static_cast<double>(times[0].tracked) : NAN,
          "Gauss-Newton iterations, all levels");
  rep.add("time_runs", static_cast<double>(opt.repeat), "runs per method, median time");
  rep.add("speedup_vs_visp", times[1].ms_per_patch() / std::max(1e-9, times[0].ms_per_patch()), "x");
  rep.add("speedup_vs_visp_crop", times[2].ms_per_patch() / std::max(1e-9, times[0].ms_per_patch()), "x");
  rep.add("ours_time_vs_lk", times[0].ms_per_patch() / std::max(1e-9, times[3].ms_per_patch()), "x (target <= 2)");
  rep.add("ours_time_vs_lk_max2", times[0].ms_per_patch() / std::max(1e-9, times[4].ms_per_patch()), "x");
  rep.add("ours_cpu_vs_lk", times[0].cpu_ms_per_patch() / std::max(1e-9, times[3].cpu_ms_per_patch()),
          "x in CPU time (target <= 2)");
  rep.add("ours_cpu_vs_lk_max2", times[0].cpu_ms_per_patch() / std::max(1e-9, times[4].cpu_ms_per_patch()),
          "x in CPU time");

  if (const int rc = add_approach(rep, ms, n_patches, opt.repeat)) return rc;

  const std::string& seq = opt.sequence;
  if (!seq.empty()) {
    const auto real = read_sequence(seq, n_frames);
    if (real.size() < 3) {
      std::fprintf(stderr, "navbench track: %s: fewer than 3 images\n", seq.c_str());
      return 1;
    }
    const std::vector<cv::Mat> back(real.rbegin(), real.rend());
    const auto rp = pipeline::select_patches(real[0], n_patches, kPatch, 20.0);
    // Forward, then backward from where each method ended (a patch lost
    // forward is run back from its start but not scored).
    std::vector<Track> fwd, bwd;
    std::vector<Timing> ft(ms.size()), bt(ms.size());
    for (std::size_t m = 0; m < ms.size(); ++m) {
      fwd.push_back(ms[m].run(real, rp, ft[m]));
      std::vector<cv::Point2f> ends = fwd.back().back();
      for (std::size_t i = 0; i < ends.size(); ++i)
        if (lost(ends[i])) ends[i] = rp[i];
      bwd.push_back(ms[m].run(back, ends, bt[m]));
    }
    rep.add("sequence", seq);
    rep.add("sequence_frames", static_cast<double>(real.size()));
    for (std::size_t m = 0; m < ms.size(); ++m) {
      rep.add(ms[m].key + "_seq_ms_per_patch", ft[m].ms_per_patch(), "ms (forward)");
      rep.add(ms[m].key + "_seq_tracked", tracked_fraction(fwd[m]), "of the patch-frames (forward)");
    }
    // Forward-backward: one error per patch held both ways.
    add_scored(rep, ms, "_fb",
               [&](std::size_t m, std::size_t, std::size_t i) {
                 const cv::Point2f e = fwd[m].back()[i], b = bwd[m].back()[i];
                 return lost(e) || lost(b) ? NAN : cv::norm(b - rp[i]);
               },
               1, rp.size(), "patches (held both ways)");
  }
  rep.print(json);
  return 0;
}

}  // namespace

Runner add_track(CLI::App& sub) {
  auto opt = std::make_shared<Options>();
  sub.add_option("--sequence", opt->sequence, "also a recorded sequence (a directory of images), scored forward-backward")
      ->check(CLI::ExistingDirectory);
  sub.add_option("--frames", opt->frames, "frames, rendered and of the sequence (default 60)")->check(tools::whole_in(3, 100000));
  sub.add_option("--patches", opt->patches, "patches (default 20)")->check(tools::whole_in(1, 1000));
  sub.add_option("--repeat", opt->repeat, "runs per method on the rendered set, interleaved; times are medians (default 1)")
      ->check(tools::whole_in(1, 100));
  return [opt](bool json) { return run(*opt, json); };
}

}  // namespace navbench
