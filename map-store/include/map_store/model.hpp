// The map's data model, in the paper's words: key scenes (the scenes a
// sequence stores, each with the markers that re-find it), sequences (ordered
// key scenes plus the odometry recorded between consecutive ones), locations
// (equivalent key scenes of different sequences) and places (MARK names).
// Plain values with no vision types: pipeline/ converts its markers to and
// from these, so the store never depends on how markers are tracked.
#pragma once

#include <algorithm>
#include <array>
#include <cstdint>
#include <initializer_list>
#include <memory>
#include <span>
#include <string>
#include <vector>

namespace mapstore {

// A descriptor's values, shared by the copies of it (copy on write). An SSD
// or colour marker's descriptor does not change while it is tracked, and
// every key scene that holds the marker holds it: a copy costs a reference,
// not an allocation (Map::add_key_scene in the tracking loop) and not the
// bytes again (a map in memory held every descriptor once per key scene).
// Reads never copy; a change to a buffer another copy shares copies it
// first. Teaching hands in buffers made beforehand (reserved()), so a new
// descriptor costs no allocation either while their capacity lasts.
template <typename T>
class SharedBuffer {
 public:
  SharedBuffer() = default;
  SharedBuffer(std::vector<T> v) : v_(std::make_shared<std::vector<T>>(std::move(v))) {}
  SharedBuffer(std::initializer_list<T> v) : SharedBuffer(std::vector<T>(v)) {}
  // An empty buffer with room for `capacity` values (made ahead of use).
  static SharedBuffer reserved(std::size_t capacity) {
    SharedBuffer b;
    b.v_ = std::make_shared<std::vector<T>>();
    b.v_->reserve(capacity);
    return b;
  }

  std::size_t size() const { return v_ ? v_->size() : 0; }
  bool empty() const { return size() == 0; }
  std::size_t capacity() const { return v_ ? v_->capacity() : 0; }
  const T* data() const { return v_ ? v_->data() : nullptr; }
  const T* begin() const { return data(); }
  const T* end() const { return data() + size(); }
  const T& operator[](std::size_t i) const { return (*v_)[i]; }
  std::span<const T> span() const { return {data(), size()}; }
  // Another copy holds the same values (a reference, not equal values).
  bool shares(const SharedBuffer& o) const { return v_ != nullptr && v_ == o.v_; }

  // The values to change, unshared first (copied when another copy holds them).
  std::vector<T>& edit() {
    if (!v_) v_ = std::make_shared<std::vector<T>>();
    else if (v_.use_count() > 1) v_ = std::make_shared<std::vector<T>>(*v_);
    return *v_;
  }
  T* data() { return edit().data(); }
  T* begin() { return data(); }
  T* end() { return data() + size(); }
  T& operator[](std::size_t i) { return edit()[i]; }
  void resize(std::size_t n) { edit().resize(n); }
  void assign(std::size_t n, const T& v) { edit().assign(n, v); }
  template <typename It>
  void assign(It first, It last) { edit().assign(first, last); }
  void push_back(const T& v) { edit().push_back(v); }
  // Empties this copy; a buffer it held alone keeps its room.
  void clear() {
    if (v_ && v_.use_count() == 1) v_->clear();
    else v_.reset();
  }

  bool operator==(const SharedBuffer& o) const { return v_ == o.v_ || std::ranges::equal(span(), o.span()); }
  bool operator==(const std::vector<T>& o) const { return std::ranges::equal(span(), std::span<const T>(o)); }

 private:
  std::shared_ptr<std::vector<T>> v_;
};

enum class MarkerKind : uint8_t { SsdPatch = 0, ColourPatch = 1, Rectangle = 2 };
// Why a key scene was recorded: the paper's scene-change rule plus the
// guide's events.
enum class Reason : uint8_t { Start = 0, Appeared = 1, Disappeared = 2, Junction = 3, Mark = 4, End = 5 };
enum class LocationKind : uint8_t { Convergence = 0, Divergence = 1, Both = 2 };

const char* name(MarkerKind k);
const char* name(Reason r);
const char* name(LocationKind k);

struct Point2 {
  float x = 0.0f, y = 0.0f;
  bool operator==(const Point2&) const = default;
};

// Odometry pose (the robot's own dead reckoning, never ground truth).
struct Pose {
  double x_m = 0.0, y_m = 0.0, steer_rad = 0.0, turret_rad = 0.0;
  bool operator==(const Pose&) const = default;
};

// One subsampled odometry reading between two key scenes; float is enough
// for the bounded replay across a gap (sub-millimetre over a kilometre).
struct OdometrySample {
  double t_s = 0.0;
  float x_m = 0.0f, y_m = 0.0f, steer_rad = 0.0f, turret_rad = 0.0f;
  bool operator==(const OdometrySample&) const = default;
};
using Trail = std::vector<OdometrySample>;

struct SourceFrame {
  uint64_t seq = 0;     // the camera frame's sequence number
  double stamp_s = 0.0;
  std::string file;     // image file name when taught from a recording, else empty
  bool operator==(const SourceFrame&) const = default;
};

// SSD patch: the grey template pixels, side x side, row-major. A map
// opened with its decoding deferred (MapFile::open's Decode::Deferred) holds
// a range-coded template as `coded` (the file's bytes) and no pixels until
// decode_deferred (records.hpp) decodes it; equality is of the pixels the
// two stand for.
struct PatchDescriptor {
  uint16_t side = 0;
  SharedBuffer<uint8_t> pixels;
  std::vector<uint8_t> coded;
  bool operator==(const PatchDescriptor& o) const;
};

// Colour patch: hue-saturation histogram (hue_bins x saturation_bins,
// row-major, normalised to sum 1) and its size in pixels when first seen.
struct ColourDescriptor {
  uint16_t hue_bins = 0, saturation_bins = 0;
  SharedBuffer<float> histogram;
  float area_px = 0.0f;
  bool operator==(const ColourDescriptor&) const = default;
};

// Rectangle: what the paper matched rectangles by.
struct RectangleDescriptor {
  float aspect = 0.0f, interior_mean = 0.0f, interior_stddev = 0.0f, edge_contrast = 0.0f;
  bool colour_edges = false;  // found on colour edges (re-found and tracked on them)
  bool operator==(const RectangleDescriptor&) const = default;
};

// Point markers: depth along the key scene camera's optical axis and height
// relative to the camera, from the teach run's odometry baseline; `known`
// is false where the baseline did not make them observable.
struct DepthEstimate {
  bool known = false;
  float depth_m = 0.0f, depth_var = 0.0f, height_m = 0.0f, height_var = 0.0f;
  bool operator==(const DepthEstimate&) const = default;
};

struct Marker {
  uint32_t id = 0;  // unique within the map
  MarkerKind kind = MarkerKind::SsdPatch;
  // Image quadrilateral in OpenCV pixels, in order around it (a point
  // marker's patch square).
  std::array<Point2, 4> corners{};
  // Only the descriptor of `kind` is stored; the others stay empty.
  PatchDescriptor patch;
  ColourDescriptor colour;
  RectangleDescriptor rectangle;
  DepthEstimate depth;
  // An SSD or colour marker's descriptor does not change while it is
  // tracked, so a file stores it once: true says it is the one of the same
  // marker id in an earlier key scene. Map::add_key_scene shares it in (its
  // buffers are the earlier one's), so every marker of a map in memory holds
  // its descriptor.
  bool shared_descriptor = false;
  bool operator==(const Marker&) const = default;
};

struct Thumbnail {
  uint16_t width = 0, height = 0;
  std::vector<uint8_t> pixels;  // grey, row-major
  // The file's form (thumbnail.hpp): empty, the pixels are stored raw; else
  // the codec's bytes, whose decoding `pixels` is (still empty in a map
  // opened with its decoding deferred, until decode_deferred). Equal
  // thumbnails have the same coded bytes, or the same raw pixels.
  std::vector<uint8_t> coded;
  bool operator==(const Thumbnail& o) const;
};

struct KeyScene {
  uint32_t id = 0;
  uint32_t sequence = 0;  // the sequence it was recorded in
  SourceFrame frame;
  Pose pose;
  Reason reason = Reason::Start;
  bool servoable = false;  // C(s) held when it was recorded
  std::vector<Marker> markers;
  Thumbnail thumbnail;
  bool operator==(const KeyScene&) const = default;
};

// trails[i] is the odometry from key_scenes[i] to key_scenes[i + 1], so
// trails.size() == key_scenes.size() - 1 (none for an empty sequence).
struct Sequence {
  uint32_t id = 0;
  std::vector<uint32_t> key_scenes;
  std::vector<Trail> trails;
  bool operator==(const Sequence&) const = default;
};

struct Location {
  uint32_t id = 0;
  LocationKind kind = LocationKind::Convergence;
  std::vector<uint32_t> key_scenes;  // equivalent scenes of different sequences
  bool operator==(const Location&) const = default;
};

struct Place {
  std::string name;  // the MARK name
  uint32_t key_scene = 0;
  bool operator==(const Place&) const = default;
};

// The map as replayed from its file. The editing operations are exactly the
// journal's records, so replay and live teaching share one set of rules; each
// returns an empty string or what made the edit invalid.
struct Map {
  std::vector<KeyScene> key_scenes;
  std::vector<Sequence> sequences;
  std::vector<Location> locations;
  std::vector<Place> places;

  const KeyScene* key_scene(uint32_t id) const;
  const Sequence* sequence(uint32_t id) const;
  const Location* location(uint32_t id) const;
  const Place* place(const std::string& name) const;

  // A new key scene; with `append`, also appended to its own sequence with
  // the odometry that led to it. Its shared descriptors are shared in from
  // the latest earlier key scene holding the same marker. `room`, when
  // given, is an empty trail whose buffer the stored trail takes (teaching
  // makes them ahead, so recording allocates nothing while its capacity
  // holds the trail).
  std::string add_key_scene(KeyScene k, bool append, std::span<const OdometrySample> trail, Trail* room = nullptr);
  // An existing key scene appended to a sequence (created when new), e.g.
  // the divergence's S_new = (s_i, s_viewed); `room` as above.
  std::string append(uint32_t sequence, uint32_t key_scene, std::span<const OdometrySample> trail,
                     Trail* room = nullptr);
  // (s_0..s_n) becomes (s_0..s_index) and, as `new_sequence`, (s_index..s_n).
  std::string split(uint32_t sequence, uint32_t index, uint32_t new_sequence);
  std::string put_location(Location l);  // added, or replaced by id
  std::string put_place(Place p);        // added, or replaced by name
  std::string put_sequence(Sequence s);  // added, or replaced by id (snapshots)

  bool operator==(const Map&) const = default;
};

}  // namespace mapstore
