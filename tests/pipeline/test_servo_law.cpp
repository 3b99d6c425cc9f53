// Servo law: every sign of the interaction matrix and of the synchro-drive
// mapping, conditioning, and convergence from offsets on a synthetic scene
// (points projected geometrically, a kinematic Nomad with the driver's rate
// and acceleration limits; no rendering).
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <functional>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "pipeline/repeater.hpp"
#include "pipeline/servo_law.hpp"

namespace {

using pipeline::ServoPoint;

constexpr double kD = 0.12;  // mount_forward_m

struct Robot {
  double x = 0, y = 0, steer = 0, turret = 0;
  double v = 0, w_steer = 0, w_turret = 0;  // current rates (slewed)
};

struct Pt3 {
  double x, y, h;  // world floor position; height above the camera
};

struct Cam {
  double cx, cy, th;
};
Cam camera_of(const Robot& r) { return {r.x + kD * std::cos(r.turret), r.y + kD * std::sin(r.turret), r.turret}; }

// Level-normalised image of a point and its depth.
bool project(const Cam& c, const Pt3& p, double& x, double& y, double& z) {
  const double dx = p.x - c.cx, dy = p.y - c.cy;
  z = dx * std::cos(c.th) + dy * std::sin(c.th);
  const double X = dx * std::sin(c.th) - dy * std::cos(c.th);
  if (z < 0.3) return false;
  x = X / z;
  y = -p.h / z;
  return std::abs(x) < 0.62 && std::abs(y) < 0.47;  // inside a 640x480 view at f = 520
}

std::vector<Pt3> spread_scene() {
  std::vector<Pt3> pts;
  for (int i = 0; i < 12; ++i) {
    const double depth = 2.0 + 0.45 * i;
    const double side = -1.6 + 0.29 * ((i * 5) % 12);
    const double h = -0.7 + 0.13 * ((i * 7) % 11);
    pts.push_back({depth, side, h});
  }
  return pts;
}

struct Goal {
  std::vector<double> x, y, z;
};
Goal goal_of(const Robot& target, const std::vector<Pt3>& pts) {
  Goal g;
  const Cam c = camera_of(target);
  for (const auto& p : pts) {
    double x = 0, y = 0, z = 0;
    project(c, p, x, y, z);
    g.x.push_back(x), g.y.push_back(y), g.z.push_back(z);
  }
  return g;
}

// `depth_m` > 0 gives the law that depth for every point instead of the
// truth (the map's default for markers it never saw move while teaching).
std::vector<ServoPoint> view(const Robot& r, const std::vector<Pt3>& pts, const Goal& g, double depth_m = 0.0) {
  std::vector<ServoPoint> out;
  const Cam c = camera_of(r);
  for (std::size_t i = 0; i < pts.size(); ++i) {
    double x, y, z;
    if (!project(c, pts[i], x, y, z)) continue;
    out.push_back({x, y, g.x[i], g.y[i], depth_m > 0 ? depth_m : g.z[i], 1.0, static_cast<std::uint32_t>(i), !(depth_m > 0)});
  }
  return out;
}

double slew(double current, double target, double accel, double dt) {
  return current + std::clamp(target - current, -accel * dt, accel * dt);
}

void drive(Robot& r, const pipeline::VelocityCommand& c, const fio::DriverConfig& lim, double dt) {
  const double v = c.hold ? 0.0 : c.trans_mps, ws = c.hold ? 0.0 : c.steer_radps, wt = c.hold ? 0.0 : c.turret_radps;
  r.v = slew(r.v, std::clamp(v, -lim.max_trans_mps, lim.max_trans_mps), lim.max_trans_accel, dt);
  r.w_steer = slew(r.w_steer, std::clamp(ws, -lim.max_steer_radps, lim.max_steer_radps), lim.max_steer_accel, dt);
  r.w_turret = slew(r.w_turret, std::clamp(wt, -lim.max_turret_radps, lim.max_turret_radps), lim.max_turret_accel, dt);
  r.x += r.v * std::cos(r.steer) * dt;
  r.y += r.v * std::sin(r.steer) * dt;
  r.steer += r.w_steer * dt;
  r.turret += r.w_turret * dt;
}

struct Run {
  bool reached = false;
  bool turned_only = false;  // ServoOutput::turned_only when it ended
  double err_m = 1e9, err_deg = 1e9, seconds = 0;
  double max_base_m = 0;       // farthest the base went from where it started
  double max_turret_radps = 0;  // fastest turret rate commanded
  std::size_t fewest_points = 1000;
};

Run servo_to(Robot r, const Robot& target, const std::vector<Pt3>& pts, double max_s = 90.0,
             double speed_bound = 0.3, double depth_m = 0.0,
             pipeline::TaughtMotion motion = pipeline::TaughtMotion::travel,
             const pipeline::ServoLawConfig& config = {}, double tolerance_px = 0.0, bool odometry = false,
             const std::function<void(double t, std::vector<ServoPoint>&)>& seen = {}) {
  pipeline::ServoLaw law(config);
  const Goal g = goal_of(target, pts);
  const double dt = 1.0 / 15.0;
  const Robot start = r;
  Run run;
  for (double t = 0; t < max_s; t += dt) {
    auto pv = view(r, pts, g, depth_m);
    if (seen) seen(t, pv);  // what the trackers make of the view
    run.fewest_points = std::min(run.fewest_points, pv.size());
    // The odometry, when given, is exact: the base's distance from the
    // target's spot.
    const double spot_off = odometry ? std::hypot(r.x - target.x, r.y - target.y) : -1.0;
    const auto out = law.step(pv, {r.steer, r.turret}, true, speed_bound, tolerance_px, motion, spot_off);
    run.turned_only = out.turned_only;
    if (out.reached) {
      run.reached = true;
      run.seconds = t;
      break;
    }
    run.max_turret_radps = std::max(run.max_turret_radps, std::abs(out.command.turret_radps));
    drive(r, out.command, law.config().limits, dt);
    run.max_base_m = std::max(run.max_base_m, std::hypot(r.x - start.x, r.y - start.y));
  }
  const Cam a = camera_of(r), b = camera_of(target);
  run.err_m = std::hypot(a.cx - b.cx, a.cy - b.cy);
  run.err_deg = std::abs(std::remainder(a.th - b.th, 2 * std::numbers::pi)) * 180.0 / std::numbers::pi;
  return run;
}

// Just after a corner: the target heads north with the scene turned with
// it; the robot stands 4 cm right of the taught spot, its turret `short_deg`
// short of the target's heading and its wheels still pointing the way it
// came (east).
struct Corner {
  Robot target, start;
  std::vector<Pt3> north;
};
Corner corner_start(double short_deg) {
  const double deg = std::numbers::pi / 180.0;
  Corner c;
  c.target.turret = c.target.steer = 90 * deg;
  for (const auto& p : spread_scene()) c.north.push_back({-p.y, p.x, p.h});
  c.start = c.target;
  c.start.turret -= short_deg * deg;
  c.start.x += 0.04;
  c.start.steer = 0.0;
  return c;
}

}  // namespace

TEST_CASE("servo law: the camera velocity has the sign of every offset") {
  const auto pts = spread_scene();
  const Robot target;
  const Goal g = goal_of(target, pts);
  pipeline::ServoLawConfig cfg;
  auto solve = [&](Robot r) { return pipeline::solve_camera_velocity(view(r, pts, g), cfg); };

  Robot right = target;  // the camera is to the right of the goal (floor -y for heading 0)
  right.y = -0.1;
  auto s = solve(right);
  REQUIRE(s.ok);
  CHECK(s.camera.v_x < 0);  // so it moves left
  CHECK(std::abs(s.camera.v_x) > 5 * std::abs(s.camera.v_z));

  Robot ahead = target;  // closer to the scene than the goal
  ahead.x = 0.2;
  s = solve(ahead);
  REQUIRE(s.ok);
  CHECK(s.camera.v_z < 0);  // backs off
  CHECK(std::abs(s.camera.v_z) > 5 * std::abs(s.camera.v_x));

  Robot behind = target;
  behind.x = -0.2;
  CHECK(solve(behind).camera.v_z > 0);

  Robot left_turned = target;  // turret turned left (counter-clockwise) by 3 degrees
  left_turned.turret = 3.0 * std::numbers::pi / 180.0;
  left_turned.x = -kD * (std::cos(left_turned.turret) - 1);  // same camera centre
  left_turned.y = -kD * std::sin(left_turned.turret);
  s = solve(left_turned);
  REQUIRE(s.ok);
  CHECK(s.camera.omega_y > 0);  // about +y (down) is a turn to the right
  CHECK(std::abs(s.camera.v_x) < 0.2 * std::abs(s.camera.omega_y));

  CHECK(solve(target).rms_px < 1e-9);
}

TEST_CASE("servo law: camera velocity to Nomad commands, and back") {
  pipeline::ServoLawConfig cfg;
  const pipeline::DriveAngles straight{0.0, 0.0};
  // Forward: drive forward, wheels stay.
  auto c = pipeline::to_nomad({0.0, 0.1, 0.0}, straight, 1.0, 1.0, cfg);
  CHECK(c.trans_mps == doctest::Approx(0.1));
  CHECK(c.steer_radps == doctest::Approx(0.0));
  CHECK_FALSE(c.hold);
  // Backward: back up rather than swing the wheels round.
  c = pipeline::to_nomad({0.0, -0.1, 0.0}, straight, 1.0, 1.0, cfg);
  CHECK(c.trans_mps == doctest::Approx(-0.1));
  CHECK(c.steer_radps == doctest::Approx(0.0));
  // Right, wheels straight: no translation yet, steer clockwise (negative).
  c = pipeline::to_nomad({0.1, 0.0, 0.0}, straight, 1.0, 1.0, cfg);
  CHECK(std::abs(c.trans_mps) < 1e-9);
  CHECK(c.steer_radps < 0);
  // Right, wheels already at -80 degrees: drive forward along them.
  const double deg = std::numbers::pi / 180.0;
  c = pipeline::to_nomad({0.1, 0.0, 0.0}, {-80 * deg, 0.0}, 1.0, 1.0, cfg);
  CHECK(c.trans_mps > 0.05);
  CHECK(c.steer_radps < 0);  // the last 10 degrees
  // Right, wheels at +80 degrees: back up along them (+-90 degree choice).
  c = pipeline::to_nomad({0.1, 0.0, 0.0}, {80 * deg, 0.0}, 1.0, 1.0, cfg);
  CHECK(c.trans_mps < -0.05);
  CHECK(c.steer_radps > 0);
  // Yaw: omega_y > 0 (turn right) is a clockwise turret; the camera centre
  // swings with it and the wheels make up the sideways d*omega.
  c = pipeline::to_nomad({0.0, 0.0, 0.2}, {-90 * deg, 0.0}, 1.0, 1.0, cfg);
  CHECK(c.turret_radps == doctest::Approx(-0.2));
  const auto back = pipeline::camera_velocity(c.trans_mps, c.turret_radps, {-90 * deg, 0.0}, cfg.mount_forward_m);
  CHECK(back.v_x == doctest::Approx(0.0).epsilon(1e-9));
  CHECK(back.omega_y == doctest::Approx(0.2));
  // Turret turned: the camera's forward is the turret's direction.
  c = pipeline::to_nomad({0.0, 0.1, 0.0}, {30 * deg, 30 * deg}, 1.0, 1.0, cfg);
  CHECK(c.trans_mps == doctest::Approx(0.1));
  // Limits: the whole velocity scaled together, the speed bound respected.
  c = pipeline::to_nomad({0.12, 2.0, 1.0}, straight, 0.25, 10.0, cfg);
  CHECK(c.trans_mps == doctest::Approx(0.25));
  CHECK(c.turret_radps == doctest::Approx(-0.125));
  c = pipeline::to_nomad({0.48, 2.0, 4.0}, straight, 10.0, 10.0, cfg);
  CHECK(std::abs(c.turret_radps) == doctest::Approx(cfg.limits.max_turret_radps));
  CHECK(c.trans_mps == doctest::Approx(0.5 * cfg.limits.max_turret_radps));
  CHECK(std::abs(c.steer_radps) <= cfg.limits.max_steer_radps);
}

TEST_CASE("servo law: markers all at one depth are flagged ill-conditioned") {
  std::vector<Pt3> flat, deep = spread_scene();
  for (int i = 0; i < 8; ++i) flat.push_back({4.0, -1.2 + 0.35 * i, -0.6 + 0.17 * ((i * 3) % 8)});
  const Robot target;
  Robot off = target;
  off.y = 0.05;
  pipeline::ServoLawConfig cfg;
  const auto f = pipeline::solve_camera_velocity(view(off, flat, goal_of(target, flat)), cfg);
  const auto d = pipeline::solve_camera_velocity(view(off, deep, goal_of(target, deep)), cfg);
  REQUIRE(f.ok);
  REQUIRE(d.ok);
  MESSAGE("condition: one depth " << f.condition << ", spread " << d.condition);
  CHECK(f.ill_conditioned);
  CHECK_FALSE(d.ill_conditioned);
  CHECK(f.condition > 3 * d.condition);
  // Too few points to constrain three degrees of freedom: refused, never wild.
  std::vector<ServoPoint> one{{0.1, 0.1, 0.0, 0.0, 3.0, 1.0}};
  const auto s = pipeline::solve_camera_velocity(one, cfg);
  CHECK_FALSE(s.ok);
  pipeline::ServoLaw law;
  CHECK(law.step(one, {}, true, 0.3).command.hold);
}

TEST_CASE("servo law: markers all at one depth, their depths true: converges, and is reached only within 2 cm and 0.5 degrees") {
  // Damped (side_damping, for turns on the spot), the law on a set with
  // true depths on one wall stalled 7.8 cm beside its goal, and declared it
  // reached 4.9 cm off from a 5 cm start. Undamped it converges.
  std::vector<Pt3> wall;
  for (int i = 0; i < 8; ++i) wall.push_back({4.0, -1.2 + 0.35 * i, -0.6 + 0.17 * ((i * 3) % 8)});
  const Robot target;
  for (const double side : {0.05, 0.08, -0.08}) {
    CAPTURE(side);
    Robot start = target;
    start.y = side;
    const Run run = servo_to(start, target, wall, 90.0);
    MESSAGE("one depth, " << side * 100 << " cm sideways: " << std::string(run.reached ? "reached" : "NOT reached") << " at "
                          << run.err_m * 100 << " cm, " << run.err_deg << " deg in " << run.seconds << " s");
    CHECK(run.reached);
    CHECK(run.err_m < 0.02);
    CHECK(run.err_deg < 0.5);
  }
}

TEST_CASE("servo law: converges to 2 cm and 0.5 degrees from sideways, forward, backward and yaw offsets") {
  const auto pts = spread_scene();
  const Robot target;
  const double deg = std::numbers::pi / 180.0;
  struct Offset {
    const char* what;
    double x, y, turret;
  };
  for (const Offset o : {Offset{"left 0.2 m", 0.0, 0.2, 0.0}, Offset{"right 0.2 m", 0.0, -0.2, 0.0},
                         Offset{"forward 0.3 m", 0.3, 0.0, 0.0}, Offset{"backward 0.4 m", -0.4, 0.0, 0.0},
                         Offset{"yaw +5 deg", 0.0, 0.0, 5 * deg}, Offset{"yaw -5 deg", 0.0, 0.0, -5 * deg},
                         Offset{"all at once", -0.3, 0.15, -5 * deg}}) {
    const std::string what = o.what;
    CAPTURE(what);
    Robot start = target;
    start.x = o.x, start.y = o.y, start.turret = o.turret;
    const Run run = servo_to(start, target, pts);
    MESSAGE(what << ": " << run.err_m * 100 << " cm, " << run.err_deg << " deg in " << run.seconds << " s");
    CHECK(run.reached);
    CHECK(run.err_m < 0.02);
    CHECK(run.err_deg < 0.5);
  }
}

TEST_CASE("servo law: with three points, one locked 25 px off does not steer the robot") {
  // Three of the scene's points at well-separated depths and sides; the
  // camera 6 cm right of the goal. The third point's tracker sits 25 px to
  // the right of where it should be: without reweighting the fit takes it as
  // a turn and drives the wrong way sideways (the corridor's wall).
  const std::vector<Pt3> pts{{2.0, 0.8, 0.4}, {3.5, -1.0, -0.3}, {5.0, 0.3, 0.6}};
  const Robot target;
  const Goal g = goal_of(target, pts);
  Robot right = target;
  right.y = -0.06;
  auto pv = view(right, pts, g);
  REQUIRE(pv.size() == 3);
  pipeline::ServoLawConfig cfg;
  const auto clean = pipeline::solve_camera_velocity(pv, cfg);
  REQUIRE(clean.ok);
  REQUIRE(clean.camera.v_x < 0);
  pv[2].x += 25.0 / cfg.focal_px;
  pipeline::ServoLawConfig plain = cfg;
  plain.robust_iterations = 1;
  const auto naive = pipeline::solve_camera_velocity(pv, plain);
  const auto robust = pipeline::solve_camera_velocity(pv, cfg);
  REQUIRE(robust.ok);
  CHECK(robust.outliers == 1);
  CHECK(robust.camera.v_x < 0);
  // Near the clean answer (two points' fit is not three's, to first order),
  // and far nearer than the plain fit.
  CAPTURE(clean.camera.v_x);
  CAPTURE(naive.camera.v_x);
  CAPTURE(robust.camera.v_x);
  CHECK(std::abs(robust.camera.v_x - clean.camera.v_x) < 0.25 * std::abs(clean.camera.v_x));
  CHECK(std::abs(naive.camera.v_x - clean.camera.v_x) > 3.0 * std::abs(robust.camera.v_x - clean.camera.v_x));
  // Three consistent points are all kept.
  CHECK(clean.outliers == 0);
}

TEST_CASE("servo law: a turn on the spot with markers at the map's default depth turns the turret, not the base") {
  // At a corner the robot turns on the spot, so teaching saw no parallax and
  // the map gives its markers the default depth (12 m) while they are 3 to
  // 7 m away. The turret is 8 degrees short of the goal's heading, the base
  // where the goal has it; the Repeater bounds the speed to its 0.08 m/s
  // floor there (the taught speed is 0). Before the sideways damping the law
  // took the error for a sideways step (all points at one depth), drove the
  // base 3 m sideways at a turret rate falling to 0.01 rad/s, and lost the
  // markers.
  const auto pts = spread_scene();
  const double deg = std::numbers::pi / 180.0;
  Robot target;
  target.turret = target.steer = 90 * deg;  // as after a corner: heading north
  std::vector<Pt3> north;                    // the scene turned with it
  for (const auto& p : pts) north.push_back({-p.y, p.x, p.h});
  Robot start = target;
  start.turret -= 8 * deg;
  start.steer = 0.0;  // the wheels still point the way the robot came
  const std::size_t in_view = view(start, north, goal_of(target, north)).size();
  const auto motion = pipeline::taught_motion(true, true);
  const Run run = servo_to(start, target, north, 40.0, 0.08, 12.0, motion);
  MESSAGE("turn on the spot: " << run.err_m * 100 << " cm, " << run.err_deg << " deg in " << run.seconds
                               << " s; base moved at most " << run.max_base_m * 100 << " cm, turret up to "
                               << run.max_turret_radps << " rad/s, " << run.fewest_points << " points in view at least");
  CHECK(run.reached);
  CHECK(run.err_deg < 0.5);
  CHECK(run.max_base_m < 0.03);
  CHECK(run.max_turret_radps > 0.06);  // the proportional turn, not a crawl
  CHECK(run.fewest_points >= in_view);  // none turned out of view
  // One step from the start: the turret turns left (counter-clockwise, the
  // way to the goal) at the gain's rate, and the base barely translates.
  pipeline::ServoLaw law;
  const auto out =
      law.step(view(start, north, goal_of(target, north), 12.0), {start.steer, start.turret}, true, 0.08, 0.0, motion);
  REQUIRE(out.solution.ok);
  CHECK(out.command.turret_radps > 0.5 * law.config().gain * 8 * deg);
  CHECK(std::abs(out.command.trans_mps) < 0.01);
}

TEST_CASE("servo law: via-points are driven to at the taught speed, and turned to at the turret's cruise rate") {
  const auto pts = spread_scene();
  const double deg = std::numbers::pi / 180.0;
  const Robot target;
  pipeline::ServoLaw law;
  const auto& cfg = law.config();
  // A via-point 0.2 m ahead, markers 2 m and more away: at the taught speed
  // (0.45 m/s), not gain x 0.2 m = 0.14 m/s.
  Robot behind = target;
  behind.x = -0.2;
  auto out = law.step(view(behind, pts, goal_of(target, pts)), {0.0, 0.0}, false, 0.45);
  REQUIRE(out.solution.ok);
  CHECK(out.command.trans_mps == doctest::Approx(0.45).epsilon(0.02));
  CHECK(std::abs(out.command.turret_radps) < 0.02);
  // The goal itself (final target) is approached proportionally.
  law.reset();
  out = law.step(view(behind, pts, goal_of(target, pts)), {0.0, 0.0}, true, 0.45);
  CHECK(out.command.trans_mps == doctest::Approx(cfg.gain * 0.2).epsilon(0.15));
  // Near markers slow it: the nearest 0.8 m away, at most 0.4 x 0.8 m/s.
  std::vector<Pt3> near = pts;
  near.push_back({0.8, 0.25, -0.2});
  law.reset();
  out = law.step(view(behind, near, goal_of(target, near)), {0.0, 0.0}, false, 0.45);
  CHECK(out.command.trans_mps > 0.25);  // cruising still: 0.14 m/s without it
  CHECK(out.command.trans_mps <= cfg.cruise_depth_rate * 0.8 + 1e-9);  // the map's depth, at the goal
  // A via-point on a turn on the spot, 6 degrees to the right: the turret
  // turns clockwise as fast as cruise_min_s and the cruise rate allow (not
  // at gain x 6 degrees = 0.07 rad/s), the base stays.
  Robot turned = target;
  turned.turret = 6 * deg;
  law.reset();
  out = law.step(view(turned, pts, goal_of(target, pts)), {0.0, turned.turret}, false, 0.08);
  REQUIRE(out.solution.ok);
  CHECK(out.command.turret_radps ==
        doctest::Approx(-std::min(cfg.cruise_turret_radps, 6 * deg / cfg.cruise_min_s)).epsilon(0.15));
  CHECK(std::abs(out.command.trans_mps) < 0.02);
  // Each axis's sign through the whole law (cruise included): the commanded
  // motion moves the camera towards the via-point.
  struct Offset {
    const char* what;
    double x, y;
  };
  for (const Offset o : {Offset{"behind", -0.3, 0.0}, Offset{"ahead", 0.3, 0.0}, Offset{"left", 0.0, 0.15},
                         Offset{"right", 0.0, -0.15}}) {
    const std::string what = o.what;
    CAPTURE(what);
    Robot r = target;
    r.x = o.x, r.y = o.y;
    // The wheels already along the offset, so the first command translates.
    r.steer = std::atan2(-o.y, -o.x);
    law.reset();
    out = law.step(view(r, pts, goal_of(target, pts)), {r.steer, r.turret}, false, 0.45);
    REQUIRE(out.solution.ok);
    const double vx = out.command.trans_mps * std::cos(r.steer), vy = out.command.trans_mps * std::sin(r.steer);
    CHECK(vx * -o.x + vy * -o.y > 0.3 * 0.45 * std::hypot(o.x, o.y));  // towards the goal, near the taught speed
  }
}

TEST_CASE("servo law: a handoff point of a turn on the spot is turned to as fast as the turret can stop there") {
  // west_loop (navbench repeat --chain, 4138d17): handoff points of turns
  // on the spot, given the goal's final phase (0.06 rad/s under 15 px) and
  // gain x error above it, took 44 of its 310 s of repeating.
  const double deg = std::numbers::pi / 180.0;
  pipeline::ServoLaw law;
  const auto& cfg = law.config();
  const auto turn = pipeline::taught_motion(true, false);
  // 6 degrees short (under cruise_max_px), the base 4 cm off the spot: the
  // turret turns towards the target at sqrt(2 alpha theta), under the
  // cruise rate (gain x theta would be 0.07 rad/s); the base stays.
  Corner c = corner_start(6.0);
  auto out = law.step(view(c.start, c.north, goal_of(c.target, c.north), 12.0), {c.start.steer, c.start.turret}, true,
                      0.08, 2.0, turn);
  REQUIRE(out.solution.ok);
  CHECK(out.command.turret_radps == doctest::Approx(std::sqrt(2.0 * cfg.brake_turret_radps2 * 6 * deg)).epsilon(0.1));
  CHECK(out.command.turret_radps <= cfg.cruise_turret_radps);
  CHECK(out.command.trans_mps == 0.0);
  {
    // A turret the driver lets stop only at 0.3 rad/s^2 (navd.yaml
    // robot.max_turret_accel) brakes at a third of that.
    pipeline::ServoLawConfig gentle;
    gentle.limits.max_turret_accel = 0.3;
    pipeline::ServoLaw soft(gentle);
    const auto o = soft.step(view(c.start, c.north, goal_of(c.target, c.north), 12.0), {c.start.steer, c.start.turret},
                             true, 0.08, 2.0, turn);
    REQUIRE(o.solution.ok);
    CHECK(o.command.turret_radps == doctest::Approx(std::sqrt(2.0 * 0.1 * 6 * deg)).epsilon(0.1));
  }
  // 1 degree short, in the final phase: at the gain 1 / brake_min_s, not
  // the final phase's gain x theta; to the right, the other way.
  for (const double short_deg : {1.0, -1.0}) {
    CAPTURE(short_deg);
    c = corner_start(short_deg);
    law.reset();
    out = law.step(view(c.start, c.north, goal_of(c.target, c.north), 12.0), {c.start.steer, c.start.turret}, true, 0.08,
                   2.0, turn);
    REQUIRE(out.solution.ok);
    REQUIRE(out.solution.motion_px < cfg.final_phase_px);
    CHECK(out.command.turret_radps == doctest::Approx(short_deg * deg / cfg.brake_min_s).epsilon(0.15));
    CHECK(out.command.trans_mps == 0.0);
  }
  // A handoff point of travel keeps the goal's final phase (the header says
  // why): 3 cm behind, no faster than final_max_trans_mps.
  const auto pts = spread_scene();
  const Robot target;
  Robot behind = target;
  behind.x = -0.03;
  law.reset();
  out = law.step(view(behind, pts, goal_of(target, pts)), {0.0, 0.0}, true, 0.45, 2.0, pipeline::taught_motion(false, false));
  REQUIRE(out.solution.motion_px < cfg.final_phase_px);
  CHECK(out.command.trans_mps > 0.0);
  CHECK(out.command.trans_mps <= cfg.final_max_trans_mps + 1e-9);
  // Closed loop from 3 to 12 degrees short, either way: reached within the
  // handoff tolerance sooner than without the speed-up, the heading about
  // as near (with the base 4 cm off, 2 px leave 0.36-0.63 degrees either
  // way), the base never moved.
  pipeline::ServoLawConfig no_brake;
  no_brake.cruise_max_px = 0.0;
  for (const double short_deg : {3.0, 6.0, -6.0, 12.0}) {
    CAPTURE(short_deg);
    c = corner_start(short_deg);
    const Run brisk = servo_to(c.start, c.target, c.north, 30.0, 0.08, 12.0, turn, {}, 2.0);
    const Run slow = servo_to(c.start, c.target, c.north, 30.0, 0.08, 12.0, turn, no_brake, 2.0);
    MESSAGE(short_deg << " deg short: " << brisk.err_deg << " deg in " << brisk.seconds << " s, turret at most "
                      << brisk.max_turret_radps << " rad/s; without the speed-up " << slow.err_deg << " deg in "
                      << slow.seconds << " s");
    CHECK(brisk.reached);
    CHECK(brisk.seconds < slow.seconds);
    CHECK(brisk.err_deg <= slow.err_deg + 0.1);
    CHECK(brisk.max_base_m == 0.0);
    CHECK(brisk.max_turret_radps <= cfg.limits.max_turret_radps);
  }
}

TEST_CASE("servo law: the three-point reweighting, over random views, costs nothing on clean sets and helps against one point off") {
  // Review finding #5 asked whether judging each of three points by the fit
  // to the other two should stay: it often down-weights a good point when
  // one is off. Kept, by this measure (H2's probe over 2,432 such views:
  // clean sets 26 reweighted and the same mean error; one point 25 px off,
  // mean |v_x| error 0.105 vs 0.138 m/s without reweighting, the wrong
  // sideways direction 492 times vs 831). Random three-point views of
  // random planar offsets with 0.3 px noise; the noise by Box-Muller from
  // the engine's raw output, so every standard library draws the same views.
  std::mt19937 rng(7);
  auto uniform = [&] { return 2.0 * (static_cast<double>(rng()) + 0.5) / 4294967296.0 - 1.0; };
  auto normal = [&] {
    const double a = 0.5 * (uniform() + 1.0), b = 0.5 * (uniform() + 1.0);
    return std::sqrt(-2.0 * std::log(a)) * std::cos(2.0 * std::numbers::pi * b);
  };
  pipeline::ServoLawConfig cfg;
  pipeline::ServoLawConfig plain = cfg;
  plain.robust_iterations = 1;
  const double f = cfg.focal_px;
  int clean = 0, clean_reweighted = 0, off = 0, wrong_robust = 0, wrong_plain = 0;
  double clean_err_robust = 0, clean_err_plain = 0, off_err_robust = 0, off_err_plain = 0;
  for (int v = 0; v < 600; ++v) {
    const double dx = 0.06 * uniform(), dz = 0.2 * uniform(), dr = 0.02 * uniform();
    std::vector<ServoPoint> p(3);
    for (auto& q : p) {
      q.depth_m = 2.0 + 2.0 * (uniform() + 1.0);
      q.x_goal = 0.6 * uniform();
      q.y_goal = 0.25 * uniform();
      q.x = q.x_goal, q.y = q.y_goal;
      for (int it = 0; it < 5; ++it) {  // e = L delta with L at the mean of the two positions
        const double mx = 0.5 * (q.x + q.x_goal), my = 0.5 * (q.y + q.y_goal), z = q.depth_m;
        q.x = q.x_goal - dx / z + mx * dz / z - (1.0 + 0.5 * (q.x * q.x + q.x_goal * q.x_goal)) * dr;
        q.y = q.y_goal + my * dz / z - 0.5 * (q.x * q.y + q.x_goal * q.y_goal) * dr;
      }
      q.x += 0.3 / f * normal();
      q.y += 0.3 / f * normal();
    }
    const double want = -cfg.gain * dx;
    const auto rc = pipeline::solve_camera_velocity(p, cfg);
    const auto pc = pipeline::solve_camera_velocity(p, plain);
    if (!rc.ok || !pc.ok || pc.ill_conditioned) continue;
    ++clean;
    clean_reweighted += rc.outliers > 0;
    clean_err_robust += std::abs(rc.camera.v_x - want);
    clean_err_plain += std::abs(pc.camera.v_x - want);
    p[v % 3].x += 25.0 / f;
    const auto ro = pipeline::solve_camera_velocity(p, cfg);
    const auto po = pipeline::solve_camera_velocity(p, plain);
    if (!ro.ok || !po.ok) continue;
    ++off;
    off_err_robust += std::abs(ro.camera.v_x - want);
    off_err_plain += std::abs(po.camera.v_x - want);
    if (std::abs(want) > 0.01) wrong_robust += ro.camera.v_x * want < 0, wrong_plain += po.camera.v_x * want < 0;
  }
  MESSAGE("clean " << clean << ": reweighted " << clean_reweighted << ", mean |v_x error| " << clean_err_robust / clean
                   << " vs " << clean_err_plain / clean << " plain; one point 25 px off " << off << ": "
                   << off_err_robust / off << " vs " << off_err_plain / off << ", wrong direction " << wrong_robust
                   << " vs " << wrong_plain);
  REQUIRE(clean > 400);
  REQUIRE(off > 400);
  CHECK(clean_reweighted < clean / 25);
  CHECK(clean_err_robust < 1.05 * clean_err_plain);
  CHECK(off_err_robust < 0.85 * off_err_plain);
  CHECK(wrong_robust < 0.75 * wrong_plain);
}

TEST_CASE("servo law: towards a handoff point of a turn on the spot only the turret turns, even with the base off the spot") {
  // building_loop's (8, 6) corner (navbench repeat --route west_loop, to
  // west-hall): the set of a turn on the spot has the map's default depth
  // (12 m) while its markers are 2 to 7 m away, and the robot stood a few
  // centimetres off the taught spot. The whole law, damped, drove the base
  // 1.6 m east while the error stayed at 26 px and the turret turned 8
  // degrees past the goal. Turning alone, the turret reaches the taught
  // heading and the base never moves.
  const Corner c = corner_start(12.0);
  const Run run = servo_to(c.start, c.target, c.north, 30.0, 0.08, 12.0, pipeline::taught_motion(true, false), {}, 2.0);
  MESSAGE("handoff point on the spot, base 4 cm off: " << std::string(run.reached ? "reached" : "NOT reached") << " in "
                                                        << run.seconds << " s, heading off by " << run.err_deg
                                                        << " deg, base moved " << run.max_base_m * 100 << " cm");
  CHECK(run.reached);
  CHECK(run.err_deg < 0.5);
  CHECK(run.max_base_m == 0.0);
}

TEST_CASE("servo law: a millimetre-scale error at the goal with the wheels pointing elsewhere is still removed") {
  // At mail-room (navbench repeat --route west_loop) the law asked 3 mm/s
  // 1.1 px from the goal, 0.4 rad off the wheels' direction: under
  // min_steer_speed_mps the wheels held, the final phase's misalignment bound
  // let no translation through, and the robot stood there for 25 s.
  const auto pts = spread_scene();
  const Robot target;
  Robot start = target;
  start.x = -0.002, start.y = 0.005;  // 5 mm to the left, wheels pointing ahead
  pipeline::ServoLawConfig stalls;
  stalls.final_min_trans_mps = stalls.final_min_turret_radps = 0.0;
  const Run stalled = servo_to(start, target, pts, 20.0, 0.3, 0.0, pipeline::TaughtMotion::travel, stalls);
  const Run run = servo_to(start, target, pts, 20.0);
  MESSAGE("5 mm off: " << std::string(run.reached ? "reached" : "NOT reached") << " at " << run.err_m * 1000 << " mm in "
                       << run.seconds << " s; without the floor " << std::string(stalled.reached ? "reached" : "NOT reached")
                       << " at " << stalled.err_m * 1000 << " mm");
  CHECK_FALSE(stalled.reached);  // the deadlock the floor removes
  CHECK(run.reached);
  CHECK(run.err_m < 0.004);
}

TEST_CASE("servo law: cruising to a via-point that is mostly a turn speeds up the turn, never the translation") {
  // Review finding #8 (58ef487 had no test): the remainder of a turn,
  // amplified with it, drove the base 0.6 m off at the demo's first corner.
  // A via-point 6 degrees to the right and 3 cm ahead: the turret turns at
  // the cruise rate, the base moves only as fast as the law asked.
  const auto pts = spread_scene();
  const double deg = std::numbers::pi / 180.0;
  const Robot target;
  Robot r = target;
  r.turret = r.steer = 6 * deg;
  r.x = -0.03;
  pipeline::ServoLawConfig no_cruise;
  no_cruise.cruise_max_px = 0.0;
  pipeline::ServoLaw law, plain(no_cruise);
  const auto pv = view(r, pts, goal_of(target, pts));
  const auto cruised = law.step(pv, {r.steer, r.turret}, false, 0.45);
  const auto asked = plain.step(pv, {r.steer, r.turret}, false, 0.45);
  REQUIRE(cruised.solution.ok);
  MESSAGE("turn and 3 cm: turret " << cruised.command.turret_radps << " rad/s (asked " << asked.command.turret_radps
                                   << "), translation " << cruised.command.trans_mps << " m/s (asked "
                                   << asked.command.trans_mps << ")");
  CHECK(std::abs(cruised.command.turret_radps) > 2.0 * std::abs(asked.command.turret_radps));
  CHECK(std::abs(asked.command.trans_mps) > 0.005);  // there is a translation to amplify
  CHECK(std::abs(cruised.command.trans_mps) <= std::abs(asked.command.trans_mps) * 1.05 + 1e-4);
}

TEST_CASE("servo law: a goal of a turn on the spot long in its final phase is judged on the whole law, base offset included") {
  // Review H6 #10: the loose tolerance of a goal long in its final phase
  // (RepeatConfig::goal_loose_px) once made the law take the goal for a
  // handoff point and turn only: "reached" with the base 3.9 cm off.
  static_assert(pipeline::taught_motion(false, true) == pipeline::TaughtMotion::travel);
  static_assert(pipeline::taught_motion(true, false) == pipeline::TaughtMotion::turn);
  static_assert(pipeline::taught_motion(true, true) == pipeline::TaughtMotion::turn_at_goal);
  static_assert(pipeline::taught_motion(true, true, true) == pipeline::TaughtMotion::mark_at_goal);
  const Corner c = corner_start(12.0);
  const double loose = pipeline::RepeatConfig{}.goal_loose_px;
  const Run run = servo_to(c.start, c.target, c.north, 60.0, 0.08, 0.0, pipeline::taught_motion(true, true), {}, loose);
  MESSAGE("settling goal on the spot, base 4 cm off, " << loose << " px: "
                                                       << std::string(run.reached ? "reached" : "NOT reached") << " at "
                                                       << run.err_m * 100 << " cm, " << run.err_deg << " deg in "
                                                       << run.seconds << " s");
  CHECK(run.reached);
  CHECK(run.err_m < 0.02);
  CHECK(run.err_deg < 0.5);
}

TEST_CASE("servo law: at the goal of a turn on the spot on the map's default depths the base is not driven away") {
  // Review H6 #12 (/tmp/h6probe/servo_probe.cpp): the turret 1 degree short,
  // the base 4 cm off, every marker at the 12 m default while they stand 2
  // to 7 m away. The damped whole law turned the turret, then drove the
  // base the wrong way, its error growing from 0.42 px at 5 s on: 59 cm
  // driven in 30 s, never reached. Now the base translates only while the
  // whole law's error does not grow (and, with odometry, while the base
  // does not move off the spot); then the turret alone turns.
  const Corner c = corner_start(1.0);
  const auto motion = pipeline::taught_motion(true, true);
  pipeline::ServoLawConfig unbounded;  // the law before the bound
  unbounded.spot_rise_px = unbounded.spot_margin_m = 1e9;
  const Run away = servo_to(c.start, c.target, c.north, 30.0, 0.08, 12.0, motion, unbounded);
  MESSAGE("unbounded: " << std::string(away.reached ? "reached" : "NOT reached") << ", base driven "
                        << away.max_base_m * 100 << " cm");
  CHECK(away.max_base_m > 0.3);  // the drive-off the bound stops
  for (const bool odometry : {false, true}) {
    const Run run = servo_to(c.start, c.target, c.north, 30.0, 0.08, 12.0, motion, {}, 0.0, odometry);
    MESSAGE("goal on the spot, default depths, " << std::string(odometry ? "with" : "without") << " odometry: "
                                                 << std::string(run.reached ? "reached" : "NOT reached") << " in "
                                                 << run.seconds << " s at " << run.err_m * 100 << " cm, " << run.err_deg
                                                 << " deg, base moved at most " << run.max_base_m * 100 << " cm"
                                                 << std::string(run.turned_only ? ", turned to only" : ""));
    CHECK(run.max_base_m < 0.03);
    CHECK(run.err_m < 0.06);
    // The turn that best explains an error with the base off: the offset
    // shows as a turn of its own (4 cm at 2 to 7 m: 0.3 to 1.1 degrees).
    CHECK(run.err_deg < 1.0);
    CHECK(run.reached);
    CHECK(run.turned_only);
  }
  // On true depths the whole law still removes the base's offset.
  const Run true_depths = servo_to(c.start, c.target, c.north, 30.0, 0.08, 0.0, motion, {}, 0.0, true);
  MESSAGE("true depths: " << std::string(true_depths.reached ? "reached" : "NOT reached") << " at "
                          << true_depths.err_m * 100 << " cm");
  CHECK(true_depths.reached);
  CHECK_FALSE(true_depths.turned_only);
  CHECK(true_depths.err_m < 0.005);
}

TEST_CASE("servo law: a via-point of travel on markers with no known depth is turned to, not driven to sideways") {
  // building_loop's loop (navbench repeat --route loop, seed 1): after the
  // turn on the spot at the north-west corner, a via-point 9 cm on was
  // servoed on four markers none of which teaching had triangulated
  // (condition 60); the law read the turret's error as a sideways step and
  // cruise drove it at 0.4 m/s, 1.2 m off the trail in 3 s. Here: heading
  // north after a corner, the turret 3 degrees short, the base 4 cm right,
  // the wheels still east, every marker at the 12 m default.
  const Corner c = corner_start(3.0);
  const double deg = std::numbers::pi / 180.0;
  const auto pts = view(c.start, c.north, goal_of(c.target, c.north), 12.0);
  pipeline::ServoLawConfig undamped;
  undamped.side_damping = 0.0;
  pipeline::ServoLaw before(undamped), law;
  const auto was = before.step(pts, {c.start.steer, c.start.turret}, false, 0.45);
  const auto now = law.step(pts, {c.start.steer, c.start.turret}, false, 0.45);
  REQUIRE(was.solution.ok);
  REQUIRE(now.solution.ok);
  MESSAGE("condition " << now.solution.condition << "; undamped: " << was.command.trans_mps << " m/s, turret "
                       << was.command.turret_radps / deg << " deg/s; damped: " << now.command.trans_mps
                       << " m/s, turret " << now.command.turret_radps / deg << " deg/s");
  CHECK(now.solution.ill_conditioned);
  CHECK(std::abs(was.command.trans_mps) > 0.2);  // the sideways drive
  CHECK(std::abs(now.command.trans_mps) < 0.05);
  CHECK(now.command.turret_radps > 2 * deg);  // left, towards the target's heading
  // One known depth is enough to leave the law undamped (with true depths
  // on one wall the damped law stalled beside its goal).
  auto one_known = pts;
  one_known[0].depth_known = true;
  law.reset();
  const auto known = law.step(one_known, {c.start.steer, c.start.turret}, false, 0.45);
  CHECK(known.command.trans_mps == doctest::Approx(was.command.trans_mps));
}

TEST_CASE("servo law: at the goal of a turn on the spot, the trackers' noise near convergence does not stop the base translating") {
  // Review H6 #14: the whole law gave way to the turn alone once one
  // frame's error rose over the least single frame seen, so the noise of a
  // good convergence latched it (corridor's kitchen and lab-door, "reached
  // by turning only" at 0.70 and 1.06 cm). True depths, the base 4 cm off,
  // 0.3 px of tracking noise per coordinate (Box-Muller from the engine's
  // raw output, so every standard library draws the same).
  const Corner c = corner_start(1.0);
  const double f = pipeline::ServoLawConfig{}.focal_px;
  std::mt19937 rng(11);
  auto unit = [&] { return (static_cast<double>(rng()) + 0.5) / 4294967296.0; };
  auto noisy = [&](double, std::vector<ServoPoint>& pv) {
    for (auto& p : pv) {
      const double a = std::sqrt(-2.0 * std::log(unit())), b = 2.0 * std::numbers::pi * unit();
      p.x += 0.3 / f * a * std::cos(b);
      p.y += 0.3 / f * a * std::sin(b);
    }
  };
  const Run run =
      servo_to(c.start, c.target, c.north, 40.0, 0.08, 0.0, pipeline::taught_motion(true, true), {}, 0.0, false, noisy);
  MESSAGE("goal on the spot, true depths, 0.3 px noise: " << std::string(run.reached ? "reached" : "NOT reached") << " in "
                                                         << run.seconds << " s at " << run.err_m * 100 << " cm, "
                                                         << run.err_deg << " deg"
                                                         << std::string(run.turned_only ? ", turned to only" : ""));
  CHECK(run.reached);
  CHECK_FALSE(run.turned_only);
  CHECK(run.err_m < 0.02);
  CHECK(run.err_deg < 0.5);
}

TEST_CASE("servo law: at the goal of a turn on the spot, a marker swapped for another starts the least error again") {
  // Review H6 #14: the least error was counted again only when the number
  // of points changed. Four markers 5 to 7 m away, the turret on the
  // goal's heading, the base 4 cm off; 1 s in, the farthest (7 m) leaves
  // and a near one (2.5 m) takes its place: the same offset moves the near
  // one more, so the error doubles with no motion at all (1.8 to 3.9 px).
  // Counted from the old least, that latched the turn alone 4 cm off. True
  // depths: the whole law goes on and removes the offset.
  const Corner c = corner_start(0.0);
  const std::uint32_t far = 11, near = 1;  // spread_scene's points by index
  auto swap = [&](double t, std::vector<ServoPoint>& pv) {
    const std::uint32_t in = t < 1.0 ? far : near;
    std::erase_if(pv, [&](const ServoPoint& p) { return p.id != in && p.id != 7 && p.id != 9 && p.id != 10; });
  };
  const auto motion = pipeline::taught_motion(true, true);
  const Run run = servo_to(c.start, c.target, c.north, 40.0, 0.08, 0.0, motion, {}, 0.0, false, swap);
  MESSAGE("goal on the spot, true depths, a marker swapped at 1 s: " << std::string(run.reached ? "reached" : "NOT reached")
                                                                      << " at " << run.err_m * 100 << " cm, " << run.err_deg
                                                                      << " deg"
                                                                      << std::string(run.turned_only ? ", turned to only" : "")
                                                                      << ", " << run.fewest_points << " points");
  CHECK(run.reached);
  CHECK_FALSE(run.turned_only);
  CHECK(run.err_m < 0.02);
}
