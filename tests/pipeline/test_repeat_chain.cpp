// The chained closed loop (navbench repeat --chain, as tools/demo.sh repeats):
// each repeat starts where the last came to rest, wheels and turret as they
// were, not from the route's start with the wheels along it.
#include <doctest/doctest.h>

#include <cmath>
#include <string>

#include "repeat_run.hpp"

TEST_CASE("repeat: chained, each repeat starts where the last came to rest, through l_corner's turn on the spot") {
  auto w = sim::load_world(std::string(NAVD_SOURCE_DIR) + "/tools/nomad-sim/worlds/l_corner.yaml");
  REQUIRE(w.ok());
  // l_corner's route to 1.5 m past its corner: door-a, the corner (the guide
  // turns the turret through 90 degrees there), then on up the second leg
  // with the turret turned and the wheels wherever the corner left them.
  sim::Route route = w->routes.front();
  route.name = "to-the-corner";
  route.waypoints.resize(2);
  route.waypoints.push_back({{8.8, 1.5}, std::nullopt, "north"});
  navbench::LoopConfig config;
  config.camera_hz = 7.5;
  const navbench::Taught taught = navbench::teach_route(*w, route, config);
  REQUIRE(taught.error == "");
  REQUIRE(taught.map.places.size() == 3);
  const auto runs = navbench::repeat_chain(*w, route, taught, config, 1);
  REQUIRE(runs.size() == 3);
  for (const auto& r : runs)
    MESSAGE(r.place << ": " << std::string(r.heading_only ? "reached by turning only" : r.reached ? "reached" : "NOT reached")
                    << " (" << r.reason << "), " << r.err_cm << " cm, " << r.err_deg << " deg, " << r.seconds << " s, "
                    << r.handoffs << " handoffs, off the trail at most " << r.max_off_trail_m << " m");
  CHECK(runs[0].place == "door-a");
  CHECK(runs[0].reached);
  CHECK(runs[0].err_cm <= 2.0);
  // Chained: each repeat's first frame is where the last one's robot came
  // to rest, not the route's start.
  for (std::size_t i = 1; i < runs.size(); ++i) {
    CAPTURE(i);
    REQUIRE_FALSE(runs[i - 1].path.empty());
    REQUIRE_FALSE(runs[i].path.empty());
    const cv::Point2d gap = runs[i].path.front() - runs[i - 1].path.back();
    CHECK(std::hypot(gap.x, gap.y) < 0.02);
    CHECK(runs[i].path.front().x > route.start_x + 3.5);
  }
}
