// The traversal (PAPER.md, "Navigation"): runs a directive, the current key
// scene to a named place, frame by frame. Single-threaded and deterministic;
// time and odometry are passed in.
// - Plan: the path and the greedy fewest-handoff schedule (planner.hpp).
// - Servo legs: the leg's markers are tracked by SSD patch trackers, each
//   acquired by a normalised-correlation search for its stored template
//   around where it should be, then tracked from the live image. The servo
//   law (servo_law.hpp) drives the error to the target key scene's stored
//   positions with that scene's depths; the key scenes between are
//   via-points, passed at a coarse tolerance; the last of the whole path is
//   converged to the fine one.
// - Handoffs: near the end of a leg the next leg's markers are searched
//   while still moving. Where the predictor (predictor.hpp's
//   predict_markers, fed by predictor_input()) has placed a marker, it is
//   sought only within its prediction +- predict_sigmas sigma (clamped) and
//   a find is accepted only there; without a prediction, at its key-scene
//   position moved by the current view's offset from the key scene (a
//   window sized by that offset's spread), with a stricter correlation.
//   When the predictions fall outside the image the turret turns open-loop
//   first. A location join is a handoff:
//   the other sequence's markers are searched at their positions in the
//   equivalent key scene. If the next set is not found by the time the leg
//   has converged, the robot stops and searches (blocked). A next set found
//   (while moving, or by blocked mode's look-ahead) whose key scene is
//   further than refind_max_apart_m from where the odometry since the key
//   scene last reached puts the robot (or the trail frame, once many views
//   placed it) is refused (refusals()): a set on a repeating texture looks
//   right from the wrong place.
// - Gaps: where no marker set bridges two key scenes, the odometry taught
//   between them is replayed, bounded in distance and time; then the next
//   set is searched. The trail is anchored where the robot stands and
//   turned by the turret's difference to the taught one; the gaps that end
//   the path (nothing after them corrects the robot) are placed by the
//   trail frame (below) once a view has placed it, and the last stops at a
//   tighter tolerance: it is the goal.
// - A leg whose set is still not found after handoff_timeout_s stopped (a
//   failed handoff) is replayed the same way, through its key scenes to its
//   last, when the open-loop distance since the last servoed set (gaps
//   included) plus the leg's stays within gap_max_m; never the first leg or
//   the goal's. So is the rest of a leg whose set was lost and not re-found
//   within handoff_timeout_s blocked, from the key scene last reached.
//   Otherwise the robot stays stopped (blocked).
// - The trail frame: where the taught sequence's odometry (its key scenes'
//   poses and trails) lies in this run's odometry. Placed by the servo
//   solutions of well-conditioned sets with the map's depths (the
//   displacement from the target in metres and the turn, to first order),
//   carried by the odometry between them. Its turn is the median over
//   recent such frames: the Nomad's base never rotates and the turret's
//   encoder does not drift. A set at one depth (an end wall) trades a
//   sideways step for a turn and does not place it; replaying the final gap
//   at corridor-end from where such a set had left the robot (17 cm aside,
//   3.5 degrees turned) ended 18 cm from the goal.
// - Off the trail: while driving, the odometry placed by the trail frame
//   further than max_off_trail_m from the taught trail near the target (key
//   scene poses and the trails between) holds the robot (blocked, reason
//   says how far) for good: a set that cannot tell a sideways step from a
//   turn keeps its image error small while the base drives away.
// - Blocking: whenever the tracked set no longer supports servoing (C false),
//   the robot stops and searches for the lost markers; it never drives blind
//   beyond the gap bounds, and gives up (failed) after max_blocked_s. A set
//   re-found with few markers is checked before the robot moves on it: each
//   marker against where the map's structure and the others put it (the
//   key-scene predictor leaving it out); one that disagrees is dropped. A
//   commanded translation the odometry does not show (against a wall, wheels
//   slipping) blocks too.
// Every handoff is logged with its outcome (events()).
#pragma once

#include <opencv2/core.hpp>

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "map_store/model.hpp"
#include "pipeline/camera_model.hpp"
#include "pipeline/messages.hpp"
#include "pipeline/ncc.hpp"
#include "pipeline/planner.hpp"
#include "pipeline/predictor.hpp"
#include "pipeline/scene.hpp"
#include "pipeline/servo_law.hpp"
#include "pipeline/ssd_tracker.hpp"

namespace pipeline {

struct RepeatConfig {
  ServoLawConfig servo;
  SceneConfig scene;
  SsdTrackerConfig tracker;
  double acquire_min_ncc = 0.8;       // a stored template's correlation to accept a find in a predicted window
  // ... and without a prediction. Not higher: a first find from a perturbed
  // start scores little over 0.8 through perspective alone; a false find is
  // caught by the set's check (verify_*) instead.
  double unpredicted_min_ncc = 0.8;
  double acquire_window_px = 70.0;    // search radius without a usable prediction
  double acquire_sigma_floor_px = 4.0;
  // The predictor's window: its 1-sigma times this, plus the image motion
  // since the frame it is based on, clamped.
  double predict_sigmas = 3.0;
  double predict_min_window_px = 6.0;
  double predict_max_window_px = 30.0;
  int predict_max_age_frames = 8;     // older predictions are not used
  // The check of a re-found set: a marker whose position is further than
  // this many sigmas (and pixels) from where the others put it is dropped.
  // Not tighter: the map's depths leave good markers a few pixels (several
  // of the predictor's sigmas) off, and rejecting them blocks for good; a
  // false find is tens of pixels off.
  double verify_sigmas = 6.0;
  double verify_min_px = 12.0;
  int verify_below_markers = 6;       // sets this small are checked before the robot moves on them
  // Stopped (blocked), a marker of the set lost while the robot then moved
  // less than held_max_m is sought where it was last tracked while servoing,
  // unless a prediction's window finds it (moved with the still tracked
  // markers' shift since), within
  // held_window_px plus held_px_per_m per metre moved: the robot stands
  // where it lost it. Without this, after an occluder left one marker
  // tracked, the lost ones were sought around that one's offset from the
  // key scene (tens of pixels wrong away from it), then unwindowed, where a
  // look-alike won and the set's check dropped the good markers instead.
  // 0.3 m: a base stopped from the driver's top speed (0.508 m/s at
  // 0.762 m/s^2) stands 0.17 m on, a frame's travel at 7.5 Hz and a servo
  // period more than that. At 0.15, l_corner's leg 1 (7.5 Hz, seed 2),
  // stopped at 0.5 m/s by an occluder, coasted 0.19 m, and its markers were
  // sought unwindowed: two look-alikes 80-100 px off were taken.
  double held_max_m = 0.3;
  double held_window_px = 8.0;
  double held_px_per_m = 150.0;
  // A set found for another key scene than the target (the next leg's,
  // while moving or by blocked mode's look-ahead) is servoed on only when
  // the odometry since the key scene last reached (or the trail frame, once
  // frame_gap_min_views views placed it) puts the robot within this of that
  // key scene. Marker sets on a checkered floor repeat: at
  // 7.5 Hz, seed 2, one far marker still tracked and two look-alikes made
  // l_corner's leg 2 set servoable with the robot 0.96 m (by the odometry)
  // short of its key scene, and it handed off there. A handoff while moving
  // naturally begins up to 0.51 m short (corridor, l_corner, building_loop,
  // seed 1, 15 and 7.5 Hz).
  double refind_max_apart_m = 0.75;
  // Commanded but not moving: over this window, the odometry's path was
  // under stuck_fraction of the translation commanded (when that is over
  // stuck_min_m): blocked for stuck_hold_s; the traversal fails the
  // stuck_max_times'th time.
  double stuck_window_s = 2.0;
  double stuck_min_m = 0.05;
  double stuck_fraction = 0.2;
  double stuck_hold_s = 3.0;
  int stuck_max_times = 3;
  double handoff_start_px = 30.0;     // RMS error at a leg's last key scene from which the next set is sought
  double handoff_tolerance_px = 2.0;  // a leg's last key scene (not the goal) counts as reached under this
  double goal_settle_s = 25.0;        // in the goal's final phase this long: reached under goal_loose_px ...
  double goal_loose_px = 1.0;         // ... instead of the servo law's fine tolerance
  // In the goal's final phase, servo on all its key scene's markers the
  // predictor places. Off: with it, a repeat over a lossy serial line came to
  // rest at the goal (0.07 mm off) yet flickered between blocked and servoing
  // and never settled in 40 s (test_repeat_faults' lossy line on a clean
  // clone); off, it arrives at 0.81 px, and the in-process closed loops are
  // unchanged (lab-door 1.37 / 0.80 cm, the navigator's 1.35 cm).
  bool goal_all_markers = false;
  // A leg's set partly found but not servoable after stopping: converge on
  // the leg's first key scene by all its markers, then seek the set again.
  bool anchor_on_all_markers = false;
  double handoff_timeout_s = 6.0;     // stopped at a handoff without the next set: a failed handoff
  double max_blocked_s = 30.0;        // blocked this long in one spell: the traversal fails
  double reacquire_period_s = 0.4;    // lost markers of the current set are sought again this often
  double gap_max_m = 3.0;             // odometry replay bounds (distance, time)
  double gap_max_s = 30.0;
  double gap_speed_mps = 0.2;
  double gap_tolerance_m = 0.03;
  // A gap that ends the path ends at the goal: its last point to this.
  double gap_goal_tolerance_m = 0.004;
  double gap_goal_turret_rad = 0.002;
  // The trail frame: placed by sets of every marker's depth known, not on a
  // turn on the spot, conditioned at most this well (the servo law's
  // condition; at corridor's end wall, 16-24 gave turns 3.5 degrees off,
  // under 15 within 0.35), each such frame moving it this fraction of the
  // way to what the view says; its turn the median of the last
  // frame_turns such frames.
  double frame_max_condition = 15.0;
  // Sets conditioned worse than that but at most this well still tell the
  // distance along the key scene's optical axis (the scale of the markers;
  // what they cannot tell is a sideways step from a turn): once
  // frame_gap_min_views views placed the frame, they move it along that
  // axis only, by frame_blend, within frame_max_innovation_m, and only when
  // their heading is within frame_max_innovation_rad of the frame's turn
  // (else refused, counted in frame_views_refused, however many in a row: a
  // heading that far off is a sideways step read as a turn, and the
  // distance is off with it; corridor-end, seed 14, 3.96 cm, 1.33 without
  // them). From 4.3 m before corridor's end every set was conditioned
  // 18-37, and the final gap, placed by the frame carried that far by the
  // odometry, ended 2.5 cm long (corridor-end 2.82 cm; 1.55 with them).
  double frame_range_max_condition = 40.0;
  double frame_blend = 0.1;
  // The gaps that end the path follow the trail frame only when this many
  // views placed it and it puts the gap's end within this of where the
  // robot's own odometry, anchored at the gap's first key scene, puts it.
  int frame_gap_min_views = 10;
  double frame_gap_max_apart_m = 0.25;
  // Once frame_gap_min_views placed it, a view further than this from the
  // frame's carried position, or turned further from its turn, is refused,
  // up to this many in a row.
  double frame_max_innovation_m = 0.25;
  double frame_max_innovation_rad = 0.026;  // 1.5 degrees
  int frame_max_refused_in_row = 15;
  // Held for good when the odometry strays further than this from the
  // taught trail (0: never) over the last trail_back_m of it before the
  // target (and a gap's whole trail); short of it the base goes no faster
  // than it can stop from before the bound (servo.limits.max_trans_accel).
  // The trail frame is judged only once frame_gap_min_views views placed it
  // (from then on the gate refuses a view far from it); before, by where
  // the traversal began, carried by the odometry: the first view is taken
  // whole and ungated, and one tracker locked beside its marker put a right
  // path 0.55 m off (review H6 S20 #4). 0.75 m: at 7.5 Hz, seed 2,
  // l_corner's door-a (test_pipeline -tc='repeat: l_corner*') the law still
  // drives the base 0.62 m off towards the first leg's via-points (review
  // H6 #7; the damping that stops it fails that case: door-a 9.09 cm), and
  // the handoff 1.4 m early that read as 1.06 m off is now refused
  // (refind_max_apart_m); building_loop's failing goals drove 0.95 m off
  // into a wall.
  double max_off_trail_m = 0.75;
  double trail_back_m = 1.0;
  double default_depth_m = 12.0;      // a marker without a depth estimate (too little parallax while teaching: far)
  double default_depth_var = 36.0;
  double min_speed_mps = 0.08;        // floor under the taught speed bound
  double speed_margin = 1.25;         // over the taught speed
  // Taught this little translation towards a target: a turn on the spot,
  // where the servo law damps the base's sideways motion (side_damping).
  double on_the_spot_m = 0.05;
  double max_turret_correction_rad = 0.6;
  int max_markers = 64;
  // The schedule: SSD patches are what the repeater tracks; sets of this
  // many markers are preferred where they reach (an outlier or a lost
  // marker then leaves enough).
  int min_set_markers = 6;
  // While servoing, a set stays usable down to this many tracked points
  // (three fix the three planar degrees of freedom) before the robot blocks;
  // the schedule still asks C(s) of the key scenes.
  int min_tracked_points = 3;
};

enum class RepeatState : uint8_t { Idle, Repeating, Blocked, Arrived, Failed };
const char* repeat_state_name(RepeatState s);

struct RepeatStatus {
  RepeatState state = RepeatState::Idle;
  const char* reason = "";       // why blocked or failed, or what it is doing
  // Arrived by turning only (ServoOutput::turned_only): translating there
  // moved the base off or the error up, so the base may stand centimetres
  // off the goal's spot (navbench counts these: goals_heading_only).
  bool heading_only = false;
  uint32_t key_scene = 0;        // the last key scene reached
  uint32_t target = 0;           // the key scene servoed to now
  uint32_t goal = 0;             // the place's key scene
  std::size_t leg = 0;
  double pixel_error = 0.0;      // RMS, to the target
  double condition = 0.0;
  int tracked = 0;               // markers of the current set tracked now
  int handoffs = 0, handoff_failures = 0;
  double blocked_s = 0.0;        // stopped without a valid marker set, in total
  double gap_m = 0.0;            // driven open-loop in gaps, in total
  int turret_corrections = 0;    // open-loop turret turns towards predictions outside the image
  int predicted_finds = 0;       // markers found within a predictor window
  int unpredicted_finds = 0;     // ... without a prediction
  int rejected = 0;              // re-found markers dropped by the set's check
  int stuck = 0;                 // commanded-but-not-moving episodes
  int anchors = 0;               // convergences on a leg's first key scene by all its markers
  int leg_replays = 0;           // legs whose set was lost while blocked, their rest replayed by odometry
  // Sets found but refused (their key scene too far from where the
  // odometry or the trail frame puts the robot), each once however many
  // frames found it again.
  int sets_refused = 0;
  int events_dropped = 0;        // handoff events past events()' capacity (64), not kept
  int gaps_anchored = 0;         // final gaps not placed by the trail frame (too few views, or too far apart)
  double off_trail_m = 0.0;      // the odometry's distance from the taught trail now (0 until placed)
  double max_off_trail_m = 0.0;  // ... the most this traversal
  int frame_views = 0;           // frames whose view placed the trail frame
  int frame_views_refused = 0;   // ... and whose view was refused, too far from it
  double frame_turn_rad = 0.0;   // its turn: this run's turret angle minus the taught one, for one heading
};

struct HandoffEvent {
  double t_s = 0.0;
  std::size_t leg = 0;          // the leg handed over to
  uint32_t key_scene = 0;       // where (the leg's first key scene)
  Leg::Kind after = Leg::Servo; // what led to it
  bool ok = false;
  bool while_moving = false;
  int acquired = 0;             // markers of the new set found (carried ones included)
  double waited_s = 0.0;        // stopped while searching
  const char* outcome = "";
};

// A marker set found by a search and refused before the robot servoed on
// it (refusals()), and why.
struct RefusedSet {
  double t_s = 0.0;
  std::size_t leg = 0;          // the leg whose set it is
  uint32_t key_scene = 0;       // the set's key scene (the leg's first)
  bool while_moving = false;    // found while servoing (else by blocked mode's look-ahead)
  double apart_m = 0.0;         // the odometry's distance of the robot from that key scene
  const char* why = "";
};

struct RepeatOutput {
  VelocityCommand command;  // hold unless repeating
  const RepeatStatus* status = nullptr;
};

class Repeater {
 public:
  Repeater(const mapstore::Map& map, const CameraModel& camera, RepeatConfig config = {});

  // The directive: the robot is viewing `current` (a key scene id); go to
  // `place`. Empty on success, else why it is refused.
  std::string start(uint32_t current, const std::string& place);
  // One camera frame (CV_8UC1) with the odometry of that moment and the
  // predictor's latest answer (nullptr or key_scene 0: none). navd passes
  // what its predictor thread returned; the in-process closed loop runs
  // predict_markers on the previous frame's predictor_input() itself, so
  // both feed the same MarkerPredictions.
  RepeatOutput step(const cv::Mat& grey, uint64_t frame_seq, const OdometrySample& odometry, double t_s,
                    const MarkerPredictions* predictions = nullptr);
  void stop();
  // What the predictor needs after this frame: the key scene searched in
  // now (the target, or the leg's first while acquiring), its markers with
  // the map's depths, and which of them are tracked (their pixels in level
  // coordinates). key_scene 0 when not repeating.
  void predictor_input(PredictorInput& in) const;

  const RepeatStatus& status() const { return status_; }
  // The first 64; later ones are counted (RepeatStatus::events_dropped).
  const std::vector<HandoffEvent>& events() const { return events_; }
  // Sets refused before servoing, one entry per leg and key scene in a row
  // (a look-ahead retried every reacquire_period_s is said once).
  const std::vector<RefusedSet>& refusals() const { return refusals_; }
  const Path& path() const { return path_; }
  const Schedule& schedule() const { return schedule_; }
  // The last frame's servo points (level coordinates, goal, depth, weight).
  const std::vector<ServoPoint>& servo_points() const { return points_; }

 private:
  enum class Mode : uint8_t { Idle, Acquire, Servo, Blocked, Gap, Done };
  struct Track {
    uint32_t id = 0;
    bool live = false;
    bool wanted = false;  // in the current (or next) set
    cv::Point2f pos, prev_pos;
    bool prev_live = false;  // tracked in the previous frame too (prev_pos valid)
    // Where it was last tracked while servoing, and the odometry then.
    bool held = false;
    cv::Point2f held_pos;
    cv::Point3d held_odo;  // x, y, turret
    float residual_px = 0.0f;
    cv::Mat tmpl;  // the stored template, CV_8UC1, for searches (made at the Repeater's construction)
    SsdPatchTracker tracker;
  };
  struct ViewShift {
    cv::Point2f shift{0, 0};
    float sigma = 0.0f;
    bool known = false;
  };

  const mapstore::KeyScene& scene_at(std::size_t step) const;
  // Calls f(x, y, turret) at each taught point after path step `from` up to
  // step `to`: each step's trail, then its key scene (a replay's trail).
  template <typename F>
  void taught_points(std::size_t from, std::size_t to, F&& f) const;
  const mapstore::Marker* stored(const mapstore::KeyScene& k, uint32_t id) const;
  void begin_leg(std::size_t leg, double t_s, bool while_moving);
  std::size_t next_servo_leg(std::size_t after) const;  // legs_.size() when none
  // The offset of the current view from key scene `k` by the live markers.
  ViewShift offset_from(const mapstore::KeyScene& k) const;
  // Seeks the markers `ids` (positions in key scene k) not yet live, each in
  // the predictor's window when it has one, else around its position moved
  // by `p`; returns how many of them are live after it.
  int acquire(const std::vector<uint32_t>& ids, const mapstore::KeyScene& k, const ViewShift& p,
              bool predicted_only = false);
  // The window of a lost marker at where it was last tracked while
  // servoing: false when it has none or the robot has moved too far since.
  bool held_window(const Track& t, cv::Point2f& centre, float& radius) const;
  bool find_patch(const cv::Mat& tmpl, cv::Point2f predicted, float radius, double min_ncc, cv::Point2f& found) const;
  // The predictor's window for marker `id` of key scene k: false when there
  // is no usable prediction.
  bool predicted_window(uint32_t id, const mapstore::KeyScene& k, cv::Point2f& centre, float& radius) const;
  // The check of a small set (ids, in key scene k): while one live marker
  // lies further from where the others and the map put it than the gate,
  // the worst is dropped. Returns how many were dropped; `checked` says
  // whether every live marker of the set was checked (the set large enough
  // to need none, or three live markers with a depth in k and none
  // without).
  int verify(const std::vector<uint32_t>& ids, const mapstore::KeyScene& k, bool* checked = nullptr);
  // verify() of leg L's set in its first key scene, then in its first target
  // when the first key scene could not check every live marker.
  int verify_leg(const Leg& L);
  // Commanded translation the odometry does not show.
  bool stuck(const VelocityCommand& cmd, double t_s);
  Track* track_of(uint32_t id);
  Track* free_track();
  bool servoable(const std::vector<uint32_t>& ids);
  VelocityCommand servo(double t_s);
  VelocityCommand replay(double t_s);
  // Replays the current leg's taught trail from path step from_step (every
  // step after it), driving at most budget_m, anchored where the robot stood
  // there in this run's odometry (`anchor`: x, y, turret) and turned by that
  // turret against the taught one.
  void begin_replay(double budget_m, cv::Point3d anchor, double t_s, std::size_t from_step);
  void record_handoff(double t_s, bool ok, const char* outcome, int acquired);
  // The robot's distance from the key scene at path step `step`: by the
  // trail frame when frame_gap_min_views views placed it for that key
  // scene's sequence; else by the odometry since the key scene last reached
  // (reached_odo_), taken as standing there then (along the path when the
  // two are of different sequences).
  double odometry_apart(std::size_t step) const;
  // The next leg's set (`next`), found by a search: true when it may be
  // servoed on; else it is refused, logged, and its markers not of the
  // current leg are dropped.
  bool plausible(std::size_t next, double t_s, bool while_moving);
  void fail(const char* reason);
  double speed_bound(std::size_t from, std::size_t to) const;
  // The trail frame from this frame's solution for target key scene K;
  // range_only: along K's optical axis only (frame_range_max_condition).
  void place_frame(const ServoSolution& s, const mapstore::KeyScene& K, bool range_only);
  // The odometry's position in the taught sequence's frame; false before
  // the trail frame is placed for that sequence.
  bool taught_position(uint32_t sequence, cv::Point2d& at) const;

  const mapstore::Map& map_;
  CameraModel camera_;
  RepeatConfig config_;
  ServoLaw law_;
  Path path_;
  Schedule schedule_;
  RepeatStatus status_;
  std::vector<HandoffEvent> events_;
  std::vector<RefusedSet> refusals_;
  std::size_t refused_leg_ = 0;     // the set refused last (plausible()), to count each once
  uint32_t refused_key_scene_ = 0;

  Mode mode_ = Mode::Idle;
  std::size_t leg_ = 0, target_ = 0;  // target_: index into path_.steps
  double mode_since_s_ = 0.0, last_t_s_ = 0.0, last_search_s_ = -1e9;
  double final_phase_since_s_ = -1.0;  // when the goal's final phase began (-1: not yet)
  bool pending_handoff_ = false;      // a handoff's acquisition is under way
  double handoff_started_s_ = 0.0;
  ViewShift acquire_base_;      // the view's offset when the leg began
  double acquire_turret_ = 0.0;  // the turret then
  cv::Point3d reached_odo_;      // the odometry (x, y, turret) as the leg began or its last via-point was passed
  bool turning_ = false;
  double turret_goal_ = 0.0;
  bool handoff_while_moving_ = false;
  Leg::Kind handoff_after_ = Leg::Servo;
  bool handoff_failed_logged_ = false;

  // The frame being processed.
  const cv::Mat* grey_ = nullptr;
  ImagePyramid pyramid_;
  OdometrySample odo_;
  uint64_t frame_seq_ = 0;
  const MarkerPredictions* predictions_ = nullptr;  // usable for this frame, else nullptr
  cv::Point2f frame_motion_{0, 0};  // median image motion of the tracked markers since the last frame
  uint32_t search_scene_ = 0;       // the key scene acquire() last sought markers in
  KeyScenePredictor verifier_;
  KnownScene verify_scene_;

  // Commanded-but-not-moving: the translation commanded and the odometry's
  // position, sampled each frame over stuck_window_s.
  struct MotionSample {
    double t_s = 0.0, commanded_m = 0.0;
    cv::Point2d at;
  };
  std::vector<MotionSample> motion_;  // ring, sized at construction
  std::size_t motion_head_ = 0, motion_count_ = 0;
  double commanded_m_ = 0.0;          // integrated |trans| commanded
  double last_trans_mps_ = 0.0;
  double stuck_until_s_ = -1.0;

  std::vector<Track> tracks_;
  std::vector<uint32_t> goal_markers_;  // the goal key scene's SSD markers, sorted
  std::vector<uint32_t> anchor_markers_;  // the leg's first key scene's, while anchoring_
  bool anchoring_ = false;
  std::vector<ServoPoint> points_;
  // A stored template at the key scene's scale: a view of scaled_buf_,
  // made for the largest scale at construction.
  cv::Mat scaled_buf_, scaled_;
  Scene servo_scene_;  // servoable()'s, reused
  mutable NccScratch ncc_;  // find_patch()'s sums and scores, for windows up to the image

  // The trail frame: this run's odometry position `odo` is `taught` in the
  // sequence's odometry; a heading differs by `turn` (this run's minus the
  // taught), the median of the ring `turns`.
  struct TrailFrame {
    uint32_t sequence = 0;  // 0: not placed
    bool by_view = false;   // placed by a view, not only where the traversal began
    cv::Point2d odo, taught;
    double turn = 0.0;
    static constexpr int kTurns = 256;
    std::array<float, kTurns> turns{};
    int turn_count = 0, turn_head = 0;
    int refused_in_row = 0;
  };
  TrailFrame frame_;
  TrailFrame start_frame_;  // the robot where the traversal began, carried by the odometry
  // The odometry's position in the taught sequence's frame by frame f; false
  // unless f is placed for that sequence.
  bool taught_position(const TrailFrame& f, uint32_t sequence, cv::Point2d& at) const;
  // Distance of the odometry from the taught trail by frame f from path
  // step `from` (and trail_back_m before `around`) to just past `around`;
  // negative when unknown.
  double off_trail(const TrailFrame& f, std::size_t from, std::size_t around) const;
  // Across a join the trail frame the off-trail hold judges by is carried
  // into the other sequence's odometry (both frame_ and start_frame_,
  // counted as placed by no view, so the new sequence's first view is taken
  // whole and gated as at the start): else the hold had no frame there until
  // a well-conditioned view placed one.
  void carry_across(const Leg& join);
  // The frame the off-trail hold (and carry_across) judges by: frame_ once
  // frame_gap_min_views views placed it, else where the traversal began.
  const TrailFrame& judged_frame() const;
  bool off_trail_hold_ = false;
  char off_trail_reason_[96] = "";

  // Gap replay: the taught trail in the current odometry frame.
  std::vector<cv::Point3d> gap_path_;  // x, y, turret
  std::size_t gap_next_ = 0;
  double gap_start_s_ = 0.0, gap_driven_m_ = 0.0;
  double gap_budget_m_ = 0.0;  // this replay's distance bound
  double blind_m_ = 0.0;       // driven open-loop since a view last corrected the robot (a target passed or reached)
  cv::Point2d gap_last_;
  char gap_reason_[112] = "";
};

}  // namespace pipeline
