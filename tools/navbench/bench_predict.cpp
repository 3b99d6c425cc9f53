// navbench predict: the planar-motion predictor (pipeline/predictor.hpp) on
// the paper's protocol in the simulator, beside the paper's own figures and
// its four-point method on the same input; or, with --points FILE, predictions
// from given observations (CONTRACTS.md, "navbench, wave 2").
//
// The protocol: views at the start and the end of a 3 ft (0.91 m) leftward
// translation, then six along a 10 ft (3.05 m) forward translation, the
// turret facing ahead throughout. Frames are rendered every step_m along the
// path and SSD features (our tracker) are tracked through them; the features
// tracked to the end and visible in every view are scored against the
// simulator's projection of their world points. Each feature is predicted in
// each of the six forward views: by the paper's method from three others of
// a set of four (random sets, the same for both methods), by ours from the
// same three, and by ours from every co-visible feature, with odometry.
#include <opencv2/core.hpp>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <numeric>
#include <random>
#include <string>
#include <vector>

#include "benches.hpp"
#include "pipeline/camera_model.hpp"
#include "pipeline/predictor.hpp"
#include "pipeline/ssd_tracker.hpp"
#include "renderer.hpp"
#include "rt/clock.hpp"
#include "rt/thread_policy.hpp"

namespace navbench {
namespace {

constexpr double kPaperX = 14.1, kPaperY = 2.1, kPaperDist = 14.3;  // PAPER.md, "The paper's numbers"
constexpr double kLeftM = 0.9144, kForwardM = 3.048;                // 3 ft, 10 ft
constexpr int kPatch = 21;

struct Options {
  std::string points;
  std::string world = NAVD_SOURCE_DIR "/tools/nomad-sim/worlds/bench/predict_lab.yaml";
  std::string camera;
  int features = 24, sets = 60;
  double step_m = 0.02, pixel_sigma = 0.5, min_height_px = 10.0;
  unsigned seed = 1;
};

// Errors of one method: x, y and distance per prediction, with its sigmas.
struct Scores {
  std::vector<double> ex, ey, d;
  int covered_x = 0, covered_y = 0, within_3 = 0, with_sigma = 0;
  std::map<std::string, int> failures;
  void add(cv::Point2d predicted, cv::Point2d truth, double sx = NAN, double sy = NAN, double s = NAN) {
    const double x = std::abs(predicted.x - truth.x), y = std::abs(predicted.y - truth.y);
    ex.push_back(x);
    ey.push_back(y);
    d.push_back(std::hypot(x, y));
    if (std::isfinite(sx) && std::isfinite(sy)) {
      ++with_sigma;
      covered_x += x <= sx ? 1 : 0;
      covered_y += y <= sy ? 1 : 0;
      within_3 += std::hypot(x, y) <= 3 * s ? 1 : 0;
    }
  }
  void fail(pipeline::PredictFailure f) { ++failures[pipeline::failure_name(f)]; }
  static double mean(const std::vector<double>& v) {
    return v.empty() ? NAN : std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
  }
  static double median(std::vector<double> v) {
    if (v.empty()) return NAN;
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    return v[v.size() / 2];
  }
  static double fraction(int n, int of) { return of > 0 ? static_cast<double>(n) / of : NAN; }
  int failed() const {
    int n = 0;
    for (const auto& [k, c] : failures) n += c;
    return n;
  }
  nlohmann::ordered_json failures_json() const {
    nlohmann::ordered_json j = nlohmann::ordered_json::object();
    for (const auto& [k, c] : failures) j[k] = c;
    return j;
  }
};

// The pixel of a level prediction and its covariance in pixels, through the
// camera's distortion (numerical Jacobian of pixel_from_level).
struct PixelPrediction {
  bool ok = false;
  cv::Point2d px;
  double sx = NAN, sy = NAN, s = NAN;
};
PixelPrediction to_pixels(const pipeline::CameraModel& cam, const pipeline::Prediction& p) {
  PixelPrediction out;
  const auto c = cam.pixel_from_level(p.level);
  if (!c) return out;
  out.ok = true;
  out.px = *c;
  if (!std::isfinite(p.cov(0, 0))) return out;
  const double e = 1e-6;
  const auto xp = cam.pixel_from_level(p.level + cv::Point2d(e, 0)), xm = cam.pixel_from_level(p.level - cv::Point2d(e, 0));
  const auto yp = cam.pixel_from_level(p.level + cv::Point2d(0, e)), ym = cam.pixel_from_level(p.level - cv::Point2d(0, e));
  if (!xp || !xm || !yp || !ym) return out;
  const cv::Matx22d J((xp->x - xm->x) / (2 * e), (yp->x - ym->x) / (2 * e), (xp->y - xm->y) / (2 * e),
                      (yp->y - ym->y) / (2 * e));
  const cv::Matx22d C = J * p.cov * J.t();
  out.sx = std::sqrt(std::max(C(0, 0), 0.0));
  out.sy = std::sqrt(std::max(C(1, 1), 0.0));
  out.s = std::sqrt(std::max(0.0, 0.5 * (C(0, 0) + C(1, 1)) + std::hypot(0.5 * (C(0, 0) - C(1, 1)), C(0, 1))));
  return out;
}

void add_scores(Report& rep, const std::string& prefix, const Scores& s, bool sigma) {
  rep.add(prefix + "mean_err_px", Scores::mean(s.d), "px");
  rep.add(prefix + "mean_err_x_px", Scores::mean(s.ex), "px");
  rep.add(prefix + "mean_err_y_px", Scores::mean(s.ey), "px");
  rep.add(prefix + "median_err_px", Scores::median(s.d), "px");
  rep.add(prefix + "max_err_px", s.d.empty() ? NAN : *std::max_element(s.d.begin(), s.d.end()), "px");
  rep.add(prefix + "predictions", static_cast<double>(s.d.size()));
  rep.add(prefix + "failed", static_cast<double>(s.failed()));
  if (sigma) {
    rep.add(prefix + "sigma_coverage_x", Scores::fraction(s.covered_x, s.with_sigma), "within 1 sigma (0.68 expected)");
    rep.add(prefix + "sigma_coverage_y", Scores::fraction(s.covered_y, s.with_sigma), "within 1 sigma (0.68 expected)");
    rep.add(prefix + "within_3sigma", Scores::fraction(s.within_3, s.with_sigma), "distance within 3 worst-axis sigma");
  }
  rep.add_json(prefix + "failures", s.failures_json());
}

int run_protocol(const Options& opt, bool json) {
  rt::apply_thread_policy({"bench-predict", 0, 0});
  auto world = sim::load_world(opt.world);
  if (!world) {
    std::fprintf(stderr, "navbench predict: %s\n", world.error().message.c_str());
    return 1;
  }
  pipeline::CameraModel cam;
  if (!opt.camera.empty()) {
    auto c = pipeline::load_camera(opt.camera);
    if (!c) {
      std::fprintf(stderr, "navbench predict: %s\n", c.error().message.c_str());
      return 1;
    }
    cam = *c;
  }
  sim::Renderer renderer(*world, cam, 2);

  // The path: left (the robot's +y at heading 0), then forward; the views are
  // frames on it. Synchro drive: the turret keeps facing ahead.
  const double x0 = world->start_x, y0 = world->start_y, h0 = world->start_heading_rad;
  const double ch = std::cos(h0), sh = std::sin(h0);
  auto robot_at = [&](double left, double forward) {
    return cv::Point2d(x0 + forward * ch - left * sh, y0 + forward * sh + left * ch);
  };
  std::vector<cv::Point2d> path;
  std::vector<int> view_frame;
  const int n_left = std::max(1, static_cast<int>(std::lround(kLeftM / opt.step_m)));
  const int n_fwd = std::max(6, static_cast<int>(std::lround(kForwardM / opt.step_m / 6)) * 6);
  for (int i = 0; i <= n_left; ++i) path.push_back(robot_at(kLeftM * i / n_left, 0.0));
  view_frame.push_back(0);
  view_frame.push_back(n_left);
  for (int i = 1; i <= n_fwd; ++i) {
    path.push_back(robot_at(kLeftM, kForwardM * i / n_fwd));
    if (i % (n_fwd / 6) == 0) view_frame.push_back(static_cast<int>(path.size()) - 1);
  }
  const int n_views = static_cast<int>(view_frame.size());  // 8

  // Track SSD features through every frame.
  cv::Mat frame(cam.height, cam.width, CV_8UC1);
  renderer.render(sim::camera_pose(cam, path[0].x, path[0].y, h0), frame);
  const auto starts = pipeline::select_patches(frame, opt.features, kPatch, 30.0);
  pipeline::ImagePyramid pyr;
  pyr.build(frame, 3);
  std::vector<pipeline::SsdPatchTracker> trackers(starts.size(), pipeline::SsdPatchTracker({kPatch}));
  std::vector<char> alive(starts.size());
  std::vector<std::vector<cv::Point2d>> seen(starts.size(), std::vector<cv::Point2d>(n_views));
  for (std::size_t i = 0; i < starts.size(); ++i) {
    alive[i] = trackers[i].init(pyr, starts[i]);
    seen[i][0] = starts[i];
  }
  int next_view = 1;
  for (std::size_t f = 1; f < path.size(); ++f) {
    renderer.render(sim::camera_pose(cam, path[f].x, path[f].y, h0), frame);
    pyr.build(frame, 3);
    for (std::size_t i = 0; i < starts.size(); ++i) {
      if (!alive[i]) continue;
      const auto r = trackers[i].track(pyr);
      if (!r.ok) alive[i] = false;
      else if (next_view < n_views && static_cast<int>(f) == view_frame[next_view]) seen[i][next_view] = r.centre;
    }
    if (next_view < n_views && static_cast<int>(f) == view_frame[next_view]) ++next_view;
  }
  // Truth: the world point under each feature's first pixel, projected.
  struct Feature {
    std::vector<cv::Point2d> px, truth;
    std::vector<cv::Point2d> level;
  };
  std::vector<Feature> feats;
  std::vector<double> track_err;
  std::vector<sim::CameraPose> view_pose;
  for (int v = 0; v < n_views; ++v) view_pose.push_back(sim::camera_pose(cam, path[view_frame[v]].x, path[view_frame[v]].y, h0));
  int dropped = 0;
  for (std::size_t i = 0; i < starts.size(); ++i) {
    const auto w = alive[i] ? renderer.backproject(view_pose[0], starts[i]) : std::nullopt;
    Feature ft;
    bool ok = w.has_value();
    for (int v = 0; ok && v < n_views; ++v) {
      const auto t = renderer.project(view_pose[v], *w);
      if (!t) ok = false;
      else ft.truth.push_back(*t);
    }
    if (!ok) {
      ++dropped;
      continue;
    }
    ft.px = seen[i];
    for (int v = 0; v < n_views; ++v) {
      ft.level.push_back(cam.level(ft.px[v]));
      if (v > 0) track_err.push_back(std::hypot(ft.px[v].x - ft.truth[v].x, ft.px[v].y - ft.truth[v].y));
    }
    feats.push_back(ft);
  }
  const int n = static_cast<int>(std::min<std::size_t>(feats.size(), pipeline::kPredictMaxPoints));
  feats.resize(static_cast<std::size_t>(n));
  if (n < 4) {
    std::fprintf(stderr, "navbench predict: only %d features tracked through every view (need 4)\n", n);
    return 1;
  }

  // Odometry: the camera's true floor pose, with the noise the prior states.
  pipeline::OdometryNoise noise;
  std::mt19937 rng(opt.seed);
  std::normal_distribution<double> unit(0.0, 1.0);
  std::vector<pipeline::MotionPrior> prior(static_cast<std::size_t>(n_views));
  const pipeline::FloorPose key{view_pose[0].position[0], view_pose[0].position[1], h0};
  for (int v = 1; v < n_views; ++v) {
    const pipeline::FloorPose at{view_pose[v].position[0], view_pose[v].position[1], h0};
    pipeline::MotionPrior p = pipeline::odometry_prior(key, at, noise);
    p.mean.right_m += p.sigma_right_m * unit(rng);
    p.mean.forward_m += p.sigma_forward_m * unit(rng);
    p.mean.yaw_rad += p.sigma_yaw_rad * unit(rng);
    prior[static_cast<std::size_t>(v)] = p;
  }

  pipeline::PredictorConfig config;
  config.focal_px = cam.focal_px();
  config.pixel_sigma_px = opt.pixel_sigma;
  pipeline::PlanarPredictor ours(config);
  pipeline::ViewSet vs;
  auto fill = [&](int k, const std::vector<int>& members) {
    vs.reset(3, static_cast<int>(members.size()));
    const int idx[3] = {0, 1, k};
    for (int j = 0; j < 3; ++j) {
      for (std::size_t m = 0; m < members.size(); ++m)
        vs.observe(j, static_cast<int>(m), feats[static_cast<std::size_t>(members[m])].level[static_cast<std::size_t>(idx[j])]);
      if (j > 0) vs.prior[static_cast<std::size_t>(j)] = prior[static_cast<std::size_t>(idx[j])];
    }
  };

  // Ours, every co-visible feature, each predicted in each forward view.
  Scores all;
  double solve_s = 0;
  int solves = 0;
  std::vector<int> everyone(static_cast<std::size_t>(n));
  std::iota(everyone.begin(), everyone.end(), 0);
  nlohmann::ordered_json per_view = nlohmann::ordered_json::array();
  for (int k = 2; k < n_views; ++k) {
    fill(k, everyone);
    Scores here;
    for (int q = 0; q < n; ++q) {
      const int64_t t0 = rt::now_ns();
      const auto f = ours.solve(vs, 2, q);
      const auto p = f == pipeline::PredictFailure::None ? ours.predict(2, q) : pipeline::Prediction{f};
      solve_s += static_cast<double>(rt::now_ns() - t0) / rt::kNsPerSec;
      ++solves;
      const auto px = p.ok() ? to_pixels(cam, p) : PixelPrediction{};
      if (!px.ok) {
        all.fail(p.ok() ? pipeline::PredictFailure::BehindCamera : p.failure);
        continue;
      }
      const cv::Point2d truth = feats[static_cast<std::size_t>(q)].truth[static_cast<std::size_t>(k)];
      all.add(px.px, truth, px.sx, px.sy, px.s);
      here.add(px.px, truth);
    }
    per_view.push_back({{"view", k + 1},
                        {"forward_m", kForwardM * (k - 1) / 6.0},
                        {"mean_err_px", Scores::mean(here.d)},
                        {"median_err_px", Scores::median(here.d)}});
  }

  // Sets of four features away from camera height (as the paper would pick
  // them), each predicted from the other three: the paper's method and ours.
  const double vmin = opt.min_height_px / cam.focal_px();
  std::vector<int> eligible;
  for (int i = 0; i < n; ++i) {
    bool ok = true;
    for (int v = 0; v < n_views; ++v) ok = ok && std::abs(feats[static_cast<std::size_t>(i)].level[static_cast<std::size_t>(v)].y) >= vmin;
    if (ok) eligible.push_back(i);
  }
  Scores paper, ours4;
  int sets = 0;
  if (eligible.size() >= 4) {
    for (int s = 0; s < opt.sets; ++s) {
      std::vector<int> set = eligible;
      std::shuffle(set.begin(), set.end(), rng);
      set.resize(4);
      ++sets;
      for (int k = 2; k < n_views; ++k) {
        fill(k, set);
        for (int q = 0; q < 4; ++q) {
          const cv::Point2d truth = feats[static_cast<std::size_t>(set[static_cast<std::size_t>(q)])].truth[static_cast<std::size_t>(k)];
          std::array<cv::Point2d, 4> v1, v2;
          std::array<cv::Point2d, 3> v3;
          int m = 0;
          for (int j = 0; j < 4; ++j) {
            if (j == q) continue;
            v1[static_cast<std::size_t>(m)] = vs.level[0][static_cast<std::size_t>(j)];
            v2[static_cast<std::size_t>(m)] = vs.level[1][static_cast<std::size_t>(j)];
            v3[static_cast<std::size_t>(m)] = vs.level[2][static_cast<std::size_t>(j)];
            ++m;
          }
          v1[3] = vs.level[0][static_cast<std::size_t>(q)];
          v2[3] = vs.level[1][static_cast<std::size_t>(q)];
          const auto b = pipeline::four_point_predict(v1, v2, v3, config);
          const auto bpx = b.ok() ? to_pixels(cam, b) : PixelPrediction{};
          if (bpx.ok) paper.add(bpx.px, truth);
          else paper.fail(b.ok() ? pipeline::PredictFailure::BehindCamera : b.failure);

          const auto f = ours.solve(vs, 2, q);
          const auto p = f == pipeline::PredictFailure::None ? ours.predict(2, q) : pipeline::Prediction{f};
          const auto px = p.ok() ? to_pixels(cam, p) : PixelPrediction{};
          if (px.ok) ours4.add(px.px, truth, px.sx, px.sy, px.s);
          else ours4.fail(p.ok() ? pipeline::PredictFailure::BehindCamera : p.failure);
        }
      }
    }
  }

  Report rep("predict: the paper's protocol in " + world->name + " (0.91 m left, then six views over 3.05 m forward), " +
             std::to_string(n) + " SSD features tracked on rendered frames; errors against the simulator's projection");
  rep.note("ours: every co-visible feature in views 1, 2 and the predicted view, odometry prior (noise as stated), "
           "pixel sigma " + std::to_string(opt.pixel_sigma) + " px; each feature in each of the six forward views");
  rep.note("sets: " + std::to_string(sets) + " random sets of 4 among the " + std::to_string(eligible.size()) +
           " features over " + std::to_string(static_cast<int>(opt.min_height_px)) +
           " px from camera height; each predicted from the other three, by the paper's method (baseline_) and ours (ours4_)");
  add_scores(rep, "", all, true);
  rep.add("baseline_mean_err_px", Scores::mean(paper.d), "px");
  rep.add("baseline_mean_err_x_px", Scores::mean(paper.ex), "px");
  rep.add("baseline_mean_err_y_px", Scores::mean(paper.ey), "px");
  rep.add("baseline_median_err_px", Scores::median(paper.d), "px");
  rep.add("baseline_predictions", static_cast<double>(paper.d.size()));
  rep.add("baseline_failed", static_cast<double>(paper.failed()));
  rep.add_json("baseline_failures", paper.failures_json());
  add_scores(rep, "ours4_", ours4, true);
  rep.add("ours_ms_per_solve", solves > 0 ? 1e3 * solve_s / solves : NAN,
          "ms (" + std::to_string(n) + " points, 3 views: solve and predict, one core)");
  rep.add("paper_err_px", kPaperDist, "px");
  rep.add("paper_err_x_px", kPaperX, "px");
  rep.add("paper_err_y_px", kPaperY, "px");
  rep.add("features", n);
  rep.add("features_dropped", dropped, "lost by the tracker or out of some view");
  rep.add("track_err_px", Scores::mean(track_err), "px (mean, the input's own error)");
  rep.add("track_err_max_px", track_err.empty() ? NAN : *std::max_element(track_err.begin(), track_err.end()), "px");
  rep.add_json("per_view", per_view);
  rep.print(json);
  return 0;
}

// --points FILE: CONTRACTS.md's layout; pixels undistorted, optical axis level.
int run_points(const Options& opt, bool json) {
  std::ifstream in(opt.points);
  if (!in) {
    std::fprintf(stderr, "navbench predict: cannot read %s\n", opt.points.c_str());
    return 1;
  }
  const nlohmann::json j = nlohmann::json::parse(in, nullptr, false);
  auto bad = [&](const std::string& why) {
    std::fprintf(stderr, "navbench predict: %s: %s\n", opt.points.c_str(), why.c_str());
    return 1;
  };
  if (!j.is_object()) return bad("not a JSON object");
  double fx = 0, fy = 0, cx = 0, cy = 0;
  try {
    const auto& c = j.at("camera");
    fx = c.at("fx").get<double>();
    fy = c.at("fy").get<double>();
    cx = c.at("cx").get<double>();
    cy = c.at("cy").get<double>();
  } catch (const nlohmann::json::exception&) {
    return bad("key 'camera' must hold numbers fx, fy, cx, cy");
  }
  if (!(fx > 0) || !(fy > 0)) return bad("key 'camera': fx and fy must be positive");
  if (!j.contains("views") || !j["views"].is_array()) return bad("key 'views' must be a list");
  if (!j.contains("queries") || !j["queries"].is_array()) return bad("key 'queries' must be a list");
  const auto& views = j["views"];
  if (views.size() > static_cast<std::size_t>(pipeline::kPredictMaxViews))
    return bad("at most " + std::to_string(pipeline::kPredictMaxViews) + " views");
  std::map<std::string, int> names;
  std::vector<std::string> order;
  auto index_of = [&](const std::string& name) {
    auto it = names.find(name);
    if (it != names.end()) return it->second;
    order.push_back(name);
    return names[name] = static_cast<int>(order.size()) - 1;
  };
  pipeline::ViewSet vs;
  vs.reset(static_cast<int>(views.size()), pipeline::kPredictMaxPoints);
  std::vector<std::optional<pipeline::FloorPose>> odom(views.size());
  for (std::size_t v = 0; v < views.size(); ++v) {
    const std::string where = "views[" + std::to_string(v) + "]";
    const auto& view = views[v];
    if (!view.is_object() || !view.contains("points") || !view["points"].is_object())
      return bad("key '" + where + ".points' must be an object of NAME: [x, y]");
    for (const auto& [name, xy] : view["points"].items()) {
      if (!xy.is_array() || xy.size() != 2 || !xy[0].is_number() || !xy[1].is_number())
        return bad("key '" + where + ".points." + name + "' must be [x, y]");
      const int i = index_of(name);
      if (i >= pipeline::kPredictMaxPoints) return bad("at most " + std::to_string(pipeline::kPredictMaxPoints) + " points");
      vs.observe(static_cast<int>(v), i, {(xy[0].get<double>() - cx) / fx, (xy[1].get<double>() - cy) / fy});
    }
    if (view.contains("odometry")) {
      const auto& o = view["odometry"];
      try {
        odom[v] = pipeline::FloorPose{o.at("x_m").get<double>(), o.at("y_m").get<double>(), o.at("heading_rad").get<double>()};
      } catch (const nlohmann::json::exception&) {
        return bad("key '" + where + ".odometry' must hold numbers x_m, y_m, heading_rad");
      }
    }
  }
  vs.points = static_cast<int>(order.size());
  if (odom.size() > 0 && odom[0])
    for (std::size_t v = 1; v < odom.size(); ++v)
      if (odom[v]) vs.prior[v] = pipeline::odometry_prior(*odom[0], *odom[v]);

  pipeline::PredictorConfig config;
  config.focal_px = 0.5 * (fx + fy);
  config.pixel_sigma_px = opt.pixel_sigma;
  pipeline::PlanarPredictor ours(config);
  nlohmann::ordered_json out = nlohmann::ordered_json::array();
  Report rep("predict --points " + opt.points + ": ours (every co-visible point, odometry where given)");
  int predicted = 0;
  for (std::size_t q = 0; q < j["queries"].size(); ++q) {
    const auto& query = j["queries"][q];
    if (!query.is_object() || !query.contains("view") || !query["view"].is_number_integer() || !query.contains("point") ||
        !query["point"].is_string())
      return bad("key 'queries[" + std::to_string(q) + "]' must be {\"view\": K, \"point\": NAME}");
    const int view = query["view"].get<int>();
    const std::string name = query["point"].get<std::string>();
    nlohmann::ordered_json r = {{"view", view}, {"point", name}};
    pipeline::Prediction p;
    const auto it = names.find(name);
    if (view >= 0 && view < vs.views && it != names.end()) {
      // Seen there: predicted without that observation.
      const bool there = vs.seen[static_cast<std::size_t>(view)][static_cast<std::size_t>(it->second)];
      const auto f = ours.solve(vs, there ? view : -1, there ? it->second : -1);
      p = f == pipeline::PredictFailure::None ? ours.predict(view, it->second) : pipeline::Prediction{f};
    }
    if (p.ok()) {
      const cv::Point2d px = p.pixel(fx, fy, cx, cy);
      r["x"] = px.x;
      r["y"] = px.y;
      r["sigma_px"] = p.sigma_px(fx, fy);
      ++predicted;
      char line[160];
      std::snprintf(line, sizeof line, "view %d %s: (%.2f, %.2f) px, sigma %.2f px", view, name.c_str(), px.x, px.y,
                    p.sigma_px(fx, fy));
      rep.note(line);
    } else {
      r["x"] = nullptr;
      r["y"] = nullptr;
      r["sigma_px"] = nullptr;
      r["reason"] = pipeline::failure_name(p.failure);
      r["reason_text"] = pipeline::describe(p.failure);
      rep.note("view " + std::to_string(view) + " " + name + ": " + pipeline::describe(p.failure));
    }
    out.push_back(r);
  }
  rep.add("queries", static_cast<double>(out.size()));
  rep.add("predicted", predicted);
  rep.add_json("predictions", out);
  rep.print(json);
  return 0;
}

}  // namespace

Runner add_predict(CLI::App& sub) {
  auto opt = std::make_shared<Options>();
  sub.add_option("--points", opt->points, "predict from the observations in FILE (CONTRACTS.md) instead of the protocol")
      ->check(CLI::ExistingFile);
  sub.add_option("--world", opt->world, "world file for the protocol (default: worlds/bench/predict_lab.yaml)")->check(CLI::ExistingFile);
  sub.add_option("--camera", opt->camera, "calibration YAML (default: the shipped turret camera)")->check(CLI::ExistingFile);
  sub.add_option("--features", opt->features, "SSD features selected in the first view (default 24)")->check(tools::whole_in(4, 32));
  sub.add_option("--sets", opt->sets, "random sets of four for the paper's method (default 60)")->check(tools::whole_in(1, 10000));
  sub.add_option("--step", opt->step_m, "metres between rendered frames (default 0.02)")->check(tools::real_in(0.002, 0.2));
  sub.add_option("--pixel-sigma", opt->pixel_sigma, "image noise the predictor assumes, px (default 0.5)")->check(tools::real_in(0.01, 10.0));
  sub.add_option("--seed", opt->seed, "seed of the odometry noise and the sets (default 1)");
  return [opt](bool json) { return opt->points.empty() ? run_protocol(*opt, json) : run_points(*opt, json); };
}

}  // namespace navbench
