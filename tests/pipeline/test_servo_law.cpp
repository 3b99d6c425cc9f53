// Servo law: every sign of the interaction matrix and of the synchro-drive
// mapping, conditioning, and convergence from offsets on a synthetic scene
// (points projected geometrically, a kinematic Nomad with the driver's rate
// and acceleration limits; no rendering).
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <string>
#include <vector>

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

std::vector<ServoPoint> view(const Robot& r, const std::vector<Pt3>& pts, const Goal& g) {
  std::vector<ServoPoint> out;
  const Cam c = camera_of(r);
  for (std::size_t i = 0; i < pts.size(); ++i) {
    double x, y, z;
    if (!project(c, pts[i], x, y, z)) continue;
    out.push_back({x, y, g.x[i], g.y[i], g.z[i], 1.0});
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
  double err_m = 1e9, err_deg = 1e9, seconds = 0;
};

Run servo_to(Robot r, const Robot& target, const std::vector<Pt3>& pts, double max_s = 90.0) {
  pipeline::ServoLaw law;
  const Goal g = goal_of(target, pts);
  const double dt = 1.0 / 15.0;
  Run run;
  for (double t = 0; t < max_s; t += dt) {
    const auto pv = view(r, pts, g);
    const auto out = law.step(pv, {r.steer, r.turret}, true, 0.3);
    if (out.reached) {
      run.reached = true;
      run.seconds = t;
      break;
    }
    drive(r, out.command, law.config().limits, dt);
  }
  const Cam a = camera_of(r), b = camera_of(target);
  run.err_m = std::hypot(a.cx - b.cx, a.cy - b.cy);
  run.err_deg = std::abs(std::remainder(a.th - b.th, 2 * std::numbers::pi)) * 180.0 / std::numbers::pi;
  return run;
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
