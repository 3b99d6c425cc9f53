// The planar-motion predictor: the paper's four-point method and ours are
// exact on noise-free input; every degenerate case gives its reason; the
// 1-sigma of ours covers about 68% of the errors on noisy input; odometry
// helps when points are few; and neither allocates once warm.
#include <doctest/doctest.h>

#include <cmath>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "alloc_counter.hpp"
#include "pipeline/predictor.hpp"

namespace {

using pipeline::PredictFailure;

constexpr double kF = 520.0;

struct Pose {
  double right, forward, yaw;
};
struct Point3 {
  double x, z, h;  // ground position in view 0's frame; height, y down
};

// Level coordinates of p seen from a camera at `c` (its pose in view 0's frame).
cv::Point2d see(const Pose& c, const Point3& p, double* depth = nullptr) {
  const double dx = p.x - c.right, dz = p.z - c.forward;
  const double X = std::cos(c.yaw) * dx + std::sin(c.yaw) * dz;
  const double Z = -std::sin(c.yaw) * dx + std::cos(c.yaw) * dz;
  if (depth) *depth = Z;
  return {X / Z, p.h / Z};
}

double px_error(cv::Point2d a, cv::Point2d b) { return kF * std::hypot(a.x - b.x, a.y - b.y); }

// Points ahead of every view of the paper's protocol, at heights away from
// the camera's.
std::vector<Point3> scene(std::mt19937& rng, int n) {
  std::uniform_real_distribution<double> x(-2.5, 2.0), z(5.0, 10.0), h(0.25, 1.1), sign(0.0, 1.0);
  std::vector<Point3> pts;
  for (int i = 0; i < n; ++i) pts.push_back({x(rng), z(rng), (sign(rng) < 0.6 ? 1.0 : -1.0) * h(rng)});
  return pts;
}

// The paper's protocol: view 1, view 2 after 0.91 m to the left, then six
// along a 3.05 m forward translation (with a little turning).
std::vector<Pose> protocol_views() {
  std::vector<Pose> v{{0, 0, 0}, {-0.91, 0, 0.02}};
  for (int j = 1; j <= 6; ++j) v.push_back({-0.91 + 0.03 * j, 3.05 * j / 6.0, 0.02 - 0.015 * j});
  return v;
}

cv::Point2d noisy(cv::Point2d l, std::mt19937& rng, double sigma_px) {
  std::normal_distribution<double> n(0.0, sigma_px / kF);
  return {l.x + n(rng), l.y + n(rng)};
}

pipeline::PredictorConfig config(double sigma_px = 0.5) {
  pipeline::PredictorConfig c;
  c.focal_px = kF;
  c.pixel_sigma_px = sigma_px;
  return c;
}

// Views {0, 1, k} of `pts` into a ViewSet; odometry priors when asked.
void fill(pipeline::ViewSet& vs, const std::vector<Pose>& views, int k, const std::vector<Point3>& pts,
          std::mt19937* rng = nullptr, double sigma_px = 0.0, const pipeline::MotionPrior* prior_sigma = nullptr) {
  const int idx[3] = {0, 1, k};
  vs.reset(3, static_cast<int>(pts.size()));
  for (int j = 0; j < 3; ++j) {
    for (int i = 0; i < static_cast<int>(pts.size()); ++i) {
      const cv::Point2d l = see(views[idx[j]], pts[i]);
      vs.observe(j, i, rng ? noisy(l, *rng, sigma_px) : l);
    }
    if (prior_sigma && j > 0) {
      pipeline::MotionPrior p = *prior_sigma;
      p.known = true;
      const Pose& t = views[idx[j]];
      p.mean = {t.right, t.forward, t.yaw};
      if (rng) {
        std::normal_distribution<double> n(0.0, 1.0);
        p.mean.right_m += p.sigma_right_m * n(*rng);
        p.mean.forward_m += p.sigma_forward_m * n(*rng);
        p.mean.yaw_rad += p.sigma_yaw_rad * n(*rng);
      }
      vs.prior[j] = p;
    }
  }
}

}  // namespace

TEST_CASE("predictor: the paper's four-point method is exact on noise-free input") {
  std::mt19937 rng(11);
  const auto views = protocol_views();
  double worst = 0;
  int n = 0;
  for (int trial = 0; trial < 40; ++trial) {
    const auto pts = scene(rng, 4);
    for (int k = 2; k < 8; ++k)
      for (int q = 0; q < 4; ++q) {
        std::array<cv::Point2d, 4> v1, v2;
        std::array<cv::Point2d, 3> v3;
        int m = 0;
        // p3 of the method is point q; p0..p2 the others.
        std::array<int, 4> order{};
        for (int i = 0; i < 4; ++i)
          if (i != q) order[m++] = i;
        order[3] = q;
        for (int i = 0; i < 4; ++i) {
          v1[i] = see(views[0], pts[order[i]]);
          v2[i] = see(views[1], pts[order[i]]);
          if (i < 3) v3[i] = see(views[k], pts[order[i]]);
        }
        const auto p = pipeline::four_point_predict(v1, v2, v3, config());
        REQUIRE_MESSAGE(p.ok(), pipeline::describe(p.failure));
        worst = std::max(worst, px_error(p.level, see(views[k], pts[q])));
        CHECK(std::isnan(p.sigma_px(kF, kF)));
        ++n;
      }
  }
  CHECK(n == 40 * 6 * 4);
  CHECK(worst < 1e-4);
}

TEST_CASE("predictor: ours is exact on noise-free input, without and with odometry, and reports the offset") {
  std::mt19937 rng(12);
  const auto views = protocol_views();
  pipeline::PlanarPredictor ours(config());
  pipeline::ViewSet vs;
  double worst = 0, worst_offset = 0, worst_sigma = 0;
  for (int trial = 0; trial < 10; ++trial) {
    const auto pts = scene(rng, 4 + trial);
    for (bool odometry : {false, true}) {
      pipeline::MotionPrior sigma;
      for (int k = 2; k < 8; ++k) {
        fill(vs, views, k, pts, nullptr, 0.0, odometry ? &sigma : nullptr);
        for (int q = 0; q < static_cast<int>(pts.size()); ++q) {
          REQUIRE(ours.solve(vs, 2, q) == PredictFailure::None);
          const auto p = ours.predict(2, q);
          REQUIRE_MESSAGE(p.ok(), pipeline::describe(p.failure));
          worst = std::max(worst, px_error(p.level, see(views[k], pts[q])));
          worst_sigma = std::max(worst_sigma, p.sigma_px(kF, kF));
        }
        CHECK(ours.metric() == odometry);
        if (odometry) {
          const auto o = ours.offset(2);
          worst_offset = std::max({worst_offset, std::abs(o.right_m - views[k].right),
                                   std::abs(o.forward_m - views[k].forward), std::abs(o.yaw_rad - views[k].yaw)});
        }
      }
    }
  }
  CHECK(worst < 1e-4);
  CHECK(worst_offset < 1e-6);
  CHECK(worst_sigma > 0.0);  // the covariance is that of 0.5 px noise, even when the input has none
}

TEST_CASE("predictor: with the map's structure, the current view's offset and every marker are exact") {
  std::mt19937 rng(13);
  pipeline::KeyScenePredictor known(config());
  pipeline::KnownScene ks;
  double worst = 0, worst_offset = 0;
  for (int trial = 0; trial < 30; ++trial) {
    const auto pts = scene(rng, 8);
    std::uniform_real_distribution<double> r(-0.4, 0.4), f(-0.5, 2.5), y(-0.2, 0.2);
    const Pose cur{r(rng), f(rng), y(rng)};
    ks.reset(8);
    for (int i = 0; i < 8; ++i) {
      const cv::Point2d key = see({0, 0, 0}, pts[i]);
      mapstore::DepthEstimate d;
      d.known = true;
      d.depth_m = static_cast<float>(pts[i].z);
      d.height_m = static_cast<float>(-pts[i].h);
      d.depth_var = 1e-4f;
      d.height_var = 1e-5f;
      ks.point[i] = pipeline::known_point(key, d);
      // The float storage of the map is the truth here.
      const Point3 stored{key.x * d.depth_m, d.depth_m, -d.height_m};
      if (i < 4) ks.observe(i, see(cur, stored));
    }
    REQUIRE(known.locate(ks) == PredictFailure::None);
    const auto o = known.offset();
    worst_offset = std::max({worst_offset, std::abs(o.right_m - cur.right), std::abs(o.forward_m - cur.forward),
                             std::abs(o.yaw_rad - cur.yaw)});
    for (int i = 4; i < 8; ++i) {
      const auto p = known.predict(i);
      REQUIRE(p.ok());
      const Point3 stored{ks.point[i].key_level.x * ks.point[i].depth_m, ks.point[i].depth_m, -ks.point[i].height_m};
      worst = std::max(worst, px_error(p.level, see(cur, stored)));
    }
  }
  CHECK(worst < 1e-4);
  CHECK(worst_offset < 1e-6);
}

TEST_CASE("predictor: degenerate input gives its reason, never a number") {
  const auto views = protocol_views();
  const std::vector<Point3> pts{{-1.0, 7.0, 0.8}, {1.2, 6.0, -0.5}, {0.3, 8.5, 0.6}, {-0.4, 5.5, 0.9}};
  auto four = [&](const std::vector<Point3>& p, const Pose& a, const Pose& b, const Pose& c) {
    std::array<cv::Point2d, 4> v1, v2;
    std::array<cv::Point2d, 3> v3;
    for (int i = 0; i < 4; ++i) {
      v1[i] = see(a, p[i]);
      v2[i] = see(b, p[i]);
      if (i < 3) v3[i] = see(c, p[i]);
    }
    return pipeline::four_point_predict(v1, v2, v3, config());
  };
  REQUIRE(four(pts, views[0], views[1], views[4]).ok());

  SUBCASE("a point at camera height") {
    auto p = pts;
    p[1].h = 0.0;
    CHECK(four(p, views[0], views[1], views[4]).failure == PredictFailure::PointAtCameraHeight);
  }
  SUBCASE("no baseline between the structure views") {
    CHECK(four(pts, views[0], {0.0, 0.0, 0.05}, views[4]).failure == PredictFailure::BaselineTooShort);
    CHECK(four(pts, views[0], {0.003, 0.0, 0.0}, views[4]).failure == PredictFailure::BaselineTooShort);
  }
  SUBCASE("every point at one ground position: the rotation is unobservable") {
    const std::vector<Point3> column{{0.5, 7.0, 0.8}, {0.5, 7.0, -0.4}, {0.5, 7.0, 0.3}, {0.5, 7.0, 1.1}};
    CHECK(four(column, views[0], views[1], views[4]).failure == PredictFailure::Degenerate);
  }
  SUBCASE("the predicted point is behind the camera") {
    auto p = pts;
    p[3] = {-0.9, 1.5, 0.9};  // view 4 is 1.5 m forward of it... and beyond
    CHECK(four(p, views[0], views[1], {-0.85, 2.5, 0.0}).failure == PredictFailure::BehindCamera);
  }

  pipeline::PlanarPredictor ours(config());
  pipeline::ViewSet vs;
  SUBCASE("ours: too few points, a point in one view only, an unknown point") {
    fill(vs, views, 4, {pts[0]});
    CHECK(ours.solve(vs) == PredictFailure::TooFewPoints);
    CHECK(ours.predict(2, 0).failure == PredictFailure::TooFewPoints);
    fill(vs, views, 4, pts);
    vs.seen[1][3] = false;
    REQUIRE(ours.solve(vs, 2, 3) == PredictFailure::None);
    CHECK(ours.predict(2, 3).failure == PredictFailure::TooFewViews);
    CHECK(ours.predict(2, 7).failure == PredictFailure::UnknownPoint);
    CHECK(ours.predict(5, 0).failure == PredictFailure::UnknownPoint);
  }
  SUBCASE("ours: no baseline and no odometry") {
    fill(vs, {{0, 0, 0}, {0, 0, 0.05}, {0, 0, -0.03}}, 2, pts);
    CHECK(ours.solve(vs) == PredictFailure::BaselineTooShort);
  }
  SUBCASE("ours: with odometry, a point at camera height is still predicted, from its bearings") {
    auto p = pts;
    p[2].h = 0.0;
    pipeline::MotionPrior sigma;
    fill(vs, views, 5, p, nullptr, 0.0, &sigma);
    REQUIRE(ours.solve(vs, 2, 2) == PredictFailure::None);
    const auto pr = ours.predict(2, 2);
    REQUIRE(pr.ok());
    CHECK(px_error(pr.level, see(views[5], p[2])) < 1e-4);
  }
  SUBCASE("ours: a point straight ahead at camera height along a forward motion has no depth") {
    auto p = pts;
    p[2] = {0.0, 8.0, 0.0};
    pipeline::MotionPrior sigma;
    fill(vs, {{0, 0, 0}, {0, 1.0, 0}, {0.5, 2.0, 0}}, 2, p, nullptr, 0.0, &sigma);
    vs.seen[2][2] = false;
    REQUIRE(ours.solve(vs) == PredictFailure::None);
    CHECK(ours.predict(2, 2).failure == PredictFailure::BaselineTooShort);
    CHECK(ours.predict(2, 0).ok());
  }
  SUBCASE("ours: a view whose observations fit no planar motion") {
    std::mt19937 rng(21);
    std::uniform_real_distribution<double> anywhere(-0.5, 0.5);
    std::vector<Point3> many = pts;
    for (const Point3& p : scene(rng, 6)) many.push_back(p);
    fill(vs, views, 4, many);
    for (int i = 0; i < static_cast<int>(many.size()); ++i) vs.level[2][i] = {anywhere(rng), anywhere(rng)};
    CHECK(ours.solve(vs) == PredictFailure::Inconsistent);
    CHECK(ours.predict(2, 0).failure == PredictFailure::Inconsistent);
  }
  SUBCASE("ours: every point at one ground position") {
    const std::vector<Point3> column{{0.5, 7.0, 0.8}, {0.5, 7.0, -0.4}, {0.5, 7.0, 0.3}, {0.5, 7.0, 1.1}};
    fill(vs, views, 4, column);
    CHECK(ours.solve(vs) == PredictFailure::Degenerate);
  }
  SUBCASE("ours: the predicted point is behind the camera") {
    auto p = pts;
    p.push_back({-0.9, 2.0, 0.9});
    pipeline::MotionPrior sigma;
    fill(vs, {{0, 0, 0}, {-0.91, 0, 0}, {-0.85, 2.5, 0}}, 2, p, nullptr, 0.0, &sigma);
    vs.seen[2][4] = false;
    REQUIRE(ours.solve(vs) == PredictFailure::None);
    CHECK(ours.predict(2, 4).failure == PredictFailure::BehindCamera);
  }

  pipeline::KeyScenePredictor known(config());
  pipeline::KnownScene ks;
  SUBCASE("known structure: one marker seen and no odometry; an unknown depth") {
    ks.reset(3);
    for (int i = 0; i < 3; ++i) {
      mapstore::DepthEstimate d;
      d.known = i != 2;
      d.depth_m = static_cast<float>(pts[i].z);
      d.height_m = static_cast<float>(-pts[i].h);
      d.depth_var = 1e-3f;
      d.height_var = 1e-4f;
      ks.point[i] = pipeline::known_point(see({0, 0, 0}, pts[i]), d);
    }
    ks.observe(0, see({0.1, 0.5, 0.0}, pts[0]));
    CHECK(known.locate(ks) == PredictFailure::TooFewPoints);
    ks.observe(1, see({0.1, 0.5, 0.0}, pts[1]));
    ks.prior.known = true;
    ks.prior.mean = {0.1, 0.5, 0.0};
    REQUIRE(known.locate(ks) == PredictFailure::None);
    CHECK(known.predict(2).failure == PredictFailure::NoDepth);
    CHECK(known.predict(9).failure == PredictFailure::UnknownPoint);
  }
  for (int f = 0; f <= static_cast<int>(PredictFailure::NoDepth); ++f) {
    CHECK(std::string(pipeline::failure_name(static_cast<PredictFailure>(f))) != "unknown");
    CHECK(std::string(pipeline::describe(static_cast<PredictFailure>(f))).size() > 5);
  }
}

TEST_CASE("predictor: ours' 1-sigma covers about 68% of the errors on noisy input") {
  std::mt19937 rng(14);
  const auto views = protocol_views();
  pipeline::PlanarPredictor ours(config(0.5));
  pipeline::ViewSet vs;
  pipeline::MotionPrior sigma;
  sigma.sigma_right_m = sigma.sigma_forward_m = 0.03;
  sigma.sigma_yaw_rad = 0.01;
  int n = 0, in_x = 0, in_y = 0;
  double err = 0;
  for (int trial = 0; trial < 600; ++trial) {
    const auto pts = scene(rng, 8);
    const int k = 2 + trial % 6;
    fill(vs, views, k, pts, &rng, 0.5, trial % 2 ? &sigma : nullptr);
    const int q = trial % 8;
    if (ours.solve(vs, 2, q) != PredictFailure::None) continue;
    const auto p = ours.predict(2, q);
    if (!p.ok()) continue;
    const cv::Point2d truth = see(views[k], pts[q]);
    const double ex = kF * std::abs(p.level.x - truth.x), ey = kF * std::abs(p.level.y - truth.y);
    in_x += ex <= p.sigma_axis_px(0, kF) ? 1 : 0;
    in_y += ey <= p.sigma_axis_px(1, kF) ? 1 : 0;
    err += std::hypot(ex, ey);
    ++n;
  }
  CHECK(n >= 590);
  MESSAGE("coverage x " << double(in_x) / n << ", y " << double(in_y) / n << ", mean error " << err / n << " px");
  CHECK(double(in_x) / n == doctest::Approx(0.68).epsilon(0.15));
  CHECK(double(in_y) / n == doctest::Approx(0.68).epsilon(0.15));

  // Known structure: map depths with their variances, odometry noisy.
  pipeline::KeyScenePredictor known(config(0.5));
  pipeline::KnownScene ks;
  n = in_x = in_y = 0;
  std::normal_distribution<double> unit(0.0, 1.0);
  for (int trial = 0; trial < 300; ++trial) {
    const auto pts = scene(rng, 8);
    const Pose cur{0.3 * unit(rng), 1.5 + 0.5 * unit(rng), 0.1 * unit(rng)};
    ks.reset(8);
    std::vector<Point3> stored(8);
    for (int i = 0; i < 8; ++i) {
      // The map's structure: the truth plus its stated error, the height's
      // mostly that of the depth along the key scene's ray (as triangulated).
      const double sz = 0.05 * pts[i].z, sh = 0.005, slope = pts[i].h / pts[i].z;
      const double dz = sz * unit(rng);
      mapstore::DepthEstimate d;
      d.known = true;
      d.depth_m = static_cast<float>(pts[i].z + dz);
      d.height_m = static_cast<float>(-(pts[i].h + slope * dz) + sh * unit(rng));
      d.depth_var = static_cast<float>(sz * sz);
      d.height_var = static_cast<float>(slope * slope * sz * sz + sh * sh);
      ks.point[i] = pipeline::known_point(see({0, 0, 0}, pts[i]), d);
      if (i < 5) ks.observe(i, noisy(see(cur, pts[i]), rng, 0.5));
    }
    if (known.locate(ks) != PredictFailure::None) continue;
    for (int i = 5; i < 8; ++i) {
      const auto p = known.predict(i);
      if (!p.ok()) continue;
      const cv::Point2d truth = see(cur, pts[i]);
      in_x += kF * std::abs(p.level.x - truth.x) <= p.sigma_axis_px(0, kF) ? 1 : 0;
      in_y += kF * std::abs(p.level.y - truth.y) <= p.sigma_axis_px(1, kF) ? 1 : 0;
      ++n;
    }
  }
  CHECK(n >= 850);
  MESSAGE("known structure: coverage x " << double(in_x) / n << ", y " << double(in_y) / n);
  CHECK(double(in_x) / n == doctest::Approx(0.68).epsilon(0.15));
  CHECK(double(in_y) / n == doctest::Approx(0.68).epsilon(0.15));
}

TEST_CASE("predictor: the odometry prior helps when points are few") {
  std::mt19937 rng(15);
  const auto views = protocol_views();
  pipeline::PlanarPredictor ours(config(0.5));
  pipeline::ViewSet vs;
  pipeline::MotionPrior sigma;
  sigma.sigma_right_m = sigma.sigma_forward_m = 0.02;
  sigma.sigma_yaw_rad = 0.005;
  double with = 0, without = 0;
  int n = 0;
  for (int trial = 0; trial < 200; ++trial) {
    const auto pts = scene(rng, 4);
    const int k = 2 + trial % 6;
    std::mt19937 same(static_cast<unsigned>(trial));
    fill(vs, views, k, pts, &same, 0.5, nullptr);
    if (ours.solve(vs, 2, 3) != PredictFailure::None) continue;
    const auto a = ours.predict(2, 3);
    std::mt19937 again(static_cast<unsigned>(trial));
    fill(vs, views, k, pts, &again, 0.5, &sigma);
    if (ours.solve(vs, 2, 3) != PredictFailure::None || !a.ok()) continue;
    const auto b = ours.predict(2, 3);
    if (!b.ok()) continue;
    without += px_error(a.level, see(views[k], pts[3]));
    with += px_error(b.level, see(views[k], pts[3]));
    ++n;
  }
  REQUIRE(n >= 190);
  MESSAGE("4 points, 3 in the view: mean error without odometry " << without / n << " px, with " << with / n << " px");
  CHECK(with < 0.8 * without);
}

TEST_CASE("predictor: no allocation once warm") {
  if (!testutil::alloc_counting_available()) return;
  std::mt19937 rng(16);
  const auto views = protocol_views();
  const auto pts = scene(rng, 32);
  pipeline::PlanarPredictor ours(config());
  pipeline::KeyScenePredictor known(config());
  pipeline::ViewSet vs;
  pipeline::KnownScene ks;
  pipeline::MotionPrior sigma;
  fill(vs, views, 6, pts, &rng, 0.5, &sigma);
  ks.reset(32);
  for (int i = 0; i < 32; ++i) {
    mapstore::DepthEstimate d{true, static_cast<float>(pts[i].z), 0.01f, static_cast<float>(-pts[i].h), 0.001f};
    ks.point[i] = pipeline::known_point(see({0, 0, 0}, pts[i]), d);
    if (i % 2) ks.observe(i, see(views[4], pts[i]));
  }
  std::array<cv::Point2d, 4> v1, v2;
  std::array<cv::Point2d, 3> v3;
  for (int i = 0; i < 4; ++i) {
    v1[i] = see(views[0], pts[i]);
    v2[i] = see(views[1], pts[i]);
    if (i < 3) v3[i] = see(views[5], pts[i]);
  }
  REQUIRE(ours.solve(vs, 2, 0) == PredictFailure::None);
  REQUIRE(known.locate(ks) == PredictFailure::None);
  pipeline::KnownScene two = ks;  // two markers seen, the fewest that locate
  two.seen.fill(false);
  two.observe(1, see(views[4], pts[1]));
  two.observe(3, see(views[4], pts[3]));
  double sink = 0;
  testutil::CountAllocations count;
  for (int round = 0; round < 3; ++round) {
    vs.prior[1].known = round != 1;  // also the path without odometry
    vs.prior[2].known = round != 1;
    REQUIRE(ours.solve(vs, 2, round) == PredictFailure::None);
    for (int i = 0; i < 32; ++i) sink += ours.predict(2, i).level.x;
    REQUIRE(known.locate(ks, round) == PredictFailure::None);
    for (int i = 0; i < 32; i += 2) sink += known.predict(i).level.x;
    REQUIRE(known.locate(two) == PredictFailure::None);
    for (int i = 0; i < 32; i += 2) sink += known.predict(i).level.x;
    sink += pipeline::four_point_predict(v1, v2, v3, config()).level.y;
  }
  CHECK(count.count() == 0);
  CHECK(std::isfinite(sink));
  {
    testutil::CountAllocations fresh;  // the counter is live: it sees an image buffer
    cv::Mat buffer(64, 64, CV_8UC1);
    CHECK(fresh.count() > 0);
  }
}

TEST_CASE("predictor: odometry on some views only still gives the metric answer") {
  std::mt19937 rng(17);
  const auto views = protocol_views();
  pipeline::PlanarPredictor ours(config());
  pipeline::ViewSet vs;
  pipeline::MotionPrior sigma;
  double worst = 0, worst_offset = 0;
  for (int trial = 0; trial < 20; ++trial) {
    const auto pts = scene(rng, 6);
    const int k = 2 + trial % 6;
    fill(vs, views, k, pts, nullptr, 0.0, &sigma);
    vs.prior[1].known = false;  // the sideways view without odometry
    REQUIRE(ours.solve(vs, 2, trial % 6) == PredictFailure::None);
    CHECK(ours.metric());
    const auto p = ours.predict(2, trial % 6);
    REQUIRE(p.ok());
    worst = std::max(worst, px_error(p.level, see(views[k], pts[static_cast<std::size_t>(trial % 6)])));
    const auto o = ours.offset(1);
    worst_offset = std::max({worst_offset, std::abs(o.right_m - views[1].right), std::abs(o.forward_m - views[1].forward)});
  }
  CHECK(worst < 1e-4);
  CHECK(worst_offset < 1e-6);
}

TEST_CASE("predictor: a wrong track among many barely moves ours (Huber), unlike plain least squares") {
  std::mt19937 rng(18);
  const auto views = protocol_views();
  pipeline::PredictorConfig plain_config = config();
  plain_config.huber_sigmas = 1e9;
  pipeline::PlanarPredictor robust(config()), plain(plain_config);
  pipeline::ViewSet vs;
  double robust_err = 0, plain_err = 0;
  int n = 0;
  for (int trial = 0; trial < 40; ++trial) {
    const auto pts = scene(rng, 12);
    const int k = 2 + trial % 6;
    fill(vs, views, k, pts, &rng, 0.5, nullptr);
    // Point 0 locked onto the wrong texture in the predicted view: 25 px off.
    vs.level[2][0].x += 25.0 / kF;
    for (int q = 1; q < 12; ++q) {
      if (robust.solve(vs, 2, q) != PredictFailure::None || plain.solve(vs, 2, q) != PredictFailure::None) continue;
      const auto a = robust.predict(2, q), b = plain.predict(2, q);
      if (!a.ok() || !b.ok()) continue;
      robust_err += px_error(a.level, see(views[k], pts[static_cast<std::size_t>(q)]));
      plain_err += px_error(b.level, see(views[k], pts[static_cast<std::size_t>(q)]));
      ++n;
    }
  }
  REQUIRE(n > 400);
  MESSAGE("one 25 px outlier in 12 points: mean error robust " << robust_err / n << " px, plain " << plain_err / n << " px");
  CHECK(robust_err < 0.35 * plain_err);
}

TEST_CASE("predictor: with the map's structure, a wrong track barely moves the offset") {
  std::mt19937 rng(19);
  pipeline::PredictorConfig plain_config = config();
  plain_config.huber_sigmas = 1e9;
  pipeline::KeyScenePredictor robust(config()), plain(plain_config);
  pipeline::KnownScene ks;
  double robust_err = 0, plain_err = 0;
  int n = 0;
  for (int trial = 0; trial < 100; ++trial) {
    const auto pts = scene(rng, 10);
    const Pose cur{0.2, 1.5, 0.05};
    ks.reset(10);
    for (int i = 0; i < 10; ++i) {
      mapstore::DepthEstimate d{true, static_cast<float>(pts[i].z), 1e-4f, static_cast<float>(-pts[i].h), 1e-5f};
      ks.point[i] = pipeline::known_point(see({0, 0, 0}, pts[i]), d);
      if (i < 7) ks.observe(i, noisy(see(cur, pts[i]), rng, 0.5));
    }
    ks.level[0].y += 30.0 / kF;  // a wrong lock
    if (robust.locate(ks) != PredictFailure::None || plain.locate(ks) != PredictFailure::None) continue;
    for (int i = 7; i < 10; ++i) {
      robust_err += px_error(robust.predict(i).level, see(cur, pts[i]));
      plain_err += px_error(plain.predict(i).level, see(cur, pts[i]));
      ++n;
    }
  }
  REQUIRE(n >= 290);
  MESSAGE("known structure, one 30 px outlier in 7: mean error robust " << robust_err / n << " px, plain " << plain_err / n << " px");
  CHECK(robust_err < 0.35 * plain_err);
}

TEST_CASE("predictor: offsets follow CONTRACTS.md's planar poses") {
  // A key camera at (1, 2) looking along +y: its right is +x.
  const pipeline::FloorPose key{1.0, 2.0, std::numbers::pi / 2};
  const auto o = pipeline::offset_between(key, {1.5, 4.0, std::numbers::pi / 2 + 0.2});
  CHECK(o.right_m == doctest::Approx(0.5));
  CHECK(o.forward_m == doctest::Approx(2.0));
  CHECK(o.yaw_rad == doctest::Approx(0.2));  // turned left
  const auto left = pipeline::offset_between({0, 0, 0}, {0.0, 0.91, 0.0});
  CHECK(left.right_m == doctest::Approx(-0.91));  // +y is to the left of a camera looking along +x
  CHECK(left.forward_m == doctest::Approx(0.0).epsilon(1e-12));
  const auto wrapped = pipeline::offset_between({0, 0, 3.0}, {0, 0, -3.0});
  CHECK(wrapped.yaw_rad == doctest::Approx(2 * std::numbers::pi - 6.0));
  const auto p = pipeline::odometry_prior({0, 0, 0}, {3.0, 4.0, 0.0});
  CHECK(p.known);
  CHECK(p.sigma_forward_m == doctest::Approx(0.005 + 0.02 * 5.0));
  CHECK(p.sigma_yaw_rad == doctest::Approx(0.003 + 0.01 * 5.0));
}

namespace {

// The map's structure of `pts` seen from the key scene at the origin, exact
// (variances small) or with the stated error of a triangulated depth.
void known_map(pipeline::KnownScene& ks, const std::vector<Point3>& pts, std::mt19937* rng = nullptr) {
  std::normal_distribution<double> unit(0.0, 1.0);
  ks.reset(static_cast<int>(pts.size()));
  for (std::size_t i = 0; i < pts.size(); ++i) {
    const double sz = rng ? 0.05 * pts[i].z : 0.01, sh = 0.005, slope = pts[i].h / pts[i].z;
    const double dz = rng ? sz * unit(*rng) : 0.0;
    mapstore::DepthEstimate d;
    d.known = true;
    d.depth_m = static_cast<float>(pts[i].z + dz);
    d.height_m = static_cast<float>(-(pts[i].h + slope * dz) + (rng ? sh * unit(*rng) : 0.0));
    d.depth_var = static_cast<float>(sz * sz);
    d.height_var = static_cast<float>(slope * slope * sz * sz + sh * sh);
    ks.point[i] = pipeline::known_point(see({0, 0, 0}, pts[i]), d);
  }
}

// Point i as the map stores it (floats): the truth of the noise-free cases.
Point3 stored(const pipeline::KnownScene& ks, int i) {
  const auto& k = ks.point[static_cast<std::size_t>(i)];
  return {k.key_level.x * k.depth_m, k.depth_m, -k.height_m};
}

}  // namespace

TEST_CASE("predictor: two markers with the map's depths fix the offset exactly; one does with the odometry prior") {
  std::mt19937 rng(31);
  pipeline::KeyScenePredictor known(config());
  pipeline::KnownScene ks;
  std::uniform_real_distribution<double> r(-0.4, 0.4), f(-0.5, 2.5), y(-0.2, 0.2);
  double worst = 0, worst_offset = 0, worst_one = 0;
  double sigma_two = 0, sigma_four = 0;
  int n = 0;
  for (int trial = 0; trial < 40; ++trial) {
    const auto pts = scene(rng, 6);
    const Pose cur{r(rng), f(rng), y(rng)};
    known_map(ks, pts);
    // Four seen, then the first two only: the same markers predicted.
    for (int i = 0; i < 4; ++i) ks.observe(i, see(cur, stored(ks, i)));
    REQUIRE(known.locate(ks) == PredictFailure::None);
    for (int i = 4; i < 6; ++i) sigma_four += known.predict(i).sigma_px(kF, kF);
    ks.seen[2] = ks.seen[3] = false;
    REQUIRE(known.locate(ks) == PredictFailure::None);
    CHECK(known.used_points() == 2);
    const auto o = known.offset();
    worst_offset = std::max({worst_offset, std::abs(o.right_m - cur.right), std::abs(o.forward_m - cur.forward),
                             std::abs(o.yaw_rad - cur.yaw)});
    for (int i = 2; i < 6; ++i) {
      const auto p = known.predict(i);
      REQUIRE_MESSAGE(p.ok(), pipeline::describe(p.failure));
      worst = std::max(worst, px_error(p.level, see(cur, stored(ks, i))));
      if (i >= 4) sigma_two += p.sigma_px(kF, kF), ++n;
    }
    // One marker: nothing without odometry, exact with it.
    ks.seen[1] = false;
    CHECK(known.locate(ks) == PredictFailure::TooFewPoints);
    ks.prior.known = true;
    ks.prior.mean = {cur.right, cur.forward, cur.yaw};
    REQUIRE(known.locate(ks) == PredictFailure::None);
    for (int i = 1; i < 6; ++i) worst_one = std::max(worst_one, px_error(known.predict(i).level, see(cur, stored(ks, i))));
  }
  MESSAGE("mean 1-sigma of a prediction: from 4 markers " << sigma_four / n << " px, from 2 " << sigma_two / n << " px");
  CHECK(worst < 1e-4);
  CHECK(worst_offset < 1e-6);
  CHECK(worst_one < 1e-4);
  CHECK(sigma_two > 1.2 * sigma_four);  // fewer markers, a wider window
}

TEST_CASE("predictor: two markers' degenerate cases give their reason") {
  const std::vector<Point3> pts{{-1.0, 7.0, 0.8}, {1.2, 6.0, -0.5}, {0.3, 8.5, 0.6}};
  const Pose cur{0.15, 0.8, 0.06};
  pipeline::KeyScenePredictor known(config());
  pipeline::KnownScene ks;
  auto two = [&](const std::vector<Point3>& p) {
    known_map(ks, p);
    ks.observe(0, see(cur, stored(ks, 0)));
    ks.observe(1, see(cur, stored(ks, 1)));
  };
  two(pts);
  REQUIRE(known.locate(ks) == PredictFailure::None);

  SUBCASE("one above the other, on one bearing: the yaw is free; the odometry fixes it") {
    two({{0.4, 7.0, 0.8}, {0.4, 7.0, -0.5}, pts[2]});
    CHECK(known.locate(ks) == PredictFailure::Degenerate);
    CHECK(known.predict(2).failure == PredictFailure::NotConverged);
    ks.prior = pipeline::odometry_prior({0, 0, 0}, {0, 0, 0});
    ks.prior.mean = {cur.right, cur.forward, cur.yaw};
    REQUIRE(known.locate(ks) == PredictFailure::None);
    CHECK(px_error(known.predict(2).level, see(cur, stored(ks, 2))) < 1e-3);
  }
  SUBCASE("both at camera height: their images carry no range") {
    two({{-1.0, 7.0, 0.0}, {1.2, 6.0, 0.0}, pts[2]});
    CHECK(known.locate(ks) == PredictFailure::PointAtCameraHeight);
  }
  SUBCASE("one of the two without a depth in the map") {
    two(pts);
    ks.point[1].depth_m = 0.0;
    CHECK(known.locate(ks) == PredictFailure::NoDepth);
    ks.seen[1] = false;
    CHECK(known.locate(ks) == PredictFailure::TooFewPoints);
  }
  SUBCASE("a wrong track: two cannot outvote it, so it is refused") {
    two(pts);
    ks.level[1].x += 20.0 / kF;
    CHECK(known.locate(ks) == PredictFailure::Inconsistent);
  }
  SUBCASE("ours without the map: two points over too short a baseline") {
    pipeline::PlanarPredictor ours(config());
    pipeline::ViewSet vs;
    pipeline::MotionPrior sigma;
    const std::vector<Pose> views{{0, 0, 0}, {-0.91, 0, 0.02}, {-0.8, 1.5, -0.03}};
    fill(vs, views, 2, {pts[0], pts[1]}, nullptr, 0.0, &sigma);
    REQUIRE(ours.solve(vs) == PredictFailure::None);
    CHECK(px_error(ours.predict(2, 1).level, see(views[2], pts[1])) < 1e-4);
    fill(vs, {{0, 0, 0}, {0.002, 0, 0.01}, {0.001, 0.002, -0.01}}, 2, {pts[0], pts[1]}, nullptr, 0.0, &sigma);
    CHECK(ours.solve(vs) == PredictFailure::BaselineTooShort);
  }
}

TEST_CASE("predictor: from two markers (or one and the odometry) the 1-sigma covers about 68% of the errors") {
  std::mt19937 rng(32);
  std::normal_distribution<double> unit(0.0, 1.0);
  pipeline::KeyScenePredictor known(config(0.5));
  pipeline::KnownScene ks;
  for (int seen : {2, 1}) {
    int n = 0, in_x = 0, in_y = 0, refused = 0;
    double err = 0, sigma = 0;
    for (int trial = 0; trial < 500; ++trial) {
      const auto pts = scene(rng, 5);
      const Pose cur{0.3 * unit(rng), 1.5 + 0.5 * unit(rng), 0.1 * unit(rng)};
      known_map(ks, pts, &rng);
      for (int i = 0; i < seen; ++i) ks.observe(i, noisy(see(cur, pts[static_cast<std::size_t>(i)]), rng, 0.5));
      if (seen == 1) {
        // The odometry's word, off by its own sigma.
        ks.prior = pipeline::odometry_prior({0, 0, 0}, {0, 0, 0});
        ks.prior.sigma_right_m = ks.prior.sigma_forward_m = 0.03;
        ks.prior.sigma_yaw_rad = 0.01;
        ks.prior.mean = {cur.right + 0.03 * unit(rng), cur.forward + 0.03 * unit(rng), cur.yaw + 0.01 * unit(rng)};
      }
      if (known.locate(ks) != PredictFailure::None) {
        ++refused;
        continue;
      }
      for (int i = seen; i < 5; ++i) {
        const auto p = known.predict(i);
        if (!p.ok()) continue;
        const cv::Point2d truth = see(cur, pts[static_cast<std::size_t>(i)]);
        const double ex = kF * std::abs(p.level.x - truth.x), ey = kF * std::abs(p.level.y - truth.y);
        in_x += ex <= p.sigma_axis_px(0, kF) ? 1 : 0;
        in_y += ey <= p.sigma_axis_px(1, kF) ? 1 : 0;
        err += std::hypot(ex, ey);
        sigma += p.sigma_px(kF, kF);
        ++n;
      }
    }
    MESSAGE(seen << (seen == 1 ? std::string(" marker and odometry") : std::string(" markers")) << ": coverage x " << double(in_x) / n << ", y "
                 << double(in_y) / n << ", mean error " << err / n << " px, mean 1-sigma " << sigma / n << " px, "
                 << refused << " of 500 refused");
    CHECK(refused < 50);  // two markers close together leave the yaw free
    CHECK(n >= 1400);
    CHECK(double(in_x) / n == doctest::Approx(0.68).epsilon(0.15));
    CHECK(double(in_y) / n == doctest::Approx(0.68).epsilon(0.15));
  }
}
