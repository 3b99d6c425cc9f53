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
#include "pipeline/map_edit_sink.hpp"
#include "pipeline/scene.hpp"

namespace pipeline {

struct TeachConfig {
  int appear_frames = 3;     // consecutive tracked frames before a marker appears
  int disappear_frames = 3;  // consecutive lost frames before it disappears
  std::size_t max_markers = 64;           // markers followed at once (the rest are ignored)
  double propose_score = 0.3;             // equivalence score at which a convergence is proposed
  std::optional<double> auto_confirm_score;  // teach.auto_confirm_score: merge unasked at or above (default off)
  int loop_min_gap = 3;                   // key scenes of the sequence being recorded too recent to loop back to
  double odometry_step_m = 0.1;           // subsampling of the odometry trail between key scenes
  int thumbnail_width = 64, thumbnail_height = 48;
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
  // MARK: the place names the current key scene (recorded now if unfamiliar).
  void mark(const std::string& name, const ViewedScene& viewed);
  // Stop teaching: the current scene ends the sequence being recorded.
  void stop(const ViewedScene& viewed);

  const std::optional<Proposal>& proposal() const { return proposal_; }
  void confirm();  // the operator accepts the proposal: a convergence
  void reject();   // the operator rejects it: nothing merges

  bool familiar() const { return familiar_; }
  const std::vector<uint32_t>& possible() const { return possible_; }  // P (when familiar)
  uint32_t recording() const { return s_new_; }  // S_new's id (0 before the first key scene)
  const mapstore::Map& map() const { return map_; }

 private:
  uint32_t record(const ViewedScene& viewed, mapstore::Reason reason);
  void converge(uint32_t viewed, uint32_t s_i);
  void diverge(const ViewedScene& viewed, mapstore::Reason reason);
  void split_at(uint32_t key_scene);
  void add_to_location(uint32_t key_scene, std::optional<uint32_t> other, mapstore::LocationKind kind);
  std::vector<uint32_t> successors(uint32_t key_scene) const;
  void start_sequence();
  const Scene* scene_of(uint32_t key_scene) const;

  mapstore::Map& map_;
  MapEditSink* sink_;
  TeachConfig config_;
  SceneMatcher matcher_;
  std::vector<std::pair<uint32_t, Scene>> scenes_;  // every key scene's markers, for matching
  uint32_t s_new_ = 0;
  bool s_new_started_ = false;
  bool familiar_ = false;
  uint32_t s_i_ = 0;  // the last matched key scene while familiar
  std::vector<uint32_t> possible_;
  std::optional<Proposal> proposal_;
  mapstore::Trail trail_;
  uint32_t next_key_scene_ = 1, next_sequence_ = 1, next_location_ = 1;
};

// Between pipeline markers and the stored form.
mapstore::Marker to_stored(const Marker& m);
Marker from_stored(const mapstore::Marker& m);

}  // namespace pipeline
