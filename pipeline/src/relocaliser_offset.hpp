// The relocaliser's metric offset through the planar predictor's
// KeyScenePredictor, behind a small interface: predictor.hpp's Prediction
// and messages.hpp's (included by teacher.hpp) are two types of one name, so
// no translation unit may include both.
#pragma once

#include <opencv2/core.hpp>

#include <memory>

#include "map_store/model.hpp"
#include "pipeline/relocaliser.hpp"

namespace pipeline {

class OffsetSolver {
 public:
  explicit OffsetSolver(double focal_px);
  ~OffsetSolver();
  void reset();
  // A matched point marker: its level coordinates in the key scene with its
  // stored depth, and in the view. Beyond the predictor's capacity: ignored.
  void add(cv::Point2d key_level, const mapstore::DepthEstimate& depth, cv::Point2d view_level);
  // The view's offset from the key scene ("depth"), or false with
  // out.reason the predictor's refusal (fewer than min_points included).
  bool solve(int min_points, PlanarOffset& out);

 private:
  struct State;
  std::unique_ptr<State> s_;
};

}  // namespace pipeline
