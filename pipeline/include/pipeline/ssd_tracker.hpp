// SSD patch tracking in the XVision / Hager-Belhumeur spirit: a grey template
// is aligned to each new image by inverse-compositional Gauss-Newton over a
// similarity warp (translation, rotation, scale) with a gain and bias for
// brightness and contrast, coarse to fine on an image pyramid for large
// motion, with robust (Huber) weights so occluded or specular pixels do not
// drag the fit. The template gradients and warp Jacobian are precomputed
// once per patch; only the residual weights change between iterations. A
// failure signal (low correlation, scale or rotation out of bounds, patch off
// the image, no convergence) says when a marker is lost.
//
// As the robot approaches a patch its image grows; a fixed 21 px template
// then samples ever fewer image pixels and is lost past a small scale
// change. The template is therefore re-taken from the image whenever its own
// scale has changed by update_scale, with the drift correction of Matthews,
// Ishikawa and Baker (2004, "The template update problem"): the pose reached
// with the current template is refined against the FIRST template, on the
// pyramid level where that template's scale is near 1, and the template is
// re-taken there only when the two agree; otherwise the current template is
// kept. Position, scale and rotation stay relative to the acquisition.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <utility>
#include <vector>

namespace pipeline {

// Coarse-to-fine levels of a grey frame, built once per frame and shared by
// every patch tracked in it. Level l is pyrDown'd l times: x_l = x_0 / 2^l
// (the same bytes as cv::pyrDown). Allocates only on the first build and
// when the frame size or level count changes.
class ImagePyramid {
 public:
  void build(const cv::Mat& grey, int levels);
  const cv::Mat& level(int l) const { return levels_[static_cast<std::size_t>(l)]; }
  int levels() const { return static_cast<int>(levels_.size()); }

 private:
  std::vector<cv::Mat> levels_;
  std::vector<int> rows_;  // horizontal sums of one level, while the next is built
};

struct SsdTrackerConfig {
  int patch = 21;             // template side in pixels (odd), at every level
  int levels = 3;             // pyramid levels used for tracking
  int max_iterations = 20;    // per level
  double epsilon_px = 0.01;   // convergence: no template pixel moved by more than this by an update
  double huber_sigmas = 2.0;  // residuals beyond this many robust sigmas are down-weighted
  double min_ncc = 0.8;       // correlation of the aligned patch below this is a failure
  double max_scale = 5.0;     // scale change since acquisition beyond this (or 1/this) is a failure
  double update_scale = 1.25; // re-take the template when its own scale passes this (or 1/this); 0: never
  double max_template_scale = 1.6;  // with updates: a template not re-taken by this scale of its own is lost
  double max_scale_step = 1.1;      // scale change between two frames beyond this: a wrong lock
  double held_ncc_loss = 0.02;      // ... unless holding the last frame's scale costs at most this correlation
  double drift_px = 1.0;      // ... if the first template agrees within this (level-0 px)
  double drift_scale = 0.03;  // ... and this relative scale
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
  bool updated = false;      // the template was re-taken on this frame
  bool scale_held = false;   // a one-frame scale jump was re-solved with the scale held
  const char* failure = "";  // why not ok
};

class SsdPatchTracker {
 public:
  explicit SsdPatchTracker(SsdTrackerConfig config = {});
  // Takes the template around `centre` in the pyramid's frame. False when
  // the patch is too close to the border or has no texture to track. Does
  // not allocate (buffers are sized at construction), except for a new
  // descriptor while a caller still holds the last one.
  bool init(const ImagePyramid& pyramid, cv::Point2f centre);
  // Aligns to a new frame starting from the last pose moved on by the last
  // frame's image motion (or from `predicted` for the centre, keeping scale
  // and rotation; the motion is then unknown until the next frame).
  SsdTrackResult track(const ImagePyramid& pyramid);
  SsdTrackResult track(const ImagePyramid& pyramid, cv::Point2f predicted);

  cv::Point2f centre() const;
  // The level-0 template, zero mean and unit variance: the SSD marker's
  // invariant descriptor.
  const cv::Mat& descriptor() const { return descriptor_; }
  const SsdTrackerConfig& config() const { return config_; }

 private:
  // One template level, laid out for the Gauss-Newton loop: the arrays hold
  // the side x side pixels row by row, padded with zeros to a whole number
  // of SIMD lanes so the accumulation loops need no remainder.
  struct Level {
    int side = 0;            // template side in template pixels
    float spacing = 1.0f;    // template pixel step in image-level pixels (the first template rescaled: 2^-l)
    std::size_t count = 0;   // side * side
    std::vector<float> t;        // template values
    std::vector<float> gx, gy;   // template gradients (per image-level pixel)
    std::vector<float> js, jr;   // steepest-descent images for scale and rotation: gx x + gy y, gy x - gx y
    // Gauss-Newton Hessian at unit weights and gain, J = (gx, gy, js, jr, t, 1):
    // constant for the inverse-compositional update; robust weights and the
    // gain enter as corrections (see align()).
    double hessian[6][6] = {};
    double sum_t = 0, sum_tt = 0;
  };
  // Image = c s + A x on an image level of scale s (level-0 pixels: s = 1),
  // A = [[1+a, -b], [b, 1+a]], x a template coordinate; I = (1 + gain) T + bias.
  struct Warp {
    double c_x = 0, c_y = 0, a = 0, b = 0, gain = 0, bias = 0;
  };
  // Samples the template around `centre`, every level; false near the border
  // or without texture (`out` then holds a partial template). Allocates only
  // when `out` is not yet sized.
  bool take_template(const ImagePyramid& pyr, cv::Point2f centre, int levels, std::vector<Level>& out);
  // What a Gauss-Newton fit estimates besides translation and brightness:
  // nothing (coarse levels), rotation, scale and contrast, or those but
  // the scale.
  enum class Fit { kTranslation, kSimilarity, kHeld };
  // Gauss-Newton for one template level on one image level.
  bool align(const Level& L, const cv::Mat& img, double s, Fit fit, Warp& w, int& iterations);
  // The image under the warp at every template pixel, into samples_; the
  // number of pixels on the image (outside_ lists the others).
  std::size_t sample(const Level& L, const cv::Mat& img, double s, const Warp& w);
  double correlation(const Level& L, const cv::Mat& img, double s, const Warp& w);
  // Drift-corrected template update (see the top of this file).
  bool update_template(const ImagePyramid& pyr, int& iterations);
  SsdTrackResult align_all(const ImagePyramid& pyr);
  std::pair<double, double> total() const;

  SsdTrackerConfig config_;
  std::vector<Level> levels_;  // the current template (sized for config_.levels at construction)
  int levels_used_ = 0;        // levels of it in use; 0: not initialised
  Level first_;                // the level-0 template at acquisition
  Level drift_;                // first_ rescaled to an image level, for drift correction
  std::vector<Level> retaken_;
  cv::Mat descriptor_;
  cv::Point2f origin_;   // centre at acquisition, level 0
  Warp w_;               // relative to the current template
  double base_a_ = 0, base_b_ = 0;  // the current template's own similarity to the first
  double last_scale_ = 1.0;         // since acquisition, at the last frame
  // The centre's motion over the last frame (level-0 px): the start of the
  // next alignment. The camera pans and the robot drives smoothly, so this
  // brings the coarse level's start within a fraction of its motion.
  double motion_x_ = 0, motion_y_ = 0;
  std::vector<float> samples_, residual_, window_;
  std::vector<std::uint16_t> outside_;  // template pixels off the image at the last sample()
  std::size_t outside_count_ = 0;
};

// A square grey patch around `centre` (sub-pixel), zero mean and unit
// variance: the SSD marker's invariant descriptor. Empty off the image.
cv::Mat normalised_patch(const cv::Mat& grey, cv::Point2f centre, int size);
// The same into `out`, reusing its buffer when it has that size (a buffer
// others share is written through: release it first to keep theirs).
void normalised_patch(const cv::Mat& grey, cv::Point2f centre, int size, cv::Mat& out);

// Good patches to track: corners of strong texture (minimum eigenvalue of
// the structure tensor), spread at least min_distance apart, away from the
// border, inside `roi`.
std::vector<cv::Point2f> select_patches(const cv::Mat& grey, int max_count, int patch, double min_distance,
                                        cv::Rect roi = cv::Rect());

}  // namespace pipeline
