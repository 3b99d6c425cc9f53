// Planar-motion invariance (PAPER.md, "Prediction"): where a marker should
// appear in a view, from other markers seen there and the scene's structure.
// Everything works in level coordinates (u, v) (CameraModel::level: the
// mount's tilt removed, normalised by the focal length). A point at height h
// relative to the camera (y down, so below the camera is h > 0) sits at the
// ground-plane position q = h (u, 1) / v in a camera's frame (x right, z
// forward); two views are a planar rigid motion apart.
//
// Three entries:
//  - four_point_predict: the paper's method, the baseline. Four points in two
//    views give their heights up to one scale (1-D search on the rotation,
//    the translation direction from a 2x2 eigenproblem, then the heights);
//    three of them in a third view give that view's motion by 2-D Procrustes;
//    the fourth is predicted.
//  - PlanarPredictor: ours. Every co-visible point over up to eight views; a
//    joint robust least squares over structure and motion (Levenberg-
//    Marquardt, structure eliminated by its Schur complement; Huber, then
//    Cauchy from the Huber solution), the robot's
//    odometry as a prior on each view's motion (which also fixes the scale),
//    and a covariance per prediction propagated from motion and structure.
//  - KeyScenePredictor: structure known from the map (each marker's depth
//    and height with their variances, mapstore::DepthEstimate); the current
//    view's offset from the key scene is estimated from the markers it sees
//    (weighted Procrustes, then Gauss-Newton with the odometry prior) and
//    the other markers are predicted. Two markers with depths fix the offset
//    (4 equations, 3 unknowns); one does with the odometry prior. With so few
//    the fit cannot outvote a wrong track, so a residual beyond
//    max_median_residual_sigmas refuses it (inconsistent) instead. The
//    offset is CONTRACTS.md's "Planar poses" one, which relocalisation
//    reuses.
// Degenerate input gives a stated reason (PredictFailure), never a wild
// number. Fixed capacities, no allocation once constructed: these run in
// navd's predictor thread.
#pragma once

#include <opencv2/core.hpp>

#include <Eigen/Core>

#include <array>
#include <cstdint>

#include "map_store/model.hpp"
#include "pipeline/camera_model.hpp"
#include "pipeline/messages.hpp"

namespace pipeline {

inline constexpr int kPredictMaxPoints = 32;
inline constexpr int kPredictMaxViews = 8;

enum class PredictFailure : uint8_t {
  None,
  TooFewPoints,         // fewer points than the method needs (or a view sees too few)
  TooFewViews,          // a point seen in fewer than two views, or fewer than two views
  PointAtCameraHeight,  // v ~ 0: its height carries no depth
  BaselineTooShort,     // the structure views are too close together: heights unobservable
  Degenerate,           // collinear or coincident points, or motion otherwise unobservable
  BehindCamera,         // the predicted point is not in front of the camera
  UnknownPoint,         // asked about a point or view that is not in the input
  Inconsistent,         // most observations far off the best fit: not one planar motion
  NotConverged,
  NoDepth,              // the markers seen (or the one asked about) have no depth in the map
  WindowTooLarge,       // carried by odometry, every window would exceed the search limit
};
// A short token ("baseline_too_short") for JSON and logs.
const char* failure_name(PredictFailure f);
// A sentence for an operator.
const char* describe(PredictFailure f);

// CONTRACTS.md "Planar poses": a view's camera pose in the key scene's
// camera frame. right_m along the key camera's x, forward_m along its
// optical axis, yaw_rad positive when turned left.
struct ViewOffset {
  double right_m = 0.0, forward_m = 0.0, yaw_rad = 0.0;
};
// A camera's planar pose on the floor (x, y, heading counter-clockwise from +x).
struct FloorPose {
  double x_m = 0.0, y_m = 0.0, heading_rad = 0.0;
};
ViewOffset offset_between(const FloorPose& key, const FloorPose& view);

// The odometry's word on a view's offset, with independent 1-sigma errors,
// or (correlated) the full covariance of (right, forward, yaw) when
// `correlated`: KeyScenePredictor then uses it, PlanarPredictor the sigmas.
struct MotionPrior {
  bool known = false;
  ViewOffset mean;
  double sigma_right_m = 0.05, sigma_forward_m = 0.05, sigma_yaw_rad = 0.02;
  bool correlated = false;
  cv::Matx33d cov = cv::Matx33d::zeros();
};
// Odometry error grows with the distance travelled between the two poses.
struct OdometryNoise {
  double base_m = 0.005, per_m = 0.02;        // translation sigma: base + per_m * distance
  double base_rad = 0.003, rad_per_m = 0.01;  // yaw sigma: base + rad_per_m * distance
};
MotionPrior odometry_prior(const FloorPose& key, const FloorPose& view, const OdometryNoise& noise = {});

struct PredictorConfig {
  double focal_px = 520.0;        // converts pixel noise to level units and back
  double pixel_sigma_px = 0.5;    // image noise of a tracked point
  double huber_sigmas = 2.5;      // residuals beyond this many sigmas are down-weighted
  double min_height_px = 1.5;     // |v| f below this: the point is at camera height
  double min_parallax_rad = 0.004;  // a point's rays over its views: below this, the baseline is too short
  double min_depth_ratio = 0.02;  // predicted depth below this times the scene's median: behind the camera
  int max_iterations = 40;
  double max_median_residual_sigmas = 4.0;  // the fit's median residual beyond this: inconsistent input
  // Known structure: an offset whose 1-sigma exceeds these is unobservable
  // (two markers at one ground position, or at camera height, and no
  // odometry), however the normal matrix's conditioning looks in floats.
  double max_offset_sigma_m = 1.0, max_offset_sigma_rad = 0.35;
  // Carrying the last visual fix by odometry (predict_markers with a
  // LastFix): 1-sigma translation per metre, heading per metre and per
  // radian turned, of this run's odometry since the fix and of the taught
  // odometry between the fix's key scene and the one predicted. The
  // Nomad's base never rotates and its turret encoder does not drift: the
  // heading errs little. (nomad-sim's odometry: 5 mm per sqrt(m) and 0.3%
  // slip, about half of this per metre.)
  double odometry_sigma_per_m = 0.01;
  double odometry_rad_per_m = 0.002;
  double odometry_rad_per_rad = 0.005;
  // ... and the Repeater's search limit (RepeatConfig::predict_sigmas,
  // predict_max_window_px): a marker whose window, this many 1-sigmas,
  // exceeds it is not predicted (the Repeater clamps a window, so a wider
  // one would be searched too narrowly, and its wide search not at all).
  double window_sigmas = 3.0;
  double max_window_px = 30.0;
};

struct Prediction {
  PredictFailure failure = PredictFailure::UnknownPoint;
  cv::Point2d level{0.0, 0.0};              // (u, v)
  cv::Matx22d cov = cv::Matx22d::zeros();   // of level; all NaN when the method gives none
  double depth = 0.0;                       // along the view's (level) optical axis, scene units
  bool ok() const { return failure == PredictFailure::None; }
  // Pixel of the prediction for an undistorted, level camera.
  cv::Point2d pixel(double fx, double fy, double cx, double cy) const {
    return {fx * level.x + cx, fy * level.y + cy};
  }
  // 1-sigma in pixels along the worst axis of the covariance (NaN when none);
  // sigma_axis_px: along x (axis 0) or y (axis 1).
  double sigma_px(double fx, double fy) const;
  double sigma_axis_px(int axis, double f) const;
};

// ------------------------------------------------------------ the baseline

// The paper's four-point method: p0..p3 in views 1 and 2, p0..p2 in view 3;
// predicts p3 in view 3. No covariance (cov is NaN).
Prediction four_point_predict(const std::array<cv::Point2d, 4>& view1, const std::array<cv::Point2d, 4>& view2,
                              const std::array<cv::Point2d, 3>& view3, const PredictorConfig& config = {});

// ------------------------------------------------------------ ours

// Observations in level coordinates, views x points, fixed capacity. View 0
// is the reference: structure lives in its frame, and every other view's
// motion is its offset from view 0.
struct ViewSet {
  int views = 0, points = 0;
  std::array<std::array<cv::Point2d, kPredictMaxPoints>, kPredictMaxViews> level{};
  std::array<std::array<bool, kPredictMaxPoints>, kPredictMaxViews> seen{};
  std::array<MotionPrior, kPredictMaxViews> prior{};  // offset of view k from view 0; [0] unused
  void reset(int n_views, int n_points);
  void observe(int view, int point, cv::Point2d level_xy);
};

class PlanarPredictor {
 public:
  explicit PlanarPredictor(PredictorConfig config = {});

  // Estimates structure and every view's motion from `in`, leaving out the
  // observation (skip_view, skip_point) when given (-1: none), so that a
  // point seen in a view can be predicted there honestly.
  PredictFailure solve(const ViewSet& in, int skip_view = -1, int skip_point = -1);
  // After a successful solve: `point` in `view`, with its covariance.
  Prediction predict(int view, int point) const;
  // View k's offset from view 0 and its covariance (right, forward, yaw).
  // Metres when an odometry prior fixed the scale (metric()), else in the
  // arbitrary scale of the solve.
  ViewOffset offset(int view) const;
  cv::Matx33d offset_cov(int view) const;
  bool metric() const { return metric_; }
  int iterations() const { return iterations_; }
  double rms_px() const { return rms_px_; }  // reprojection residual at the solution
  const PredictorConfig& config() const { return config_; }

 private:
  using Vec3 = Eigen::Vector3d;
  using Mat3 = Eigen::Matrix3d;
  static constexpr int kMaxMotion = 3 * (kPredictMaxViews - 1);
  using MatM = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxMotion, kMaxMotion>;
  using VecM = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxMotion, 1>;
  using MatM3 = Eigen::Matrix<double, Eigen::Dynamic, 3, 0, kMaxMotion, 3>;

  PredictFailure initialise();
  // Levenberg-Marquardt with the structure eliminated (Schur complement),
  // under loss_; the iterations taken, or -1 when the start is not in front
  // of every camera.
  int minimise();
  double cost(const std::array<Vec3, kPredictMaxViews>& motion, const std::array<Vec3, kPredictMaxPoints>& structure) const;
  // One linearisation at the current estimate, Huber weights from its
  // residuals: the motion block U, the per-point blocks V, W and gradients.
  void linearise();
  bool triangulate(int point);
  PredictFailure covariance();

  PredictorConfig config_;
  double sigma_level_ = 0.0;
  const ViewSet* in_ = nullptr;
  int skip_view_ = -1, skip_point_ = -1;
  int views_ = 0, points_ = 0, iterations_ = 0;
  bool metric_ = false, solved_ = false;
  PredictFailure failure_ = PredictFailure::NotConverged;
  enum class Loss : uint8_t { Huber, Cauchy } loss_ = Loss::Huber;
  int anchor_view_ = -1;
  double anchor_length_ = 0.0, median_depth_ = 1.0, rms_px_ = 0.0;
  double last_gain_ = 0.0;  // of minimise's last iteration, relative to the cost
  std::array<bool, kPredictMaxPoints> active_{};        // in the solve: seen in two views or more
  std::array<bool, kPredictMaxPoints> low_parallax_{};  // left out: its rays barely diverge
  std::array<Vec3, kPredictMaxViews> motion_{}, trial_motion_{};     // right, forward, yaw
  std::array<Vec3, kPredictMaxPoints> structure_{}, trial_structure_{};  // inverse depth in view 0: (a, b, rho)
  // Normal equations, preallocated at their largest.
  MatM U_, S_, cov_mm_;
  VecM gm_, bm_, dm_;
  std::array<Mat3, kPredictMaxPoints> V_{}, Vinv_{};
  std::array<Vec3, kPredictMaxPoints> gs_{};
  std::array<MatM3, kPredictMaxPoints> W_{};
};

// ------------------------------------------------------------ known structure

// A map marker: its level coordinates in the key scene and its depth along
// the key scene's (level) optical axis and height relative to the camera (up
// positive, as mapstore::DepthEstimate), with their variances.
struct KnownPoint {
  cv::Point2d key_level{0.0, 0.0};
  double depth_m = 0.0, depth_var = 0.0, height_m = 0.0, height_var = 0.0;
};
KnownPoint known_point(cv::Point2d key_level, const mapstore::DepthEstimate& depth);

struct KnownScene {
  int points = 0;
  std::array<KnownPoint, kPredictMaxPoints> point{};
  std::array<bool, kPredictMaxPoints> seen{};  // in the current view
  std::array<cv::Point2d, kPredictMaxPoints> level{};
  MotionPrior prior;  // the current view's offset from the key scene, from odometry
  void reset(int n_points);
  void observe(int point, cv::Point2d level_xy);
};

class KeyScenePredictor {
 public:
  explicit KeyScenePredictor(PredictorConfig config = {});
  // Estimates the current view's offset from the key scene, leaving out the
  // current observation of `skip_point` when given.
  PredictFailure locate(const KnownScene& scene, int skip_point = -1);
  Prediction predict(int point) const;
  ViewOffset offset() const;
  const cv::Matx33d& offset_cov() const { return offset_cov_; }
  int used_points() const { return used_; }
  const PredictorConfig& config() const { return config_; }

 private:
  using Vec3 = Eigen::Vector3d;
  using Mat3 = Eigen::Matrix3d;
  void structure_of(int i, Vec3& s, Mat3& cov) const;
  double sigma_level_ = 0.0;
  PredictorConfig config_;
  const KnownScene* scene_ = nullptr;
  bool located_ = false;
  int used_ = 0;
  double median_depth_ = 1.0;
  Vec3 motion_ = Vec3::Zero();
  Mat3 cov_ = Mat3::Zero();
  cv::Matx33d offset_cov_ = cv::Matx33d::zeros();
};

// ------------------------------------------------------------ navd's stage

static_assert(PredictorInput::kMax == kPredictMaxPoints);

// The predictor thread's memory across frames: the last visual fix (the view
// located by two or more tracked markers of a key scene, with the input's
// odometry), as the camera's pose in that key scene's sequence's taught
// odometry with its covariance, and this run's odometry driven since.
struct LastFix {
  bool valid = false;
  uint32_t sequence = 0;
  FloorPose camera;                       // in the sequence's taught odometry
  cv::Matx33d cov = cv::Matx33d::zeros();  // of (x, y, heading)
  FloorPose odometry_camera;              // by this run's odometry then
  double driven_m = 0.0, turned_rad = 0.0;  // since the fix
  bool have_last = false;                 // the previous input's odometry, to integrate
  double last_x_m = 0.0, last_y_m = 0.0, last_turret_rad = 0.0;
};

// The camera's floor pose from the robot's (centre, turret) pose.
FloorPose camera_pose(double x_m, double y_m, double turret_rad, double mount_forward_m);
// The prior on the view's offset from key scene `key` (its taught camera
// pose in the fix's sequence): the fix carried by the odometry from
// `fix.odometry_camera` to `now`, the covariance grown by the noise per
// metre driven and turned (config's odometry_*). Unknown when the fix is
// not valid.
MotionPrior carried_prior(const LastFix& fix, const FloorPose& now, const FloorPose& key, const PredictorConfig& config);

// The predictor thread's one step: the view's offset from the input's key
// scene by the markers tracked now (KeyScenePredictor), then, for each marker
// not tracked, its pixel and 1-sigma radius. Markers with no depth in the map
// neither locate nor get a prediction. `scene` is scratch; nothing allocates.
// With `fix`: when fewer than two tracked markers locate the view (after a
// gap: none), the last fix carried by the input's odometry is the prior
// (with the one marker, if any), and only markers whose window fits the
// predictor config's search limit are published (by_odometry; all refused:
// WindowTooLarge). A fix is taken from every view two markers locate.
void predict_markers(const PredictorInput& in, const CameraModel& camera, KeyScenePredictor& predictor,
                     KnownScene& scene, MarkerPredictions& out);
void predict_markers(const PredictorInput& in, const CameraModel& camera, KeyScenePredictor& predictor,
                     KnownScene& scene, LastFix& fix, MarkerPredictions& out);

}  // namespace pipeline
