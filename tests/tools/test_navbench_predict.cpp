// navbench predict --points FILE, run as a script would: a hand-made scene of
// three views (the camera level, pixels undistorted), odometry on two of
// them; predictions in query order land where the geometry says, with a
// sigma, and a query that cannot be answered gives null and its reason.
#include <doctest/doctest.h>

#include <nlohmann/json.hpp>

#include <unistd.h>

#include <cmath>
#include <fstream>
#include <string>
#include <vector>

#include "test_paths.hpp"

#ifdef NAVD_HAVE_NAVBENCH
namespace {

struct Pose {
  double right, forward, yaw;  // in view 0's camera frame (CONTRACTS.md "Planar poses")
};
struct Point {
  const char* name;
  double x, z, h;  // ground position in view 0's frame, height (y down)
};

constexpr double kF = 500.0, kCx = 320.0, kCy = 240.0;

std::array<double, 2> pixel(const Pose& c, const Point& p) {
  const double dx = p.x - c.right, dz = p.z - c.forward;
  const double X = std::cos(c.yaw) * dx + std::sin(c.yaw) * dz;
  const double Z = -std::sin(c.yaw) * dx + std::cos(c.yaw) * dz;
  return {kF * X / Z + kCx, kF * p.h / Z + kCy};
}

}  // namespace

TEST_CASE("navbench predict --points: predictions in query order, null with a reason when impossible") {
  const std::vector<Point> pts{{"poster", -1.0, 7.0, 0.8}, {"door", 1.2, 6.0, -0.5}, {"sign", 0.3, 8.5, 0.6},
                               {"lamp", -0.4, 5.5, 0.9},   {"shelf", 0.8, 9.0, -0.7}};
  const std::vector<Pose> views{{0, 0, 0}, {-0.9, 0.0, 0.02}, {-0.85, 2.0, -0.04}};
  // The floor frame: view 0's camera at (2, 1) heading 90 degrees (+y), so its right is +x.
  auto floor_of = [](const Pose& p) {
    return nlohmann::json{{"x_m", 2.0 + p.right}, {"y_m", 1.0 + p.forward}, {"heading_rad", M_PI / 2 + p.yaw}};
  };
  nlohmann::json in;
  in["camera"] = {{"fx", kF}, {"fy", kF}, {"cx", kCx}, {"cy", kCy}};
  in["views"] = nlohmann::json::array();
  for (std::size_t v = 0; v < views.size(); ++v) {
    nlohmann::json view;
    view["points"] = nlohmann::json::object();
    for (const Point& p : pts) {
      if (v == 2 && std::string(p.name) == "shelf") continue;  // to be predicted
      const auto px = pixel(views[v], p);
      view["points"][p.name] = {px[0], px[1]};
    }
    if (v == 0) view["points"]["lonely"] = {100.0, 50.0};  // seen once: no structure
    if (v != 1) view["odometry"] = floor_of(views[v]);
    in["views"].push_back(view);
  }
  in["queries"] = {{{"view", 2}, {"point", "shelf"}},
                   {{"view", 2}, {"point", "lonely"}},
                   {{"view", 1}, {"point", "poster"}},
                   {{"view", 5}, {"point", "door"}},
                   {{"view", 2}, {"point", "nowhere"}}};
  const std::string path = "/tmp/navd-test-predict-" + std::to_string(getpid()) + ".json";
  std::ofstream(path) << in.dump(1);

  testutil::ChildProcess p(testutil::bin("navbench"), {"predict", "--points", path, "--json"});
  const int status = p.wait(30000);
  INFO("stdout: " << p.out() << "\nstderr: " << p.err());
  REQUIRE(status == 0);
  const nlohmann::json j = nlohmann::json::parse(p.out(), nullptr, false);
  REQUIRE(j.is_object());
  const auto& out = j.at("predictions");
  REQUIRE(out.size() == 5);
  for (std::size_t q = 0; q < 5; ++q) {
    CHECK(out[q].at("view") == in["queries"][q]["view"]);
    CHECK(out[q].at("point") == in["queries"][q]["point"]);
  }
  const auto shelf = pixel(views[2], pts[4]);
  CHECK(out[0].at("x").get<double>() == doctest::Approx(shelf[0]).epsilon(1e-6));
  CHECK(out[0].at("y").get<double>() == doctest::Approx(shelf[1]).epsilon(1e-6));
  CHECK(out[0].at("sigma_px").get<double>() > 0.0);
  CHECK(out[0].at("sigma_px").get<double>() < 10.0);
  CHECK_FALSE(out[0].contains("reason"));

  CHECK(out[1].at("x").is_null());
  CHECK(out[1].at("y").is_null());
  CHECK(out[1].at("reason") == "too_few_views");

  // Seen in view 1: predicted from the others, not copied.
  const auto poster = pixel(views[1], pts[0]);
  CHECK(out[2].at("x").get<double>() == doctest::Approx(poster[0]).epsilon(1e-6));
  CHECK(out[2].at("y").get<double>() == doctest::Approx(poster[1]).epsilon(1e-6));

  CHECK(out[3].at("x").is_null());
  CHECK(out[3].at("reason") == "unknown_point");
  CHECK(out[4].at("reason") == "unknown_point");
  unlink(path.c_str());

  // A file that is not the contract's layout is refused with the key named.
  std::ofstream(path) << R"({"camera": {"fx": 500}, "views": [], "queries": []})";
  testutil::ChildProcess bad(testutil::bin("navbench"), {"predict", "--points", path, "--json"});
  CHECK(bad.wait(30000) == 1);
  CHECK(bad.err().find("key 'camera'") != std::string::npos);
  unlink(path.c_str());
}
#endif
