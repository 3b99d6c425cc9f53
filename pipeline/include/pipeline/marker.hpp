// Markers, in the paper's sense: distinctive visual entities with invariant
// properties (what they look like, used to recognise them again) and a
// dynamic state (where they are in the current image). Three kinds, as the
// paper used: SSD patches, colour patches and rectangles.
#pragma once

#include <opencv2/core.hpp>

#include <array>
#include <cstdint>

namespace pipeline {

enum class MarkerKind : uint8_t { SsdPatch, ColourPatch, Rectangle };
const char* marker_kind_name(MarkerKind k);

// Invariant descriptor: what stays the same under the small view changes of
// the robot's motion.
struct MarkerDescriptor {
  // SSD patch: the template, zero-mean and unit-variance (brightness and
  // contrast normalised), CV_32F, square.
  cv::Mat patch;
  // Colour patch: hue-saturation histogram (CV_32F, normalised to sum 1) and
  // size in pixels when first seen.
  cv::Mat hs_histogram;
  float area_px = 0.0f;
  // Rectangle: aspect ratio (mean width / mean height of the image quad),
  // interior grey mean and standard deviation, and edge contrast.
  float aspect = 0.0f;
  float interior_mean = 0.0f;
  float interior_stddev = 0.0f;
  float edge_contrast = 0.0f;
  // Rectangle: its outline shows in colour but not enough in grey, so it is
  // found and tracked on colour edges (RectangleFinder's colour find).
  bool colour_edges = false;
};

// Dynamic state in the current image (OpenCV pixel convention).
struct MarkerState {
  cv::Point2f position;            // centre
  float size = 0.0f;               // patch side, or sqrt(area)
  float angle = 0.0f;              // image rotation since acquisition, radians
  std::array<cv::Point2f, 4> corners{};  // rectangles: TL, TR, BR, BL
  float confidence = 0.0f;         // 0..1
  bool tracked = false;            // false once the tracker reports failure
};

struct Marker {
  uint32_t id = 0;  // stable for the marker's life, unique within a map
  MarkerKind kind = MarkerKind::SsdPatch;
  MarkerDescriptor descriptor;
  MarkerState state;
};

}  // namespace pipeline
