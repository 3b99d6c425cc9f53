// OffsetSolver: see relocaliser_offset.hpp.
#include "relocaliser_offset.hpp"

#include <cmath>

#include "pipeline/predictor.hpp"

namespace pipeline {

struct OffsetSolver::State {
  double focal_px;
  KeyScenePredictor predictor;
  KnownScene scene;
  explicit State(double f)
      : focal_px(f), predictor([f] {
          PredictorConfig c;
          c.focal_px = f;
          return c;
        }()) {}
};

OffsetSolver::OffsetSolver(double focal_px) : s_(std::make_unique<State>(focal_px)) { reset(); }
OffsetSolver::~OffsetSolver() = default;

void OffsetSolver::reset() {
  s_->scene.reset(kPredictMaxPoints);
  s_->scene.points = 0;
}

void OffsetSolver::add(cv::Point2d key_level, const mapstore::DepthEstimate& depth, cv::Point2d view_level) {
  KnownScene& k = s_->scene;
  if (k.points >= kPredictMaxPoints || !depth.known) return;
  k.point[k.points] = known_point(key_level, depth);
  k.seen[k.points] = true;
  k.level[k.points] = view_level;
  ++k.points;
}

bool OffsetSolver::solve(int min_points, PlanarOffset& o) {
  const KnownScene& k = s_->scene;
  const PredictFailure f = k.points >= min_points ? s_->predictor.locate(k) : PredictFailure::TooFewPoints;
  if (f != PredictFailure::None) {
    o.reason = describe(f);
    return false;
  }
  const ViewOffset x = s_->predictor.offset();
  o.right_m = x.right_m;
  o.forward_m = x.forward_m;
  o.yaw_rad = x.yaw_rad;
  o.method = "depth";
  o.points = s_->predictor.used_points();
  const cv::Matx33d& c = s_->predictor.offset_cov();
  o.sigma = {std::sqrt(c(0, 0)), std::sqrt(c(1, 1)), std::sqrt(c(2, 2))};
  double ss = 0.0;
  int n = 0;
  for (int i = 0; i < k.points; ++i) {
    const Prediction p = s_->predictor.predict(i);
    if (!p.ok()) continue;
    ss += std::pow(cv::norm(p.level - k.level[i]) * s_->focal_px, 2);
    ++n;
  }
  o.rms_px = n > 0 ? std::sqrt(ss / n) : 0.0;
  return true;
}

}  // namespace pipeline
