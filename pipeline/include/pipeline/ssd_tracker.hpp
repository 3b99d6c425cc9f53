// SSD patch tracking in the XVision / Hager-Belhumeur spirit: a grey template
// is aligned to each new image by inverse-compositional Gauss-Newton over a
// similarity warp (translation, rotation, scale) with a gain and bias for
// brightness and contrast, coarse to fine on an image pyramid for large
// motion, with robust (Huber) weights so occluded or specular pixels do not
// drag the fit. The template gradients and warp Jacobian are precomputed
// once per patch; only the residual weights change between iterations. A
// failure signal (low correlation, scale or rotation out of bounds, patch off
// the image, no convergence) says when a marker is lost.
#pragma once

#include <opencv2/core.hpp>

#include <vector>

namespace pipeline {

// Coarse-to-fine levels of a grey frame, built once per frame and shared by
// every patch tracked in it. Level l is pyrDown'd l times: x_l = x_0 / 2^l.
class ImagePyramid {
 public:
  void build(const cv::Mat& grey, int levels);
  const cv::Mat& level(int l) const { return levels_[static_cast<std::size_t>(l)]; }
  int levels() const { return static_cast<int>(levels_.size()); }

 private:
  std::vector<cv::Mat> levels_;
};

struct SsdTrackerConfig {
  int patch = 21;             // template side in pixels (odd), at every level
  int levels = 3;             // pyramid levels used for tracking
  int max_iterations = 20;    // per level
  double epsilon_px = 0.01;   // convergence: update below this (and tiny rotation/scale)
  double huber_sigmas = 2.0;  // residuals beyond this many robust sigmas are down-weighted
  double min_ncc = 0.8;       // correlation of the aligned patch below this is a failure
  double max_scale = 1.6;     // scale change since acquisition beyond this (or 1/this) is a failure
  double max_rotation_rad = 0.6;
  double max_outside = 0.25;  // fraction of template pixels falling off the image
};

struct SsdTrackResult {
  bool ok = false;
  cv::Point2f centre;
  float scale = 1.0f;
  float angle = 0.0f;
  float ncc = 0.0f;
  int iterations = 0;
  const char* failure = "";  // why not ok
};

class SsdPatchTracker {
 public:
  explicit SsdPatchTracker(SsdTrackerConfig config = {});
  // Takes the template around `centre` in the pyramid's frame. False when
  // the patch is too close to the border or has no texture to track.
  bool init(const ImagePyramid& pyramid, cv::Point2f centre);
  // Aligns to a new frame starting from the last pose (or from `predicted`
  // for the centre, keeping scale and rotation).
  SsdTrackResult track(const ImagePyramid& pyramid);
  SsdTrackResult track(const ImagePyramid& pyramid, cv::Point2f predicted);

  cv::Point2f centre() const;
  // The level-0 template, zero mean and unit variance: the SSD marker's
  // invariant descriptor.
  const cv::Mat& descriptor() const { return descriptor_; }
  const SsdTrackerConfig& config() const { return config_; }

 private:
  struct Level {
    std::vector<float> t;                // template values
    std::vector<float> gx, gy;           // template gradients
    std::vector<float> x, y;             // template coordinates relative to the centre
  };
  bool align_level(const cv::Mat& img, int l, int& iterations);

  SsdTrackerConfig config_;
  std::vector<Level> levels_;
  cv::Mat descriptor_;
  cv::Point2f origin_;   // centre at acquisition, level 0
  // Warp, level-0 pixels: image = c + A x, A = [[1+a, -b], [b, 1+a]].
  double c_x_ = 0, c_y_ = 0, a_ = 0, b_ = 0;
  double gain_ = 0, bias_ = 0;  // photometric: I = (1 + gain) T + bias
  std::vector<float> residual_, weight_, scratch_;
};

// A square grey patch around `centre` (sub-pixel), zero mean and unit
// variance: the SSD marker's invariant descriptor. Empty off the image.
cv::Mat normalised_patch(const cv::Mat& grey, cv::Point2f centre, int size);

// Good patches to track: corners of strong texture (minimum eigenvalue of
// the structure tensor), spread at least min_distance apart, away from the
// border, inside `roi`.
std::vector<cv::Point2f> select_patches(const cv::Mat& grey, int max_count, int patch, double min_distance,
                                        cv::Rect roi = cv::Rect());

}  // namespace pipeline
