// Teaching, the paper's Figure 1: turning the stream of tracked scenes of a
// guided run into key scenes, sequences, locations and places.
// - KeySceneSelector applies the scene-change rule with hysteresis: a marker
//   *appears* after N consecutive tracked frames and *disappears* after M
//   lost ones, so flicker never makes a key scene. When one appears the
//   current scene is recorded; when one disappears, the last scene that
//   still held it (M frames back, kept in a preallocated history).
// - MapBuilder is the Figure 1 state machine over those scene changes:
//   unfamiliar append, convergence (proposed by equivalence, confirmed by the
//   operator unless teach.auto_confirm_score allows), familiar following,
//   divergence, MARK and stop. Every edit goes to the Map and, in the same
//   order, to a MapEditSink (navd: the journal).
// - Teacher runs it all per frame: acquires markers (rectangles, SSD
//   patches, colour patches) in the image cells that have none, tracks them,
//   estimates the depth of what it tracks from the odometry baseline, and
//   feeds the tracked scene through the selector into the builder.
// Single-threaded and deterministic; time and odometry are passed in.
#pragma once

#include <opencv2/core.hpp>

#include <array>
#include <cstdint>
#include <functional>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "map_store/model.hpp"
#include "pipeline/camera_model.hpp"
#include "pipeline/colour_tracker.hpp"
#include "pipeline/map_edit_sink.hpp"
#include "pipeline/marker_search.hpp"
#include "pipeline/messages.hpp"
#include "pipeline/ncc.hpp"
#include "pipeline/rectangle_tracker.hpp"
#include "pipeline/scene.hpp"
#include "pipeline/ssd_tracker.hpp"

namespace pipeline {

struct TeachConfig {
  int appear_frames = 3;     // consecutive tracked frames before a marker appears
  int disappear_frames = 3;  // consecutive lost frames before it disappears
  std::size_t max_markers = 64;           // markers followed at once (the rest are ignored)
  double propose_score = 0.3;             // equivalence score at which a convergence is proposed
  std::optional<double> auto_confirm_score;  // teach.auto_confirm_score: merge unasked at or above (default off)
  int loop_min_gap = 3;                   // key scenes of the sequence being recorded too recent to loop back to
  double loop_min_travel_m = 0.0;         // ... and those less than this travel ago (odometry)
  // Familiar: scene-steps ahead of s_i a view may match (a key scene the
  // matcher cannot recognise in itself is no step), and the unmatched scene
  // changes in a row that diverge (views that cannot recognise themselves
  // do not count).
  int follow_lookahead = 1;
  int diverge_after = 1;
  // Of those unrecognisable key scenes, how many in a row the look passes
  // (a turn on the spot on the loop made 3): past that a view could match a
  // look-alike far ahead, and the map would skip the path actually taken.
  int follow_poor_max = 4;
  double odometry_step_m = 0.1;           // subsampling of the odometry trail between key scenes
  int thumbnail_width = 64, thumbnail_height = 48;
  // Of the thumbnail codec (map_store/thumbnail.hpp). Measured on the
  // corridor route's 59 key scenes (320 x 240 at 5 fps): 789 B each at 75,
  // 625 at 50, 439 at 40 (NCC 0.980 with the decoding at 75), 300 at 20:
  // the thumbnails were half of a taught map's bytes.
  int thumbnail_quality = 40;
  // Room made for this many more key scenes, so that recording them never
  // allocates in the tracking loop. The map's and the builder's lists (the
  // sequence being recorded among them) are reserved at a run's first key
  // scene; each key scene's own storage when the builder is made (navd: at
  // teach start, on RouteNavigator's worker): its markers list (up to
  // reserve_markers), its thumbnail's pixels and coded bytes, its trail (up
  // to reserve_trail_samples), the builder's copy of its scene, and the
  // stored descriptors of new markers, reserve_new_patches SSD templates
  // (of reserve_template_px) and reserve_new_colour_patches histograms (of
  // reserve_histogram_bins) per key scene (the Teacher sets the sizes from
  // its trackers, and makes as many of its own descriptors). A
  // marker seen again shares its descriptor (mapstore::SharedBuffer), so
  // only new markers need one. Past any of it storage is allocated as
  // before, in the tracking loop: MapBuilder::past_reserve() counts the key
  // scenes recorded so (TeachStep::past_reserve; navd notes the first).
  // 2048 is some 370 m of route at 5.5 key scenes per metre, and about
  // 44 MB made at teach start (4096: 88 MB, 1 s on a loaded test machine,
  // most of it the first touch of the pages).
  std::size_t reserve_key_scenes = 2048;
  std::size_t reserve_markers = 16;         // the Teacher tracks 8 patches, 4 rectangles, 4 colour patches
  std::size_t reserve_trail_samples = 32;   // 3.2 m between key scenes at odometry_step_m
  // The corridor route taught through navd (test_rt_paths): 1.8 new SSD
  // markers per key scene, fewer colour patches.
  double reserve_new_patches = 2.0, reserve_new_colour_patches = 0.5;
  std::size_t reserve_template_px = 21 * 21;
  std::size_t reserve_histogram_bins = 30 * 32;
  SceneConfig scene;
};

// One camera frame as teaching sees it.
struct TeachFrame {
  uint64_t seq = 0;
  double stamp_s = 0.0;
  std::string_view file;  // the image's file name when taught from a recording
  mapstore::Pose pose;    // odometry
  const cv::Mat* grey = nullptr;  // CV_8UC1 image for the thumbnail; may be null
};

// A scene together with the frame it was seen in and its thumbnail.
struct ViewedScene {
  Scene scene;  // the confirmed markers tracked in that frame
  uint64_t frame_seq = 0;
  double stamp_s = 0.0;
  std::string file;
  mapstore::Pose pose;
  cv::Mat thumbnail;  // CV_8UC1, thumbnail_width x thumbnail_height, or empty
};

class KeySceneSelector {
 public:
  struct Change {
    mapstore::Reason reason;
    const ViewedScene* viewed;  // valid until the next step()
  };

  explicit KeySceneSelector(const TeachConfig& config = {});
  // One frame's tracked markers (untracked ones count as lost). Returns the
  // scene changes this frame caused, oldest scene first (at most two).
  std::span<const Change> step(const Scene& tracked, const TeachFrame& frame);
  // The stable scene of the last frame.
  const ViewedScene& current() const;
  void reset();

 private:
  struct Follow {
    uint32_t id = 0;
    int run = 0;   // consecutive frames tracked
    int lost = 0;  // consecutive frames not tracked
    bool confirmed = false;
    bool seen = false;
  };
  const ViewedScene& back(int frames) const;  // 0 = this frame

  TeachConfig config_;
  std::vector<Follow> follows_;       // capacity max_markers, never reallocated
  std::vector<ViewedScene> history_;  // ring of disappear_frames + 1
  std::size_t head_ = 0;
  uint64_t frames_ = 0;
  uint64_t last_emitted_frame_ = 0;  // frame count (from 1) of the last scene recorded
  std::array<Change, 2> changes_{};
};

// s_viewed = s_i: a score in 0..1 and whether it counts (pipeline::equivalent by default).
using SceneMatcher = std::function<Equivalence(const Scene& viewed, const Scene& key)>;

// While following a taught sequence: is the taught key scene `key_scene`
// (its markers `key`) in view now? The Teacher re-finds the key scene's own
// markers in the current frame (KeySceneFinder below); none: only the
// viewed scene's markers are compared.
using KeySceneFinder = std::function<Equivalence(uint32_t key_scene, const Scene& key)>;

// The depth the builder stores with a key scene's marker (Teacher: from the
// odometry baseline); none: every depth is unknown.
using DepthSource = std::function<mapstore::DepthEstimate(const Marker& m, const ViewedScene& viewed)>;

// A convergence waiting for the operator: the key scene just recorded looks
// like `candidate`.
struct Proposal {
  uint32_t viewed = 0;
  uint32_t candidate = 0;
  float score = 0.0f;
};

class MapBuilder {
 public:
  // Continues `map` (empty for a first run); `sink` may be null.
  MapBuilder(mapstore::Map& map, MapEditSink* sink, const TeachConfig& config = {}, SceneMatcher matcher = {});

  // Per frame: the odometry, subsampled into the trail to the next key scene.
  void odometry(double t_s, const mapstore::Pose& pose);
  // A scene change (from KeySceneSelector), or the guide's JUNCTION.
  void scene_change(const ViewedScene& viewed, mapstore::Reason reason);
  // MARK: the place names a key scene recorded where the robot stands. While
  // following a taught sequence that key scene starts a spur from s_i (see
  // mark_on_spur), and the follow goes on.
  void mark(const std::string& name, const ViewedScene& viewed);
  // Stop teaching: the current scene ends the sequence being recorded.
  void stop(const ViewedScene& viewed);

  const std::optional<Proposal>& proposal() const { return proposal_; }
  void confirm();  // the operator accepts the proposal: a convergence
  void reject();   // the operator rejects it: nothing merges

  bool familiar() const { return familiar_; }
  const std::vector<uint32_t>& possible() const { return possible_; }  // P (when familiar)
  uint32_t recording() const { return s_new_; }  // S_new's id (0 before the first key scene)
  // The key scene the robot is at: while familiar the place marked since
  // the last one matched on the followed sequence, else that one; else the
  // last one recorded (0: none yet). A teach stopped at a place marked
  // while following ends there, not at s_i up to half a metre away.
  uint32_t viewing() const { return familiar_ ? (marked_ != 0 ? marked_ : s_i_) : last_recorded_; }
  const mapstore::Map& map() const { return map_; }
  // Key scenes this builder recorded with storage the reserve could not
  // supply (TeachConfig::reserve_key_scenes and its bounds): each allocated
  // in the tracking loop.
  std::size_t past_reserve() const { return past_reserve_; }
  void set_depth_source(DepthSource depth) { depth_ = std::move(depth); }
  void set_finder(KeySceneFinder finder) { finder_ = std::move(finder); }

 private:
  uint32_t record(const ViewedScene& viewed, mapstore::Reason reason);
  void converge(uint32_t viewed, uint32_t s_i);
  void diverge(const ViewedScene& viewed, mapstore::Reason reason);
  void leave_followed();  // diverge at s_i with the unmatched views
  // s_i becomes a choice point and S_new = (s_i) starts there, with room
  // for its key scenes (a divergence, or a MARK's spur).
  void branch_at_s_i();
  uint32_t mark_on_spur(const ViewedScene& viewed);
  bool on_open_spur(uint32_t key_scene) const;
  void split_at(uint32_t key_scene);
  void add_to_location(uint32_t key_scene, std::optional<uint32_t> other, mapstore::LocationKind kind);
  // s⁺ for s = key_scene and its equivalents, into `next` (its room reused).
  void successors(uint32_t key_scene, std::vector<uint32_t>& next);
  void keep_unmatched(const ViewedScene& viewed, mapstore::Reason reason);
  void start_sequence();
  const Scene* scene_of(uint32_t key_scene) const;
  bool recognisable(uint32_t key_scene) const;
  bool has_marker(uint32_t marker) const;  // an earlier key scene holds it
  void reserve_room();                     // TeachConfig::reserve_key_scenes, once per run
  void reserve_storage();                  // ... each key scene's own storage, when made
  void reserve_sequence(uint32_t sequence);  // ... for a sequence this run records into

  mapstore::Map& map_;
  MapEditSink* sink_;
  TeachConfig config_;
  SceneMatcher matcher_;
  DepthSource depth_;
  KeySceneFinder finder_;
  struct KeySceneMarkers {
    uint32_t id = 0;
    Scene scene;
    // The matcher finds the scene equivalent to itself (-1: not asked yet;
    // asked only while following).
    mutable int8_t recognisable = -1;
  };
  std::vector<KeySceneMarkers> scenes_;  // every key scene's markers, for matching
  // Each key scene's own storage, made ahead (TeachConfig::reserve_*):
  // record() takes one of each it needs.
  struct Storage {
    std::vector<std::vector<mapstore::Marker>> markers;
    std::vector<std::vector<Marker>> scenes;
    std::vector<std::vector<uint8_t>> thumbnails, coded;
    std::vector<mapstore::Trail> trails;
    std::vector<mapstore::SharedBuffer<uint8_t>> templates;
    std::vector<mapstore::SharedBuffer<float>> histograms;
  } storage_;
  uint32_t s_new_ = 0;
  uint32_t last_recorded_ = 0;
  bool s_new_started_ = false;
  bool familiar_ = false;
  uint32_t s_i_ = 0;  // the last matched key scene while familiar
  // The sequence (s_i, place, ...) a MARK while following began, until the
  // follow moves on past s_i or the run leaves the followed sequence; 0: none.
  uint32_t spur_ = 0;
  // The place a MARK while following recorded, until the follow moves on;
  // read only while familiar, and every way back to following clears it.
  uint32_t marked_ = 0;
  std::vector<uint32_t> possible_;
  std::optional<Proposal> proposal_;
  // Familiar: the views matching nothing yet, the first unmatched_count_
  // of these slots, each a deep copy (the selector's ring is overwritten):
  // slots made with the builder are reused, so keeping a view allocates
  // nothing while there are as many as kUnmatchedSlots.
  static constexpr std::size_t kUnmatchedSlots = 16;
  std::vector<std::pair<ViewedScene, mapstore::Reason>> unmatched_;
  std::size_t unmatched_count_ = 0;
  int unmatched_evidence_ = 0;  // of those, the views recognisable at all
  // scene_change's look-ahead while familiar (see there), and successors()'s
  // equivalents: room made with the builder.
  std::vector<uint32_t> candidates_, step_, next_, successors_, equivalents_;
  std::vector<std::pair<uint32_t, int>> through_;
  mapstore::Trail trail_;
  std::vector<uint32_t> recent_;  // scene_change's scratch: key scenes too recent to loop back to
  bool reserved_ = false;
  std::size_t recorded_ = 0, past_reserve_ = 0;  // key scenes recorded by this builder; past the reserve
  uint32_t next_key_scene_ = 1, next_sequence_ = 1, next_location_ = 1;
};

// ---------------------------------------------------------------- depth

// The camera's planar pose on the floor (CONTRACTS.md, "Planar poses"): the
// odometry's x, y and turret heading, moved forward by the camera's offset on
// the turret.
struct FloorCamera {
  double x_m = 0.0, y_m = 0.0, heading_rad = 0.0;
};
FloorCamera floor_camera(const mapstore::Pose& odometry, double mount_forward_m);

struct DepthConfig {
  double pixel_sigma_px = 0.5;    // image noise of a tracked point
  double min_baseline_m = 0.15;   // camera travel between the two sightings
  double min_parallax_deg = 1.0;  // angle between the two rays
  double max_relative_sd = 0.3;   // depth standard deviation over depth beyond this: unknown
};

// A point seen at level coordinates `a` (CameraModel::level) from camera
// `ca`, and at `b` from `cb`: the two rays meet in the floor plane. Returns
// the depth along cb's optical axis and the height above cb's centre
// (metres, up positive; a point below the camera is negative), with their
// variances from pixel noise (focal_px converts it to level units);
// `known` is false when the baseline or the parallax is too small, the rays
// meet behind either camera, or the depth is too uncertain.
mapstore::DepthEstimate triangulate(const FloorCamera& ca, cv::Point2d a, const FloorCamera& cb, cv::Point2d b,
                                    double focal_px, const DepthConfig& config = {});

// ---------------------------------------------------------------- teacher

struct TeacherConfig {
  // A marker appears after 8 tracked frames (half a second at 15 fps):
  // patches that die sooner never make key scenes.
  // A loop comes back after 4 m at least: nearer key scenes of the sequence
  // being recorded are never proposed (the guide stopping at a place would
  // otherwise be asked about the scene it just recorded).
  TeachConfig teach = [] {
    TeachConfig t;
    t.appear_frames = 8;
    t.loop_min_travel_m = 4.0;
    // Following a taught sequence: its key scenes were made at other
    // places than this run's, so look three steps ahead, and leave it only
    // when two scene changes in a row match none of them.
    t.follow_lookahead = 3;
    t.diverge_after = 4;
    return t;
  }();
  // Point markers: SSD patches chosen per image cell (patches_per_cell at a
  // time) in cells that hold no tracked point marker, all at once when fewer
  // than refill_below are tracked (or C(s) is false): markers that appear
  // together make one key scene, not one each. Every marker's end makes a
  // key scene too, so fewer, longer-lived markers make fewer key scenes;
  // measured on the corridor route (navmap teach, 15 fps): 24 patches
  // refilled below 8, 8.1 key scenes per metre; these defaults, 4.5.
  int grid_cols = 3, grid_rows = 3;
  int patches_per_cell = 1;
  int max_patches = 8;  // SSD patches tracked at once
  int refill_below = 5;
  // When a point marker is lost, those within this of the image border
  // (beyond their half size) are let go with it: one key scene, not several.
  double exit_margin_px = 48.0;
  double min_separation_px = 18.0;  // a new point marker this close to a tracked one is not taken
  int cell_retry_frames = 8;  // a cell where nothing was found is searched again after this many frames
  // Rectangles and colour patches: one part of the image's search a frame,
  // on landmark_period - 1 frames of every landmark_period (every frame
  // while C(s) is false). The parts, in turn: the rectangle finder in each
  // of landmark_bands overlapping vertical bands (landmark_band_width of the
  // image's width, spread evenly), then the colour blobs in the whole image.
  // The finder costs about as its window's area: over the whole image every
  // 5th frame it made those frames the slowest (4 ms of 7; navbench step).
  // A rectangle within landmark_band_margin_px of a band's inner edge is
  // left to the band it lies well inside (any up to 0.4 of the width less
  // two margins lies so in one): the finder's view of it ends there.
  // landmark_bands 1: the whole image. Three bands (0.6 wide) cut teaching's
  // step p99 (8.5 to 5.9 ms) but the map they taught lost corridor-end's
  // repeat (409 cm short, "no valid marker set found"; 2.6 cm with one band
  // and the doubling refind below: navbench repeat --world corridor.yaml
  // --place corridor-end), so one band stays the default until that is known.
  int landmark_period = 5;
  int landmark_bands = 1;
  double landmark_band_width = 0.6;
  double landmark_band_margin_px = 24.0;
  int max_rectangles = 4, max_colour_patches = 4;
  // What the builder's proposals ask of two scenes (without `matcher`). A
  // place seen again is tracked through other patches than the first time,
  // so fewer are shared than C(s) asks of one scene: three consistent pairs
  // propose; the operator (or teach.auto_confirm_score) decides.
  EquivalenceConfig equivalence = [] {
    EquivalenceConfig e;
    e.min_matched_markers = 3;
    return e;
  }();
  // Following a taught sequence (familiar), a scene change is matched
  // against the taught key scenes by re-finding their own SSD markers in
  // the frame: each stored template, at the key scene's scale times
  // 1/refind_scale_step, 1 and refind_scale_step, searched within
  // refind_radius (of the image width) of where it was taught; found at
  // NCC >= refind_min_ncc. A second run tracks other patches than the
  // first, so its own markers rarely match the taught ones.
  bool refind = true;
  double refind_radius = 0.15;
  double refind_scale_step = 1.15;
  double refind_min_ncc = 0.8;
  MarkerSearchConfig search;  // its max_* limit what one search returns
  // Teaching does not hold a patch's scale through a one-frame jump
  // (held_ncc_loss off). Held, a patch looming fast keeps a stale scale for
  // a few frames and is lost; in test_route_navigator's closed loop that
  // loss, just before a MARK, left the place's key scene with one marker and
  // the repeat 6.2 cm short. MARK now records every tracked marker, yet with
  // the scale held the same loop still ends 2.0 cm off (limit 2), so it
  // stays off for teaching. Repeating holds it.
  SsdTrackerConfig ssd = [] {
    SsdTrackerConfig c;
    c.held_ncc_loss = -1.0;
    return c;
  }();
  // A lost rectangle is sought only within its own width of where it was
  // (refind_growth 0), not in a window doubling per lost frame up to the
  // whole image (the tracker's default): teaching lets it go after
  // disappear_frames anyway, and the whole-image acquisition takes it up
  // again as a new marker. The doubling made the teaching step's slowest
  // frames, two or three whole-image finds in one (7-14 ms; navbench step
  // --teach-only: CPU p99 9.7 to 7.4 ms, every closed-loop goal reached).
  RectangleTrackerConfig rectangle = [] {
    RectangleTrackerConfig c;
    c.refind_growth = 0.0;
    return c;
  }();
  ColourTrackerConfig colour;
  DepthConfig depth;
  // Time each stage of step() on the thread's CPU clock (navbench step);
  // off, step() reads no clock.
  bool time_stages = false;
};

// Where one teaching step's time went: thread CPU milliseconds per stage
// (all zero unless TeacherConfig::time_stages).
struct TeachStageTimes {
  enum Stage : std::size_t {
    Pyramid,          // the SSD trackers' image pyramid
    TrackPatches,     // SSD patches (and the exit-margin and overlap rules)
    TrackRectangles,  // RectangleTracker per rectangle
    TrackColour,      // ColourPatchTracker per colour patch
    Gather,           // the tracked scene and points, C(s)
    AcquirePoints,    // patch selection in cells without a point marker
    AcquireLandmarks, // MarkerSearch for rectangles and colour patches
    Select,           // KeySceneSelector: hysteresis, history, thumbnail
    Build,            // MapBuilder: key scene recording, matching, proposals
    Refind,           // of Build: re-finding taught markers while familiar
    kStages
  };
  static constexpr std::array<const char*, kStages> names = {
      "pyramid", "track_patches", "track_rectangles", "track_colour", "gather",
      "acquire_points", "acquire_landmarks", "select", "build", "refind"};
  std::array<float, kStages> ms{};
};

// What one frame of teaching produced, for the stages after it. Pointers
// stay valid until the next call on the Teacher.
struct TeachStep {
  TrackedPoints points;       // SSD centres, colour centres, then rectangle corners
  const Scene* scene = nullptr;  // every marker tracked in this frame (appeared or not)
  bool servoable = false;     // C(scene)
  int patches = 0, rectangles = 0, colour_patches = 0;  // tracked now
  int acquired = 0, lost = 0;                          // this frame
  bool searched = false;                               // MarkerSearch ran this frame
  std::optional<Proposal> proposal;                    // the oracle's pending question
  std::span<const uint32_t> recorded;                  // key scenes recorded by this call
  TeachStageTimes times;                               // step() only (zeros otherwise)
  // So far, key scenes recorded with storage the reserve could not supply
  // (MapBuilder::past_reserve) plus new markers' descriptors the Teacher's
  // pools could not: each allocated in the tracking loop (TeachConfig's
  // reserve_*). past_reserve_began: this call made the first.
  std::size_t past_reserve = 0;
  bool past_reserve_began = false;
};

class Teacher {
 public:
  // Continues `map` (empty for a first run) through `sink` (the journal;
  // may be null). Marker ids continue after the largest in the map.
  Teacher(mapstore::Map& map, MapEditSink* sink, const CameraModel& camera, const TeacherConfig& config = {},
          SceneMatcher matcher = {});
  Teacher(const Teacher&) = delete;  // the builder's depth source points back here
  Teacher& operator=(const Teacher&) = delete;

  // One frame: grey CV_8UC1 of the camera's size; bgr CV_8UC3 or empty (no
  // colour patches); frame carries the sequence number, stamp, odometry and
  // file name (its grey pointer is ignored: the thumbnail is taken from grey).
  const TeachStep& step(const cv::Mat& grey, const cv::Mat& bgr, TeachFrame frame);

  // The guide's buttons, delegating to the builder on the current scene.
  const TeachStep& mark(const std::string& name);
  const TeachStep& junction();
  const TeachStep& stop();
  const TeachStep& confirm();
  const TeachStep& reject();
  const std::optional<Proposal>& proposal() const { return builder_.proposal(); }

  const MapBuilder& builder() const { return builder_; }
  const mapstore::Map& map() const { return builder_.map(); }
  const ViewedScene& current() const { return selector_.current(); }
  const TeacherConfig& config() const { return config_; }
  // The depth the builder stores for a marker of `viewed` (see triangulate).
  mapstore::DepthEstimate depth_of(const Marker& m, const ViewedScene& viewed) const;
  // The taught key scene's SSD markers re-found in the last frame (at their
  // found positions), compared with the key scene (config.equivalence);
  // whether and how well only, without the pairs.
  Equivalence refind(uint32_t key_scene, const Scene& key);

 private:
  // The builder's matcher: config.equivalence on scratch kept here; the
  // builder reads only whether and how well, so no pairs are returned.
  Equivalence match(const Scene& viewed, const Scene& key);
  struct Sighting {  // a marker's first sighting, for depth
    uint32_t id = 0;
    FloorCamera camera;
    cv::Point2d point;                     // level coordinates of its position
    std::array<cv::Point2d, 4> corners{};  // and of its corners (rectangles)
  };
  struct PatchSlot {
    bool active = false;
    Marker marker;
    SsdPatchTracker tracker;
    Sighting first;
  };
  struct RectangleSlot {
    RectangleSlot(RectangleFinder& finder, const RectangleTrackerConfig& c) : tracker(finder, c) {}
    bool active = false;
    int lost = 0;  // consecutive frames not re-found
    Marker marker;
    RectangleTracker tracker;
    Sighting first;
  };
  struct ColourSlot {
    bool active = false;
    Marker marker;
    ColourPatchTracker tracker;
    Sighting first;
  };

  void track(const cv::Mat& grey, const cv::Mat& bgr);
  void acquire(const cv::Mat& grey, const cv::Mat& bgr, const FloorCamera& cam);
  void acquire_points(const cv::Mat& grey, const FloorCamera& cam, bool starved);
  void acquire_landmarks(const cv::Mat& grey, const cv::Mat& bgr, const FloorCamera& cam, bool starved);
  void retire(const Sighting& s);
  Sighting sighting(uint32_t id, const FloorCamera& cam, const MarkerState& st) const;
  const Sighting* first_sighting(uint32_t id) const;
  bool near_point_marker(cv::Point2f p) const;
  void gather();
  const ViewedScene& marked_view();
  void begin_step();
  void note_recorded(std::size_t before);
  void finish_step();
  // TeacherConfig::time_stages: the CPU time since the last lap goes to `stage`.
  void lap(TeachStageTimes::Stage stage);

  // New markers' descriptors, made with the Teacher (TeachConfig's
  // reserve_new_*): a new marker takes one that no key scene, view or slot
  // holds any more (only the pool's reference left), so acquiring allocates
  // nothing in the tracking loop while one is free.
  struct DescriptorPool {
    std::vector<cv::Mat> mats;
    std::size_t next = 0;  // where the search for a free one starts
  };
  // `values` in a descriptor of `pool`; a clone when none is free (counted in spilled_).
  cv::Mat pooled(DescriptorPool& pool, const cv::Mat& values);

  TeacherConfig config_;
  CameraModel camera_;
  MapBuilder builder_;
  DescriptorPool templates_, histograms_;
  std::size_t spilled_ = 0;  // descriptors the pools could not supply
  KeySceneSelector selector_;
  RectangleFinder finder_;  // shared by the rectangle trackers
  MarkerSearch patch_search_, landmark_search_, colour_search_;
  int landmark_part_ = 0;  // the landmark search's next part (acquire_landmarks)
  ImagePyramid pyramid_;
  std::vector<PatchSlot> patches_;
  std::vector<RectangleSlot> rectangles_;
  std::vector<ColourSlot> colours_;
  std::vector<Sighting> retired_;  // ring: first sightings of markers lost lately
  std::size_t retired_head_ = 0;
  std::vector<uint64_t> cell_wait_;  // per cell: the frame from which it is searched again
  Scene scene_;
  ViewedScene mark_view_;  // what MARK records: the current scene with every tracked marker
  TeachStep out_;
  std::vector<uint32_t> recorded_;
  cv::Mat last_grey_;  // the last frame (shares the caller's pixels), for refind
  struct Refound {     // a taught marker searched in the last frame
    uint32_t id = 0;
    bool found = false;
    cv::Point2f position;
    float side = 0.0f;
  };
  std::vector<Refound> refound_;  // this frame's searches, by marker id
  uint64_t refound_frame_ = 0;
  Scene found_scene_;
  cv::Mat refind_template_;  // 95 x 95: refind's templates are views of it
  NccScratch refind_scratch_;  // room for the largest window, made with the Teacher
  EquivalenceScratch match_scratch_;  // match() and refind(), one after the other
  Equivalence matched_;
  uint64_t frames_ = 0;
  uint32_t next_marker_id_ = 1;
  double lap_ms_ = 0.0;  // thread CPU time at the last lap
};

// Between pipeline markers and the stored form.
// Without its descriptor when the map already holds it (shared_descriptor).
mapstore::Marker to_stored(const Marker& m, bool with_descriptor = true);
// m's descriptor into s's (a point marker's values go into the buffers s
// holds, which keep their room).
void store_descriptor(const Marker& m, mapstore::Marker& s);
Marker from_stored(const mapstore::Marker& m);

}  // namespace pipeline
