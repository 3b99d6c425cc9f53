// The visual servo law for the Nomad 200's synchro drive (SERVO.md):
// image-based servoing on the shared markers' level-normalised image error.
// 1. Camera planar velocity (v_x, v_z, omega_y) = -lambda L+ (s - s*) by
//    weighted least squares on the 3-DOF interaction matrix
//        x' = -v_x / Z + x v_z / Z - (1 + x^2) omega_y
//        y' =            y v_z / Z -  x y     omega_y
//    with L the mean of the current and the target rows (both at the map's
//    depths), each point weighted by its depth variance and tracking
//    residual, and robustly reweighted (Cauchy) by how far the fitted
//    planar motion leaves each point from its error (with only three
//    points, no median scale: each is judged by the fit to the other two,
//    the pair that agrees best judging the third). The condition number
//    of the column-normalised, weighted L says how well sideways motion and
//    yaw are separated: markers all at one depth leave them nearly
//    indistinguishable, and that is flagged. On a turn on the spot (the
//    caller says so) teaching saw no parallax and the markers have the
//    map's default depth: towards its via-points and handoff points only
//    the turret turns (solve_turn); at a goal there the base's sideways
//    displacement is damped by as much as the set is ill-conditioned
//    (side_damping), so the set turns the turret rather than driving the
//    base sideways. So it is, anywhere, on a set with no known depth at
//    all. Elsewhere it is not damped: with true depths on one wall, the
//    damped law stalled 8 cm beside its goal. A goal marked where the robot
//    stopped is on the spot too, with its depths: damped only while its set
//    is ill-conditioned (TaughtMotion::mark_at_goal).
// 2. Nomad commands: turret rate omega = -omega_y; translation along the
//    wanted steering direction phi* = theta + atan2(-(v_x + d omega), v_z),
//    chosen within +-90 degrees of the wheels' current direction (backing
//    up instead of swinging the wheels round); the steering rate drives the
//    wheels towards phi*, and the speed is scaled by cos(phi* - phi), zero
//    beyond a misalignment bound, because moving while the wheels point
//    elsewhere pushes the camera the wrong way. Everything within the
//    driver's limits and the taught speed bound; the whole camera velocity
//    is scaled together so its direction survives the limits. Towards a
//    via-point the camera velocity is first scaled up to the taught speed
//    (cruise_*): proportional control to a via-point 0.2 m ahead crawled;
//    towards a handoff point of a turn on the spot, up to what the turret
//    can stop from (brake_*).
// 3. Tolerances: a via-point is passed once the error is under a coarse
//    tolerance; the last key scene of a leg is converged to a fine one, with
//    a final phase that slows down (SERVO.md's budget: 2 cm and 0.5 degrees
//    need about half a pixel).
// Allocation-free: the rows are folded into 3x3 normal equations as they come.
#pragma once

#include <array>
#include <cstdint>
#include <span>

#include "fio/nomad_driver.hpp"
#include "pipeline/messages.hpp"

namespace pipeline {

// One tracked point of the marker set (a rectangle gives four): where it is
// now and where the target key scene has it, both level-normalised
// (undistorted, tilt removed: x right, y down, over the focal length), the
// map's depth along the target camera's optical axis, its weight, and the
// id of the marker it belongs to (the law tells a changed set by them).
struct ServoPoint {
  double x = 0.0, y = 0.0;
  double x_goal = 0.0, y_goal = 0.0;
  double depth_m = 0.0;
  double weight = 1.0;
  std::uint32_t id = 0;
  bool depth_known = true;  // false: depth_m is the map's default, nothing was triangulated
};

// The weight of a point from the map's depth variance and the tracker's
// residual: inverse variance of its image error in pixels, where a relative
// depth error of one sigma counts as `depth_px` pixels.
double servo_weight(double depth_m, double depth_var, double residual_px, double depth_px = 2.0);

struct CameraVelocity {
  double v_x = 0.0, v_z = 0.0, omega_y = 0.0;  // m/s, m/s, rad/s in the camera frame
};

struct ServoLawConfig {
  double gain = 0.7;                 // lambda, 1/s
  double focal_px = 520.0;           // to report and judge errors in pixels
  double mount_forward_m = 0.12;     // d: camera centre ahead of the turret axis
  double steer_gain = 3.0;           // 1/s towards the wanted steering direction
  double max_misalign_rad = 1.047;   // no translation while the wheels are this far off (60 degrees)
  double final_misalign_rad = 0.35;  // ... in the final phase, where a swinging wheel would undo the last millimetres
  double flip_hysteresis_rad = 0.35; // the forward/backward choice changes only when the other is this much nearer
  double min_steer_speed_mps = 0.004;  // below this wanted speed the wheels hold their direction
  double steer_speed_ref_mps = 0.03;   // below this wanted speed the steering rate scales down with it
  double max_condition = 25.0;       // above this the marker set is ill-conditioned
  // Damping of the base's sideways displacement (the camera's sideways step
  // less the turret's swing of the camera centre) in the column-normalised
  // normal equations, times (condition / max_condition)^4: what markers at
  // one depth cannot tell from a turn gets a turn, not a sideways drive.
  // solve_camera_velocity applies it as given; ServoLaw::step only on a
  // turn on the spot, and wherever no point of the set has a known depth.
  double side_damping = 0.02;
  int robust_iterations = 4;         // reweighted solves (1: plain weighted least squares)
  double robust_k = 2.5;             // Cauchy weight scale, in robust sigmas of the residual ...
  double robust_floor_px = 1.0;      // ... which is at least this
  double via_tolerance_px = 8.0;     // RMS error at which a via-point is passed
  double fine_tolerance_px = 0.4;    // RMS error at which the last key scene is reached
  int settle_frames = 5;             // ... held for this many frames
  double final_phase_px = 15.0;      // the slowing final phase starts under this RMS error
  // Via-points are driven to at the taught speed, not at gain x distance
  // (that gave 0.14-0.2 m/s where 0.45 was taught): the camera velocity is
  // scaled up, all axes together, to reach the via-point as soon as the
  // speed bound, cruise_turret_radps and cruise_min_s allow, while the error
  // is under cruise_max_px; near markers slow it (at most
  // cruise_depth_rate x the nearest marker's depth, m/s).
  double cruise_max_px = 80.0;
  double cruise_turret_radps = 0.52;  // the guide's 30 degrees/s
  double cruise_min_s = 0.3;
  double cruise_depth_rate = 0.4;
  double final_max_trans_mps = 0.06;
  double final_max_turret_radps = 0.06;
  // A handoff point of a turn on the spot (TaughtMotion::turn, final
  // target) needs the next set in view, not the goal's half pixel, so it is
  // not given the goal's final phase (under 15 px the turret at
  // final_max_turret_radps, above it gain x error): while the error is
  // under cruise_max_px the turn is sped up to the fastest the turret can
  // still stop from: at most cruise_turret_radps, sqrt(2 alpha theta)
  // (alpha = brake_turret_radps2, a third of the driver's
  // max_turret_accel) and theta / brake_min_s (a gain of at most
  // 1 / brake_min_s), so near the point it is proportional control at that
  // gain. Those approaches took 44 of west_loop's 310 s of repeating
  // (navbench repeat --chain, 4138d17); the base stays still (solve_turn).
  // Handoff points of travel keep the final phase: sped up the same way
  // (brake_trans_mps2 0.25 m/s^2), west_loop took 264 s, but l_corner's
  // far-end ended 0.63 degrees off (0.38 before, seed 1), and without
  // keeping ill-conditioned sets slow corridor-end 3.1 cm (1.2).
  double brake_turret_radps2 = 0.5;
  double brake_min_s = 0.4;
  // In the final phase, short of the tolerance, the camera velocity is
  // scaled up until the base moves at least final_min_trans_mps or the
  // turret turns at least final_min_turret_radps. Proportional control
  // asked 3 mm/s a millimetre-scale step from the goal: under
  // min_steer_speed_mps the wheels held their direction 0.4 rad off the
  // wanted one, so the misalignment bound let nothing through, and the
  // robot stood 1.1 px from mail-room for 25 s (and half the Nomad's wire
  // quantum, 1.3 mm/s and 0.05 deg/s, rounds to nothing).
  double final_min_trans_mps = 0.006;
  double final_min_turret_radps = 0.004;
  // The goal of a turn on the spot (TaughtMotion::turn_at_goal) is servoed
  // by the whole law, whose translation comes from markers at the map's
  // default depth: it can be read wrong and drive the base away (H6's probe:
  // 59 cm from a 4 cm start, the error growing all the way). So the base
  // translates only while that law's error does not grow: once its median
  // over the last frames is spot_rise_px and spot_rise_ratio times over the
  // least such median since the target was set or the set's markers last
  // changed, or the base is spot_margin_m further from the taught spot (by
  // the caller's odometry) than it has been nearest, only the turret turns
  // to that target from then on (ServoOutput::turned_only). At
  // TaughtMotion::mark_at_goal the error's rise is judged only while the
  // set is ill-conditioned or has fewer than mark_min_points points.
  double spot_rise_px = 0.25;
  double spot_rise_ratio = 1.25;
  double spot_margin_m = 0.02;
  // TaughtMotion::mark_at_goal trusts the whole law only with this many
  // points: three fix the planar motion with little to spare, and a set cut
  // to three (corridor's lab-door, seed 9) drove the base 9 cm aside.
  int mark_min_points = 4;
  // ... and conditioned at most this well: four markers on one wall at 12 m
  // (a sideways step and a turn alike) are under max_condition yet need the
  // damping. 15: where the Repeater trusts a view's turn (frame_max_condition).
  double mark_max_condition = 15.0;
  fio::DriverConfig limits;          // max_trans_mps, max_steer_radps, max_turret_radps
};

struct ServoSolution {
  bool ok = false;
  CameraVelocity camera;  // the wanted camera velocity, before limits
  double condition = 0.0;
  bool ill_conditioned = false;
  double rms_px = 0.0;  // weighted RMS image error, pixels (robust weights included)
  double max_px = 0.0;
  // RMS of the error the fitted planar motion explains (L delta), pixels:
  // the tolerances apply to it, since the rest (markers disagreeing with
  // each other by a pixel) no motion can remove.
  double motion_px = 0.0;
  int points = 0;
  int outliers = 0;     // points the planar motion does not explain (robust weight under 1/4)
  const char* failure = "";
};

// Step 1 alone: the camera velocity for the points.
ServoSolution solve_camera_velocity(std::span<const ServoPoint> points, const ServoLawConfig& config);

// Step 1 on a turn on the spot: the turret's turn alone (the base held
// still) that best explains the error, robustly reweighted as above. A
// pure turn moves every point by the same angle whatever its depth (only
// the mount's arm brings the depth in), so markers at the map's default
// depth, which a turn on the spot gives them, steer it right; the full law
// with those depths drove the base 1.6 m off at building_loop's (8, 6)
// corner (navbench repeat --route west_loop, west-hall). condition is 1.
ServoSolution solve_turn(std::span<const ServoPoint> points, const ServoLawConfig& config);

// The robot's own angles, as odometry reports them (one frame for both).
struct DriveAngles {
  double steer_rad = 0.0, turret_rad = 0.0;
};

// Step 2 alone: a camera velocity to Nomad commands within the limits.
// `speed_bound_mps` bounds the translation (the taught speed) and
// `turret_bound_radps` the turret, both within the driver's limits.
// `direction` (+1 forward, -1 backward, 0 free) is the last choice of the
// +-90 degree rule, kept unless the other is flip_hysteresis_rad nearer; it
// is updated. `misalign_rad` replaces max_misalign_rad when positive.
VelocityCommand to_nomad(const CameraVelocity& u, const DriveAngles& at, double speed_bound_mps,
                         double turret_bound_radps, const ServoLawConfig& config, int* direction = nullptr,
                         double misalign_rad = 0.0);

// The camera velocity the commands produce (SERVO.md's forward kinematics).
CameraVelocity camera_velocity(double trans_mps, double turret_radps, const DriveAngles& at, double mount_forward_m);

struct ServoOutput {
  VelocityCommand command;
  ServoSolution solution;
  bool passed = false;   // via-point: under the coarse tolerance
  bool reached = false;  // final: under the fine tolerance for settle_frames
  // At a goal of a turn on the spot: the whole law's translation made the
  // error grow or took the base away from the taught spot, so only the
  // turret turns (and the tolerance is judged on the turn).
  bool turned_only = false;
};

// What the taught motion to a target was; it decides the law used there.
// A pure turn moves every point alike whatever its depth, so turning needs
// no depth; a translation read from markers at the default depth (a turn on
// the spot gives teaching no parallax) can be read wrong.
enum class TaughtMotion {
  travel,        // the whole law
  turn,          // towards a via-point or handoff point of a turn on the spot:
                 // only the turret turns (solve_turn)
  turn_at_goal,  // the goal of a turn on the spot, a marker of its set
                 // without a depth: the whole law with side_damping, which
                 // removes the base's offset too, while its error does not
                 // grow (spot_* in ServoLawConfig)
  mark_at_goal,  // the goal of a turn on the spot, every marker of its set
                 // with its depth (a place marked where the robot stopped):
                 // while the set is well-conditioned and of mark_min_points
                 // points the whole law, neither damped nor guarded; else as
                 // turn_at_goal. The caller gives no distance from the spot.
};

// The Repeater's choice, by what the target is, never by its tolerance (a
// goal long in its final phase gets a loose one too: review H6 #10).
// `depths_known`: every marker of the set has the map's depth.
constexpr TaughtMotion taught_motion(bool on_the_spot, bool goal, bool depths_known = false) {
  if (!on_the_spot) return TaughtMotion::travel;
  if (!goal) return TaughtMotion::turn;
  return depths_known ? TaughtMotion::mark_at_goal : TaughtMotion::turn_at_goal;
}

// Steps 1-3 per frame for one target; reset() when the target changes.
class ServoLaw {
 public:
  explicit ServoLaw(ServoLawConfig config = {}) : config_(config) {}
  // `tolerance_px` > 0 replaces fine_tolerance_px for this target (a
  // handoff point needs less than the goal, a goal long in its final phase
  // is loosened). `motion` says which law (TaughtMotion); the tolerances
  // are judged on the error that law can remove. `spot_off_m` (turn_at_goal
  // only): the base's distance from the target's taught spot by odometry,
  // negative when unknown.
  ServoOutput step(std::span<const ServoPoint> points, const DriveAngles& at, bool final_target,
                   double speed_bound_mps, double tolerance_px = 0.0, TaughtMotion motion = TaughtMotion::travel,
                   double spot_off_m = -1.0);
  void reset() {
    settled_ = 0, direction_ = 0, spot_least_px_ = spot_least_m_ = -1.0, spot_recent_n_ = 0, spot_set_ = 0;
    spot_turn_only_ = false;
  }
  const ServoLawConfig& config() const { return config_; }

 private:
  // Scales u up to reach the target (cruise: pass it; brake: stop there,
  // a turn only) as soon as the caps allow.
  void cruise(CameraVelocity& u, std::span<const ServoPoint> points, double speed_bound, bool brake) const;
  void creep(CameraVelocity& u) const;
  // The same for the same markers, whatever their order (ServoPoint::id).
  static std::uint64_t set_signature(std::span<const ServoPoint> points);
  double median_of_recent() const;
  ServoLawConfig config_;
  int settled_ = 0;
  int direction_ = 0;
  // turn_at_goal: the least median of the whole law's error and the base's
  // least distance from the spot since reset (-1: none yet), and whether it
  // turns only now; the last frames' errors (a ring), the set they are of.
  static constexpr std::size_t kSpotFrames = 5;
  double spot_least_px_ = -1.0, spot_least_m_ = -1.0;
  std::array<double, kSpotFrames> spot_recent_{};
  std::size_t spot_recent_n_ = 0;
  std::uint64_t spot_set_ = 0;
  bool spot_turn_only_ = false;
};

}  // namespace pipeline
