// Relocalisation, "where am I" (PAPER.md, Navigation: known start, or
// relocalise by matching the current view against the map's scenes, with
// the operator's confirmation). Every key scene's stored markers are looked
// for in the current image: SSD templates by normalised cross-correlation
// over the whole image (unambiguous peaks only), rectangles by the finder
// and their invariant descriptor, colour patches by their histogram; the
// found set must then be equivalent to the key scene (scene.hpp's
// equivalent(): descriptor pairs in a consistent spatial layout). The best
// key scene is proposed with its score and the view's planar offset from it
// (CONTRACTS.md, "Planar poses"); no equivalent key scene, no proposal. This
// only proposes: the operator confirms before a repeat starts from it.
//
// Known limit: far-field markers (a corridor's end wall, seen from anywhere
// along it) and repeated texture make key scenes metres apart equivalent to
// one view; neither the layout nor the thumbnail tells them apart there, so
// in a long corridor the proposal may be the wrong key scene (and the
// operator's confirmation is what stops it).
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "map_store/model.hpp"
#include "pipeline/camera_model.hpp"
#include "pipeline/marker_search.hpp"
#include "pipeline/scene.hpp"

namespace pipeline {

class OffsetSolver;

struct RelocaliserConfig {
  double min_template_ncc = 0.8;  // an SSD template's peak counts as found at or above
  // Candidate places for the templates: the view's corners of strong
  // texture (as patch selection picked the stored ones), compared by NCC
  // first, the best refined over every position nearby.
  int max_candidates = 1000;
  double candidate_quality = 0.002;     // of the strongest corner's minimum eigenvalue
  double candidate_spacing_px = 3.0;
  double min_coarse_ncc = 0.5;          // a candidate worth refining
  // A peak is ambiguous (repeated texture) when another peak farther than
  // the template's side reaches within this much of it; ambiguous finds are
  // dropped rather than guessed.
  double ambiguity_margin = 0.04;
  // Of the key scene's markers, the fraction found in a consistent layout
  // for it to be proposed (equivalence itself also needs its minimum count).
  double min_key_fraction = 0.25;
  EquivalenceConfig equivalence;
  // The whole view against the key scene's thumbnail (NCC, best over a
  // small shift): markers on repeated texture (a corridor's wallpaper, a
  // row of identical door windows) make equivalent layouts metres apart;
  // the far field of the thumbnail tells those places apart. Below this, the
  // key scene is not proposed; the score is multiplied by it.
  double min_thumbnail_ncc = 0.5;
  int thumbnail_shift_px = 4;  // in thumbnail pixels, each way (about 40 px of a 640-wide view)
  MarkerSearchConfig search;  // rectangles and colour patches in the view (its patch selection is unused)
  // The offset: the planar predictor's KeyScenePredictor (predictor.hpp)
  // over the matched point markers with a known depth.
  int min_offset_points = 3;  // points with a known depth needed for a metric offset
};

// The view's camera pose in the key scene's camera frame (CONTRACTS.md,
// "Planar poses"), in the level frame (tilt removed).
struct PlanarOffset {
  std::optional<double> right_m, forward_m;  // empty when no depth made them observable
  double yaw_rad = 0.0;                      // positive: turned left
  // "depth": the planar predictor's estimate from the matched point markers
  // with a known depth (KeyScenePredictor; points, rms_px and sigma say how
  // well); "bearing": yaw only, from the matched markers' bearings as if the
  // view had only turned, when there is no metric offset (reason says why:
  // the predictor's refusal).
  std::string method;
  std::string reason;
  int points = 0;
  double rms_px = 0.0;
  cv::Vec3d sigma{0, 0, 0};  // 1-sigma of right_m, forward_m, yaw_rad ("depth" only)
};

struct KeySceneMatch {
  uint32_t key_scene = 0;
  // Found-and-consistent fraction of the key scene's markers x their mean
  // similarity x the thumbnail's, 0..1.
  float score = 0.0f;
  float thumbnail_ncc = 0.0f;  // 1 when the key scene has no thumbnail
  int matched = 0;     // markers in the consistent set
  int markers = 0;     // markers the key scene has
  bool equivalent = false;
  std::vector<MarkerMatch> matches;  // a: the view's marker (index into found markers), b: key scene marker id
};

struct Relocalisation {
  std::optional<uint32_t> key_scene;  // the proposal; empty when no key scene is equivalent
  float score = 0.0f;
  std::optional<PlanarOffset> offset;
  std::vector<KeySceneMatch> ranked;  // every key scene with any consistent match, best first
};

class Relocaliser {
 public:
  // The map must outlive the relocaliser.
  Relocaliser(const mapstore::Map& map, const CameraModel& camera, RelocaliserConfig config = {});
  ~Relocaliser();
  Relocaliser(const Relocaliser&) = delete;
  Relocaliser& operator=(const Relocaliser&) = delete;

  // grey: CV_8UC1, the camera's size; bgr: CV_8UC3 or empty (then colour
  // patches cannot be found).
  Relocalisation locate(const cv::Mat& grey, const cv::Mat& bgr);

 private:
  struct Template {
    uint32_t marker = 0;
    cv::Mat pixels;  // CV_8UC1
    cv::Mat normalised;  // 1 x side², CV_32F, zero mean, unit variance
  };
  void find_candidates(const cv::Mat& grey);
  // The template's centre in the view: its best candidate corner refined at
  // full resolution; nothing when it does not reach min_template_ncc or
  // another candidate is nearly as good (ambiguous).
  std::optional<cv::Point2f> find_template(const cv::Mat& grey, const Template& t);
  KeySceneMatch match(const mapstore::KeyScene& k, const Scene& key, const Scene& view,
                      const std::vector<int>& ssd_index) const;
  PlanarOffset offset(const mapstore::KeyScene& k, const KeySceneMatch& m, const Scene& view);

  const mapstore::Map& map_;
  CameraModel camera_;
  RelocaliserConfig config_;
  // The predictor apart (relocaliser_offset.cpp): its Prediction and
  // messages.hpp's are two types of one name in namespace pipeline.
  std::unique_ptr<OffsetSolver> solver_;
  MarkerSearch search_;
  std::vector<Scene> key_scenes_;     // the map's key scenes as pipeline scenes, in map order
  std::vector<cv::Mat> thumbnails_;   // their thumbnails (CV_8UC1), empty where none
  float thumbnail_similarity(std::size_t key_scene, const cv::Mat& grey);
  std::vector<Template> templates_;   // one per distinct SSD marker id
  // Per view: candidate corners and their normalised patches per template side.
  std::vector<cv::Point2f> corners_;
  std::vector<std::pair<int, cv::Mat>> candidates_;
  cv::Mat scores_, fine_, view_thumb_, thumb_ncc_;
};

}  // namespace pipeline
