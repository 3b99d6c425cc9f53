// Planning a repeat (PAPER.md, "Navigation"): the traversable path over the
// map graph from the current key scene to a named place, and the greedy
// fewest-handoff schedule of marker sets along it.
// - Graph: key scenes are nodes; consecutive key scenes of a sequence are
//   edges in the direction taught, costing the odometry distance between
//   them; a location joins its equivalent key scenes at zero cost.
// - Schedule: from the current step, the marker set (ids shared by
//   consecutive key scenes: a marker keeps its id while it stays tracked
//   during teaching) that stays valid, C true on the markers' key-scene
//   states, for the most consecutive key scenes; servo to the last of them
//   (the ones between are via-points), hand off there, repeat. Where no set
//   bridges two key scenes the leg is a gap (bounded odometry replay of the
//   taught trail). A path ending in a gap or a join ends with a Servo leg on
//   the goal key scene's own markers (from == to) when they are valid there.
// - A location join is a handoff: the two equivalent key scenes of different
//   sequences share no marker ids, so the join leg ends one servo leg and the
//   next starts on the other sequence's markers; the repeater seeds that
//   acquisition with the equivalence's matches (scene.hpp `equivalent()` on
//   the stored descriptors) and their key-scene positions.
// Not per-frame: planning allocates freely.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "map_store/model.hpp"
#include "pipeline/scene.hpp"

namespace pipeline {

struct PathStep {
  uint32_t key_scene = 0;
  // The sequence whose edge led here from the previous step (0 at the start
  // and after a join), and that edge's index in it: trails[edge] is the
  // odometry taught between the two.
  uint32_t sequence = 0;
  std::size_t edge = 0;
  bool join = false;    // reached through a location: no motion, other sequence
  double metres = 0.0;  // along the path from the start, by the taught odometry
};

struct Path {
  std::vector<PathStep> steps;  // steps[0] is the current key scene
  std::string refusal;          // why there is no path; empty when planned
  bool ok() const { return refusal.empty(); }
};

// The cheapest path by taught distance; ties go to fewer key scenes.
Path plan_path(const mapstore::Map& map, uint32_t from_key_scene, uint32_t to_key_scene);
Path plan_path(const mapstore::Map& map, uint32_t from_key_scene, const std::string& place);

struct Leg {
  enum Kind : uint8_t {
    Servo,  // servo on `markers` through steps from+1..to (via-points), converge at `to`
    Gap,    // no marker set bridges steps[from] and steps[to] (= from + 1): replay the taught trail
    Join,   // steps[from] and steps[to] are equivalent scenes of different sequences
  } kind = Servo;
  std::size_t from = 0, to = 0;   // indices into Path::steps
  std::vector<uint32_t> markers;  // Servo: the marker set's ids, sorted
};
const char* leg_kind_name(Leg::Kind k);

struct Schedule {
  std::vector<Leg> legs;
  // Marker sets acquired after the first: every Servo leg but the first.
  int handoffs() const;
  int gaps() const;
};

// The key scene's stored markers as a scene at their taught positions,
// optionally only those with ids in `ids` (sorted).
Scene key_scene_view(const mapstore::KeyScene& k, const std::vector<uint32_t>* ids = nullptr);

// What makes a marker set usable beyond C(s): the repeater tracks some
// kinds only, and a set of many markers survives an outlier or a lost one.
struct ScheduleConfig {
  SceneConfig scene;
  uint8_t kinds = 0x7;     // bit (1 << MarkerKind): the kinds that count
  int min_markers = 4;     // a set smaller than this counts only where no larger one reaches the next key scene
};

Schedule greedy_schedule(const mapstore::Map& map, const Path& path, const SceneConfig& scene = {});
Schedule greedy_schedule(const mapstore::Map& map, const Path& path, const ScheduleConfig& config);

}  // namespace pipeline
