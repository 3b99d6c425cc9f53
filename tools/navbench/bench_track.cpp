// navbench track: our SSD patch tracker beside ViSP's
// vpTemplateTrackerSSDInverseCompositional (similarity warp, its own
// pyramid) and OpenCV's calcOpticalFlowPyrLK, on the same patches and the
// same frames: a rendered drive down the corridor scored against the
// simulator's ground truth, and any real sequence given with --sequence
// scored by forward-backward error. Time per patch per frame includes each
// method's own image pyramid.
#include <opencv2/imgcodecs.hpp>
#include <opencv2/video/tracking.hpp>

#include <algorithm>
#include <filesystem>
#include <memory>
#include <numbers>

#include "benches.hpp"
#include "pipeline/ssd_tracker.hpp"
#include "renderer.hpp"
#include "rt/clock.hpp"
#include "rt/thread_policy.hpp"
#include "visp_peer.hpp"

namespace navbench {
namespace {

constexpr int kPatch = 21;

struct Run {
  double seconds = 0;   // tracking time, all patches, all frames
  long steps = 0;       // patch-frames attempted
  long lost = 0;        // patch-frames reported failed (or diverged)
  std::vector<double> errors;  // where scored
  // Over an empty set these are NaN, which the report writes as null: no
  // patch tracked is not a perfect score.
  double ms_per_patch() const { return steps ? 1e3 * seconds / static_cast<double>(steps) : NAN; }
  double lost_fraction() const { return steps ? static_cast<double>(lost) / static_cast<double>(steps) : NAN; }
  double err() const {
    double s = 0;
    for (double e : errors) s += e;
    return errors.empty() ? NAN : s / static_cast<double>(errors.size());
  }
  double median_err() const {
    std::vector<double> v = errors;
    std::sort(v.begin(), v.end());
    return v.empty() ? NAN : v[v.size() / 2];
  }
};

// A tracker method over a sequence of frames: init on frame 0, then one
// position per patch per later frame (NaN when lost).
using Track = std::vector<std::vector<cv::Point2f>>;  // [frame][patch]

Track run_ours(const std::vector<cv::Mat>& frames, const std::vector<cv::Point2f>& pts, Run& run) {
  pipeline::ImagePyramid pyr;
  pyr.build(frames[0], 3);
  std::vector<pipeline::SsdPatchTracker> trackers(pts.size(), pipeline::SsdPatchTracker({kPatch}));
  std::vector<bool> alive(pts.size());
  for (std::size_t i = 0; i < pts.size(); ++i) alive[i] = trackers[i].init(pyr, pts[i]);
  Track out(frames.size(), std::vector<cv::Point2f>(pts.size(), cv::Point2f(NAN, NAN)));
  out[0] = pts;
  for (std::size_t f = 1; f < frames.size(); ++f) {
    const int64_t t0 = rt::now_ns();
    pyr.build(frames[f], 3);
    for (std::size_t i = 0; i < pts.size(); ++i) {
      if (!alive[i]) continue;
      const auto r = trackers[i].track(pyr);
      ++run.steps;
      if (!r.ok) {
        alive[i] = false;
        ++run.lost;
        continue;
      }
      out[f][i] = r.centre;
    }
    run.seconds += static_cast<double>(rt::now_ns() - t0) / rt::kNsPerSec;
  }
  return out;
}

Track run_visp(const std::vector<cv::Mat>& frames, const std::vector<cv::Point2f>& pts, Run& run) {
  VispFrame frame;
  frame.set(frames[0]);
  std::vector<std::unique_ptr<VispSsdTracker>> t;
  std::vector<bool> alive(pts.size(), true);
  for (const auto& p : pts) {
    t.push_back(std::make_unique<VispSsdTracker>(kPatch));
    t.back()->init(frame, p);
  }
  Track out(frames.size(), std::vector<cv::Point2f>(pts.size(), cv::Point2f(NAN, NAN)));
  out[0] = pts;
  for (std::size_t f = 1; f < frames.size(); ++f) {
    const int64_t t0 = rt::now_ns();
    frame.set(frames[f]);
    for (std::size_t i = 0; i < pts.size(); ++i) {
      if (!alive[i]) continue;
      ++run.steps;
      cv::Point2f c;
      if (!t[i]->track(frame, c)) {
        alive[i] = false;
        ++run.lost;
        continue;
      }
      out[f][i] = c;
    }
    run.seconds += static_cast<double>(rt::now_ns() - t0) / rt::kNsPerSec;
  }
  return out;
}

Track run_lk(const std::vector<cv::Mat>& frames, const std::vector<cv::Point2f>& pts, Run& run) {
  Track out(frames.size(), std::vector<cv::Point2f>(pts.size(), cv::Point2f(NAN, NAN)));
  out[0] = pts;
  std::vector<cv::Point2f> cur = pts, next;
  std::vector<uchar> status;
  std::vector<float> err;
  std::vector<bool> alive(pts.size(), true);
  for (std::size_t f = 1; f < frames.size() && !pts.empty(); ++f) {  // LK asserts on no points
    const int64_t t0 = rt::now_ns();
    cv::calcOpticalFlowPyrLK(frames[f - 1], frames[f], cur, next, status, err, cv::Size(kPatch, kPatch), 2);
    run.seconds += static_cast<double>(rt::now_ns() - t0) / rt::kNsPerSec;
    for (std::size_t i = 0; i < pts.size(); ++i) {
      if (!alive[i]) continue;
      ++run.steps;
      if (!status[i]) {
        alive[i] = false;
        ++run.lost;
        continue;
      }
      out[f][i] = next[i];
    }
    cur = next;
  }
  return out;
}

void score_truth(const Track& tr, const std::vector<std::vector<cv::Point2f>>& truth, Run& run) {
  for (std::size_t f = 1; f < tr.size(); ++f)
    for (std::size_t i = 0; i < tr[f].size(); ++i) {
      if (std::isnan(tr[f][i].x) || std::isnan(truth[f][i].x)) continue;
      run.errors.push_back(cv::norm(tr[f][i] - truth[f][i]));
    }
}

// Forward then backward: the distance between where a patch started and
// where tracking it there and back again brings it.
void score_forward_backward(const Track& fwd, const Track& bwd, Run& run) {
  for (std::size_t i = 0; i < fwd[0].size(); ++i) {
    if (std::isnan(bwd.back()[i].x) || std::isnan(fwd.back()[i].x)) continue;
    run.errors.push_back(cv::norm(bwd.back()[i] - fwd[0][i]));
  }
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

struct Options {
  std::string sequence;
  int frames = 60, patches = 20;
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
  const sim::CameraModel cam;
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
  std::vector<std::vector<cv::Point2f>> truth(frames.size(), std::vector<cv::Point2f>(pts.size(), cv::Point2f(NAN, NAN)));
  for (std::size_t i = 0; i < pts.size(); ++i) {
    const auto w = renderer.backproject(poses[0], pts[i]);
    if (!w) continue;
    for (std::size_t f = 0; f < frames.size(); ++f)
      if (const auto px = renderer.project(poses[f], *w)) truth[f][i] = cv::Point2f(*px);
  }
  Run ours, visp, lk;
  score_truth(run_ours(frames, pts, ours), truth, ours);
  score_truth(run_visp(frames, pts, visp), truth, visp);
  score_truth(run_lk(frames, pts, lk), truth, lk);

  Report rep("track: " + std::to_string(pts.size()) + " patches of " + std::to_string(kPatch) + "x" +
             std::to_string(kPatch) + " px over " + std::to_string(frames.size()) +
             " rendered corridor frames (ground truth); mean error where tracked");
  auto add = [&](const std::string& who, const Run& r) {
    rep.add(who + "_ms_per_patch", r.ms_per_patch(), "ms");
    rep.add(who + "_err_px", r.err(), "px");
    rep.add(who + "_median_err_px", r.median_err(), "px");
    rep.add(who + "_lost", r.lost_fraction());
  };
  add("ours", ours);
  add("visp", visp);
  add("lk", lk);
  rep.add("speedup_vs_visp", visp.ms_per_patch() / std::max(1e-9, ours.ms_per_patch()), "x");

  const std::string& seq = opt.sequence;
  if (!seq.empty()) {
    const auto real = read_sequence(seq, n_frames);
    if (real.size() < 3) {
      std::fprintf(stderr, "navbench track: %s: fewer than 3 images\n", seq.c_str());
      return 1;
    }
    std::vector<cv::Mat> back(real.rbegin(), real.rend());
    const auto rp = pipeline::select_patches(real[0], n_patches, kPatch, 20.0);
    Run o, v, l;
    const Track of = run_ours(real, rp, o);
    const Track vf = run_visp(real, rp, v);
    const Track lf = run_lk(real, rp, l);
    auto ends = [](const Track& t, const std::vector<cv::Point2f>& fallback) {
      std::vector<cv::Point2f> e = t.back();
      for (std::size_t i = 0; i < e.size(); ++i)
        if (std::isnan(e[i].x)) e[i] = fallback[i];  // lost: the backward run starts but is not scored
      return e;
    };
    Run ob, vb, lb;
    score_forward_backward(of, run_ours(back, ends(of, rp), ob), o);
    score_forward_backward(vf, run_visp(back, ends(vf, rp), vb), v);
    score_forward_backward(lf, run_lk(back, ends(lf, rp), lb), l);
    rep.add("sequence", seq);
    rep.add("sequence_frames", static_cast<double>(real.size()));
    rep.add("ours_fb_err_px", o.err(), "px (forward-backward)");
    rep.add("visp_fb_err_px", v.err(), "px");
    rep.add("lk_fb_err_px", l.err(), "px");
    rep.add("ours_seq_ms_per_patch", o.ms_per_patch(), "ms");
    rep.add("visp_seq_ms_per_patch", v.ms_per_patch(), "ms");
    rep.add("lk_seq_ms_per_patch", l.ms_per_patch(), "ms");
    rep.add("ours_seq_tracked", 1.0 - o.lost_fraction(), "of the patch-frames");
    rep.add("visp_seq_tracked", 1.0 - v.lost_fraction(), "of the patch-frames");
    rep.add("lk_seq_tracked", 1.0 - l.lost_fraction(), "of the patch-frames");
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
  return [opt](bool json) { return run(*opt, json); };
}

}  // namespace navbench
