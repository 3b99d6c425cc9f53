// What a real camera adds to a perfect rendering: Gaussian sensor noise,
// defocus blur, slow exposure drift, and dropped frames. Deterministic for
// a seed, so a run can be replayed exactly.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>

namespace sim {

struct SensorEffectsConfig {
  double noise_sigma = 0.0;     // grey levels
  double blur_sigma = 0.0;      // pixels
  double exposure_drift = 0.0;  // gain swings by +- this fraction ...
  double exposure_period_s = 8.0;  // ... over this period
  double drop_probability = 0.0;
  uint64_t seed = 1;
};

class SensorEffects {
 public:
  explicit SensorEffects(SensorEffectsConfig config);
  // Applies the effects in place; returns false when this frame is dropped.
  bool apply(cv::Mat& frame, double t_s);
  bool any() const;

 private:
  SensorEffectsConfig config_;
  cv::RNG rng_;
  cv::Mat noise_;
};

}  // namespace sim
