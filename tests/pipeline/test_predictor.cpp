// The planar-motion predictor: the paper's four-point method and ours are
// exact on noise-free input; every degenerate case gives its reason; the
// 1-sigma of ours covers about 68% of the errors on noisy input; odometry
// helps when points are few; across a gap the last fix carried by odometry
// is exact on noise-free odometry, its 1-sigma grows with the distance driven
// and covers about 68%, a window over the search limit is refused; and none
// of it allocates once warm.
#include <doctest/doctest.h>

#include <algorithm>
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
  for (int f = 0; f <= static_cast<int>(PredictFailure::WindowTooLarge); ++f) {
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

namespace {

// Across a gap: the view located by key scene F's markers (the fix), then
// driven by odometry alone to key scene K, none of whose markers is
// tracked. Floor frame of the teaching run; this run's odometry differs from
// it by a rigid motion.
struct Robot {
  double x, y, turret;
};
struct WorldPoint {
  double x, y, up;  // on the floor; height above the camera
};

Robot to_odometry(const Robot& r) {
  const double g = 0.7, c = std::cos(g), s = std::sin(g);
  return {c * r.x - s * r.y + 3.0, s * r.x + c * r.y - 1.5, r.turret + g};
}

pipeline::FloorPose camera_of(const Robot& r, const pipeline::CameraModel& cam) {
  return pipeline::camera_pose(r.x, r.y, r.turret, cam.mount_forward_m);
}

cv::Point2d level_from(const pipeline::FloorPose& c, const WorldPoint& p, double* depth = nullptr) {
  const double dx = p.x - c.x_m, dy = p.y - c.y_m, s = std::sin(c.heading_rad), co = std::cos(c.heading_rad);
  const double X = dx * s - dy * co, Z = dx * co + dy * s;
  if (depth) *depth = Z;
  return {X / Z, -p.up / Z};
}

// Markers ahead of a camera, as in scene(): 5-10 m, heights away from the camera's.
std::vector<WorldPoint> markers_ahead(const pipeline::FloorPose& c, std::mt19937& rng, int n) {
  std::vector<WorldPoint> out;
  for (const Point3& p : scene(rng, n)) {
    const double s = std::sin(c.heading_rad), co = std::cos(c.heading_rad);
    out.push_back({c.x_m + p.x * s + p.z * co, c.y_m - p.x * co + p.z * s, -p.h});
  }
  return out;
}

struct GapNoise {
  double pixel_px = 0.0;      // the fix's observations
  double depth_rel = 0.0;     // the map's depths, relative 1-sigma
  double per_m = 0.0;         // odometry, this run's and the taught one's
  double rad_per_m = 0.0, rad_per_rad = 0.0;
};

// The key scene's markers into the input, their map depths off by the
// noise's relative sigma (along the key scene's ray, as triangulated).
void key_scene_input(pipeline::PredictorInput& in, uint32_t key, const Robot& taught, const pipeline::FloorPose& truth,
                     const std::vector<WorldPoint>& pts, const GapNoise& noise, std::mt19937& rng) {
  std::normal_distribution<double> unit(0.0, 1.0);
  in.key_scene = key;
  in.key_sequence = 1;
  in.key_x_m = taught.x;
  in.key_y_m = taught.y;
  in.key_turret_rad = taught.turret;
  in.count = static_cast<int>(pts.size());
  for (int i = 0; i < in.count; ++i) {
    double z = 0.0;
    const cv::Point2d l = level_from(truth, pts[static_cast<std::size_t>(i)], &z);
    const double up = pts[static_cast<std::size_t>(i)].up, sz = std::max(noise.depth_rel * z, 0.01), sh = 0.005;
    const double dz = noise.depth_rel > 0 ? sz * unit(rng) : 0.0;
    in.id[i] = 100 * key + static_cast<uint32_t>(i);
    in.key_u[i] = static_cast<float>(l.x);
    in.key_v[i] = static_cast<float>(l.y);
    in.depth_known[i] = true;
    in.depth_m[i] = static_cast<float>(z + dz);
    in.height_m[i] = static_cast<float>(up + up / z * dz + (noise.depth_rel > 0 ? sh * unit(rng) : 0.0));
    in.depth_var[i] = static_cast<float>(sz * sz);
    in.height_var[i] = static_cast<float>(up * up / (z * z) * sz * sz + sh * sh);
  }
}

void odometry_input(pipeline::PredictorInput& in, const Robot& odo) {
  in.odometry_known = true;
  in.odo_x_m = odo.x;
  in.odo_y_m = odo.y;
  in.odo_turret_rad = odo.turret;
}

struct GapResult {
  pipeline::MarkerPredictions out;
  std::vector<WorldPoint> k_pts;
  pipeline::FloorPose now;  // the true camera at K
  double driven_m = 0.0;
};

// One gap: the fix near F from its six markers, the odometry along the gap
// (out sideways by `wiggle_m` and back, to drive further to the same end),
// then K's markers predicted. With noise, the fix's observations, both
// scenes' depths, this run's odometry and K's taught pose are off by it.
GapResult gap(const pipeline::CameraModel& cam, pipeline::KeyScenePredictor& predictor, pipeline::KnownScene& scratch,
              pipeline::LastFix& fix, std::mt19937& rng, const GapNoise& noise, double wiggle_m = 0.0) {
  std::normal_distribution<double> unit(0.0, 1.0);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const Robot f{0.0, 0.0, 0.0};
  const Robot k{2.5 + 0.5 * u(rng), 0.3 * u(rng), 0.15 * u(rng)};
  const Robot at_fix{f.x - 0.1 + 0.05 * u(rng), f.y + 0.08 * u(rng), f.turret + 0.03 * u(rng)};
  const Robot end{k.x - 0.15 + 0.05 * u(rng), k.y + 0.08 * u(rng), k.turret + 0.03 * u(rng)};
  const auto f_pts = markers_ahead(camera_of(f, cam), rng, 6);
  GapResult r;
  r.k_pts = markers_ahead(camera_of(k, cam), rng, 8);
  r.now = camera_of(end, cam);

  pipeline::PredictorInput in;
  key_scene_input(in, 1, f, camera_of(f, cam), f_pts, noise, rng);
  for (int i = 0; i < in.count; ++i) {
    const cv::Point2d l = level_from(camera_of(at_fix, cam), f_pts[static_cast<std::size_t>(i)]);
    const cv::Point2d seen = noise.pixel_px > 0 ? noisy(l, rng, noise.pixel_px) : l;
    in.seen[i] = true;
    in.u[i] = static_cast<float>(seen.x);
    in.v[i] = static_cast<float>(seen.y);
  }
  odometry_input(in, to_odometry(at_fix));
  pipeline::predict_markers(in, cam, predictor, scratch, fix, r.out);
  REQUIRE(r.out.failure == 0);
  REQUIRE_FALSE(r.out.by_odometry);

  // The gap: key scene 0, odometry only. This run's odometry error grows
  // with the distance driven.
  const Robot mid{0.5 * (at_fix.x + end.x), 0.5 * (at_fix.y + end.y) + wiggle_m / 2, 0.5 * (at_fix.turret + end.turret)};
  const Robot back{0.5 * (at_fix.x + end.x), 0.5 * (at_fix.y + end.y), mid.turret};
  r.driven_m = std::hypot(mid.x - at_fix.x, mid.y - at_fix.y) + wiggle_m / 2 + std::hypot(end.x - back.x, end.y - back.y);
  const double turned = std::abs(end.turret - at_fix.turret);
  Robot odo_end = to_odometry(end);
  odo_end.x += noise.per_m * r.driven_m * unit(rng);
  odo_end.y += noise.per_m * r.driven_m * unit(rng);
  odo_end.turret += std::hypot(noise.rad_per_m * r.driven_m, noise.rad_per_rad * turned) * unit(rng);
  for (const Robot& p : {mid, back}) {
    pipeline::PredictorInput g;
    odometry_input(g, to_odometry(p));
    pipeline::predict_markers(g, cam, predictor, scratch, fix, r.out);
    REQUIRE(r.out.count == 0);
  }
  // K's taught pose is off by the teaching run's odometry error from F.
  const double chord = std::hypot(k.x - f.x, k.y - f.y);
  const Robot k_taught{k.x + noise.per_m * chord * unit(rng), k.y + noise.per_m * chord * unit(rng),
                       k.turret + std::hypot(noise.rad_per_m * chord, noise.rad_per_rad * std::abs(k.turret - f.turret)) * unit(rng)};
  key_scene_input(in, 2, k_taught, camera_of(k, cam), r.k_pts, noise, rng);
  for (int i = 0; i < in.count; ++i) in.seen[i] = false;
  odometry_input(in, odo_end);
  pipeline::predict_markers(in, cam, predictor, scratch, fix, r.out);
  return r;
}

pipeline::CameraModel undistorted() {
  pipeline::CameraModel cam;
  cam.dist = cv::Vec<double, 5>(0, 0, 0, 0, 0);
  return cam;
}

pipeline::PredictorConfig gap_config(const GapNoise& noise) {
  pipeline::PredictorConfig c = config(0.5);
  c.odometry_sigma_per_m = noise.per_m;
  c.odometry_rad_per_m = noise.rad_per_m;
  c.odometry_rad_per_rad = noise.rad_per_rad;
  return c;
}

}  // namespace

TEST_CASE("predictor: across a gap, the last fix carried by noise-free odometry predicts every marker exactly") {
  const auto cam = undistorted();
  std::mt19937 rng(41);
  pipeline::KeyScenePredictor predictor(config(0.5));  // the default odometry noise
  pipeline::KnownScene scratch;
  double worst = 0.0;
  int n = 0;
  for (int trial = 0; trial < 30; ++trial) {
    pipeline::LastFix fix;
    const GapResult r = gap(cam, predictor, scratch, fix, rng, {});
    REQUIRE_MESSAGE(r.out.failure == 0, pipeline::describe(static_cast<PredictFailure>(r.out.failure)));
    CHECK(r.out.by_odometry);
    CHECK(r.out.used_points == 0);
    CHECK(r.out.key_scene == 2);
    for (int i = 0; i < r.out.count; ++i) {
      const auto truth = cam.pixel_from_level(level_from(r.now, r.k_pts[r.out.id[i] - 200]));
      REQUIRE(truth);
      worst = std::max(worst, std::hypot(r.out.x[i] - truth->x, r.out.y[i] - truth->y));
      ++n;
    }
  }
  MESSAGE(n << " markers predicted from odometry alone, worst error " << worst << " px");
  CHECK(n >= 30 * 6);
  CHECK(worst < 2e-3);

  SUBCASE("nothing without a fix, from another sequence's fix, or once the odometry was missing") {
    pipeline::LastFix fix;
    pipeline::MarkerPredictions out;
    pipeline::PredictorInput in;
    key_scene_input(in, 2, {2.5, 0.0, 0.0}, camera_of({2.5, 0.0, 0.0}, cam), markers_ahead(camera_of({2.5, 0.0, 0.0}, cam), rng, 4),
                    {}, rng);
    odometry_input(in, to_odometry({2.4, 0.0, 0.0}));
    pipeline::predict_markers(in, cam, predictor, scratch, fix, out);
    CHECK(out.failure == static_cast<uint8_t>(PredictFailure::TooFewPoints));
    CHECK(out.count == 0);
    gap(cam, predictor, scratch, fix, rng, {});
    REQUIRE(fix.valid);
    in.key_sequence = 2;
    pipeline::predict_markers(in, cam, predictor, scratch, fix, out);
    CHECK(out.count == 0);
    in.key_sequence = 1;
    pipeline::predict_markers(in, cam, predictor, scratch, fix, out);
    CHECK(out.count > 0);
    pipeline::PredictorInput idle;  // not repeating: no odometry
    pipeline::predict_markers(idle, cam, predictor, scratch, fix, out);
    pipeline::predict_markers(in, cam, predictor, scratch, fix, out);
    CHECK(out.count == 0);
    CHECK_FALSE(fix.valid);
  }
}

TEST_CASE("predictor: across a gap, the carried 1-sigma grows with the distance driven since the fix") {
  const auto cam = undistorted();
  pipeline::KeyScenePredictor predictor(config(0.5));  // the default odometry noise
  pipeline::KnownScene scratch;
  double first_sigma = 0.0, last_sigma = 0.0, last_driven = 0.0;
  for (double wiggle : {0.0, 0.5, 1.0, 2.0}) {
    std::mt19937 rng(42);  // the same gap each time, driven further
    pipeline::LastFix fix;
    const GapResult r = gap(cam, predictor, scratch, fix, rng, {}, wiggle);
    REQUIRE(r.out.failure == 0);
    REQUIRE(r.out.count > 0);
    double sigma = 0.0, worst = 0.0;
    for (int i = 0; i < r.out.count; ++i) {
      sigma += r.out.sigma_px[i] / r.out.count;
      const auto truth = cam.pixel_from_level(level_from(r.now, r.k_pts[r.out.id[i] - 200]));
      worst = std::max(worst, std::hypot(r.out.x[i] - truth->x, r.out.y[i] - truth->y));
    }
    MESSAGE("driven " << r.driven_m << " m since the fix: mean 1-sigma " << sigma << " px");
    CHECK(fix.driven_m == doctest::Approx(r.driven_m));
    CHECK(r.driven_m > last_driven);
    CHECK(sigma > last_sigma);
    CHECK(worst < 2e-3);  // the same end, still exact
    if (first_sigma == 0.0) first_sigma = sigma;
    last_sigma = sigma;
    last_driven = r.driven_m;
  }
  CHECK(last_sigma > 1.15 * first_sigma);  // 1.27 m further: the windows a fifth wider
}

TEST_CASE("predictor: across a gap, the carried 1-sigma covers about 68% of the errors on noisy odometry") {
  const auto cam = undistorted();
  const GapNoise noise{0.5, 0.05, 0.01, 0.002, 0.005};
  pipeline::KeyScenePredictor predictor(gap_config(noise));
  pipeline::KnownScene scratch;
  std::mt19937 rng(43);
  const double f = cam.focal_px();
  int n = 0, in_x = 0, in_y = 0, in_window = 0, refused = 0, trials = 0;
  double err = 0.0, sigma = 0.0;
  for (int trial = 0; trial < 400; ++trial) {
    pipeline::LastFix fix;
    const GapResult r = gap(cam, predictor, scratch, fix, rng, noise);
    ++trials;
    refused += r.out.refused_wide;
    if (r.out.failure != 0) continue;
    REQUIRE(r.out.by_odometry);
    for (int i = 0; i < r.out.count; ++i) {
      const int point = static_cast<int>(r.out.id[i]) - 200;
      const auto p = predictor.predict(point);  // the per-axis covariance behind the published radius
      REQUIRE(p.ok());
      const cv::Point2d truth = level_from(r.now, r.k_pts[static_cast<std::size_t>(point)]);
      const double ex = f * std::abs(p.level.x - truth.x), ey = f * std::abs(p.level.y - truth.y);
      in_x += ex <= p.sigma_axis_px(0, f) ? 1 : 0;
      in_y += ey <= p.sigma_axis_px(1, f) ? 1 : 0;
      const auto px = cam.pixel_from_level(truth);
      in_window += std::hypot(r.out.x[i] - px->x, r.out.y[i] - px->y) <= 3.0 * r.out.sigma_px[i] ? 1 : 0;
      err += std::hypot(ex, ey);
      sigma += r.out.sigma_px[i];
      ++n;
    }
  }
  MESSAGE("carried by odometry: coverage x " << double(in_x) / n << ", y " << double(in_y) / n << ", within the 3-sigma window "
                                             << double(in_window) / n << "; mean error " << err / n << " px, mean 1-sigma "
                                             << sigma / n << " px; " << n << " published, " << refused << " refused as too wide");
  CHECK(n >= 1500);
  CHECK(double(in_x) / n == doctest::Approx(0.68).epsilon(0.15));
  CHECK(double(in_y) / n == doctest::Approx(0.68).epsilon(0.15));
  CHECK(double(in_window) / n > 0.97);
}

TEST_CASE("predictor: across a gap, a window over the search limit is refused with its reason") {
  const auto cam = undistorted();
  pipeline::KnownScene scratch;
  std::mt19937 rng(44);
  SUBCASE("within the limit at the default noise") {
    pipeline::KeyScenePredictor predictor(config(0.5));  // the default odometry noise
    pipeline::LastFix fix;
    const GapResult r = gap(cam, predictor, scratch, fix, rng, {});
    CHECK(r.out.failure == 0);
    CHECK(r.out.count == 8);
    CHECK(r.out.refused_wide == 0);
  }
  SUBCASE("odometry ten times worse: every window too wide") {
    pipeline::KeyScenePredictor predictor(gap_config({0.0, 0.0, 0.1, 0.02, 0.05}));
    pipeline::LastFix fix;
    const GapResult r = gap(cam, predictor, scratch, fix, rng, {});
    CHECK(r.out.failure == static_cast<uint8_t>(PredictFailure::WindowTooLarge));
    CHECK(r.out.count == 0);
    CHECK(r.out.refused_wide == 8);
    CHECK(std::string(pipeline::failure_name(PredictFailure::WindowTooLarge)) == "window_too_large");
    CHECK(std::string(pipeline::describe(PredictFailure::WindowTooLarge)).find("search limit") != std::string::npos);
  }
  SUBCASE("a limit between the markers' windows: the narrow ones are published") {
    pipeline::PredictorConfig c = config(0.5);
    pipeline::KeyScenePredictor wide(c);
    pipeline::LastFix fix;
    std::mt19937 same(45);
    const GapResult all = gap(cam, wide, scratch, fix, same, {});
    REQUIRE(all.out.count == 8);
    std::vector<float> sigmas(all.out.sigma_px, all.out.sigma_px + 8);
    std::sort(sigmas.begin(), sigmas.end());
    c.max_window_px = 3.0 * 0.5 * (sigmas[3] + sigmas[4]);
    pipeline::KeyScenePredictor narrow(c);
    fix = {};
    std::mt19937 again(45);
    const GapResult some = gap(cam, narrow, scratch, fix, again, {});
    CHECK(some.out.failure == 0);
    CHECK(some.out.count == 4);
    CHECK(some.out.refused_wide == 4);
    for (int i = 0; i < some.out.count; ++i) CHECK(3.0 * some.out.sigma_px[i] <= c.max_window_px);
  }
}

TEST_CASE("predictor: carrying the fix across a gap allocates nothing once warm") {
  if (!testutil::alloc_counting_available()) return;
  const auto cam = undistorted();
  const GapNoise noise{0.5, 0.05, 0.01, 0.002, 0.005};
  pipeline::KeyScenePredictor predictor(gap_config(noise));
  pipeline::KnownScene scratch;
  std::mt19937 rng(46);
  // The inputs of two gaps, made before counting.
  std::vector<pipeline::PredictorInput> inputs;
  {
    pipeline::LastFix fix;
    pipeline::MarkerPredictions out;
    for (int g = 0; g < 2; ++g) {
      pipeline::PredictorInput in;
      const auto f_pts = markers_ahead(camera_of({0, 0, 0}, cam), rng, 6);
      key_scene_input(in, 1, {0, 0, 0}, camera_of({0, 0, 0}, cam), f_pts, noise, rng);
      for (int i = 0; i < in.count; ++i) {
        const cv::Point2d l = level_from(camera_of({-0.1, 0.02, 0.01}, cam), f_pts[static_cast<std::size_t>(i)]);
        in.seen[i] = true;
        in.u[i] = static_cast<float>(l.x);
        in.v[i] = static_cast<float>(l.y);
      }
      odometry_input(in, to_odometry({-0.1, 0.02, 0.01}));
      inputs.push_back(in);
      pipeline::PredictorInput mid;
      odometry_input(mid, to_odometry({1.2, 0.1, 0.05}));
      inputs.push_back(mid);
      key_scene_input(in, 2, {2.5, 0.1, 0.05}, camera_of({2.5, 0.1, 0.05}, cam),
                      markers_ahead(camera_of({2.5, 0.1, 0.05}, cam), rng, 8), noise, rng);
      for (int i = 0; i < in.count; ++i) in.seen[i] = false;
      odometry_input(in, to_odometry({2.35, 0.12, 0.06}));
      inputs.push_back(in);
    }
    for (const auto& in : inputs) pipeline::predict_markers(in, cam, predictor, scratch, fix, out);  // warm
    REQUIRE(out.by_odometry);
    REQUIRE(out.count > 0);
  }
  pipeline::LastFix fix;
  pipeline::MarkerPredictions out;
  int published = 0;
  testutil::CountAllocations count;
  for (int round = 0; round < 3; ++round)
    for (const auto& in : inputs) {
      pipeline::predict_markers(in, cam, predictor, scratch, fix, out);
      published += out.by_odometry ? out.count : 0;
    }
  CHECK(count.count() == 0);
  CHECK(published > 0);
}
