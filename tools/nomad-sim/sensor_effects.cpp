// SensorEffects: see sensor_effects.hpp.
#include "sensor_effects.hpp"

#include <opencv2/imgproc.hpp>

#include <cmath>
#include <numbers>

namespace sim {

SensorEffects::SensorEffects(SensorEffectsConfig config) : config_(config), rng_(config.seed) {}

bool SensorEffects::any() const {
  return config_.noise_sigma > 0 || config_.blur_sigma > 0 || config_.exposure_drift > 0 ||
         config_.drop_probability > 0;
}

bool SensorEffects::apply(cv::Mat& frame, double t_s) {
  if (config_.drop_probability > 0 && rng_.uniform(0.0, 1.0) < config_.drop_probability) return false;
  if (config_.blur_sigma > 0) cv::GaussianBlur(frame, frame, cv::Size(), config_.blur_sigma);
  if (config_.exposure_drift > 0) {
    const double gain = 1.0 + config_.exposure_drift * std::sin(2 * std::numbers::pi * t_s / config_.exposure_period_s);
    frame.convertTo(frame, -1, gain);
  }
  if (config_.noise_sigma > 0) {
    noise_.create(frame.size(), CV_MAKETYPE(CV_16S, frame.channels()));
    rng_.fill(noise_, cv::RNG::NORMAL, 0.0, config_.noise_sigma);
    cv::add(frame, noise_, frame, cv::noArray(), frame.type());
  }
  return true;
}

}  // namespace sim
