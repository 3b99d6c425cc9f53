// Marker names: see pipeline/marker.hpp.
#include "pipeline/marker.hpp"

namespace pipeline {

const char* marker_kind_name(MarkerKind k) {
  switch (k) {
    case MarkerKind::SsdPatch: return "ssd-patch";
    case MarkerKind::ColourPatch: return "colour-patch";
    case MarkerKind::Rectangle: return "rectangle";
  }
  return "?";
}

}  // namespace pipeline
