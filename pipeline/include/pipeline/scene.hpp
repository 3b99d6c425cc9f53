// Scenes, in the paper's sense: the set of markers being tracked now. C(s)
// says whether a scene supports servoing (one rectangle, or enough
// well-spread, non-collinear point markers); the appear/disappear events
// between two scenes drive key-scene creation; equivalence s1 = s2 matches
// markers by their invariant descriptors and then requires a consistent
// spatial layout across the matched set.
#pragma once

#include <cstdint>
#include <vector>

#include "pipeline/marker.hpp"

namespace pipeline {

struct Scene {
  std::vector<Marker> markers;
  uint64_t frame_seq = 0;
  const Marker* find(uint32_t id) const;
};

struct SceneConfig {
  int min_points = 4;              // point markers needed without a rectangle
  double min_spread_px = 12.0;     // smaller principal spread of the points (not collinear)
  double min_extent_px = 40.0;     // larger principal spread (well spread)
};

// C(s): the scene supports servoing.
bool supports_servoing(const Scene& s, const SceneConfig& config = {});

struct SceneEvent {
  enum Kind : uint8_t { Appeared, Disappeared } kind;
  uint32_t marker_id;
};
// What changed from `before` to `after`, by marker id (tracked markers only).
std::vector<SceneEvent> scene_events(const Scene& before, const Scene& after);

struct EquivalenceConfig {
  double min_similarity = 0.75;  // per-marker descriptor similarity to pair two markers
  double layout_tolerance_px = 12.0;  // residual of a matched marker after the best similarity transform
  int min_matched_markers = 4;   // consistent marker pairs needed, as C(s) needs four points
  // Of the smaller scene's markers: re-detection in a second view finds only
  // part of the same texture corners again, so a quarter is a strong match.
  double min_matched_fraction = 0.25;
  double max_scale_change = 1.5;      // of the layout between the two views
};

struct MarkerMatch {
  uint32_t a = 0, b = 0;  // ids in s1 and s2
  float similarity = 0.0f;
};

struct Equivalence {
  bool equivalent = false;
  float score = 0.0f;               // matched fraction x mean similarity, 0..1
  std::vector<MarkerMatch> matches; // consistent pairs
  float layout_residual_px = 0.0f;  // RMS after the fitted similarity transform
};

// Similarity of two markers' invariant descriptors, 0..1 (0 across kinds).
double descriptor_similarity(const Marker& a, const Marker& b);

Equivalence equivalent(const Scene& s1, const Scene& s2, const EquivalenceConfig& config = {});

// equivalent()'s working lists, kept by a caller that matches per frame
// (teaching while it follows a taught sequence): once they have grown to
// the scenes' sizes, matching allocates nothing.
struct EquivalenceScratch {
  std::vector<MarkerMatch> candidates, pairs;
  std::vector<std::size_t> inliers, best;
  std::vector<cv::Point2d> p, q;
  // Room for scenes of up to `markers` markers each (a rectangle adds four points).
  void reserve(std::size_t markers);
};
// The same result as equivalent() above, into `out` (its matches' buffer reused).
void equivalent(const Scene& s1, const Scene& s2, const EquivalenceConfig& config, EquivalenceScratch& scratch,
                Equivalence& out);

}  // namespace pipeline
