// Payload layouts of the journal's records, field by field (README.md has
// them as tables). Counts are u32, strings u16 length + bytes, floats IEEE
// little-endian; only the descriptor of a marker's kind is stored, and a
// colour histogram only by its non-zero bins (most of the 960 are empty).
#include "map_store/records.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <unordered_map>
#include <vector>

#include "bytes.hpp"
#include "map_store/thumbnail.hpp"
#include "range_coder.hpp"

namespace mapstore {

using detail::ByteReader;
using detail::ByteWriter;

const char* name(RecordType t) {
  switch (t) {
    case RecordType::KeySceneV1: return "key_scene_v1";
    case RecordType::KeyScene: return "key_scene";
    case RecordType::Append: return "append";
    case RecordType::Split: return "split";
    case RecordType::Location: return "location";
    case RecordType::Place: return "place";
    case RecordType::Sequence: return "sequence";
    case RecordType::Commit: return "commit";
  }
  return "unknown";
}

bool known_record_type(uint8_t t) { return t >= 1 && t <= 8; }

namespace {

constexpr std::size_t kSampleBytes = 8 + 4 * 4;

void put_string(ByteWriter& w, const std::string& s) {
  const auto n = static_cast<uint16_t>(std::min<std::size_t>(s.size(), UINT16_MAX));
  w.put(n);
  w.bytes(s.data(), n);
}

std::string get_string(ByteReader& r) {
  const auto n = r.get<uint16_t>();
  std::string s(r.ok() ? n : 0, '\0');
  r.bytes(s.data(), s.size());
  return s;
}

void put_ids(ByteWriter& w, const std::vector<uint32_t>& ids) {
  w.put(static_cast<uint32_t>(ids.size()));
  w.bytes(ids.data(), ids.size() * sizeof(uint32_t));
}

std::vector<uint32_t> get_ids(ByteReader& r) {
  std::vector<uint32_t> ids(r.count(sizeof(uint32_t)));
  r.bytes(ids.data(), ids.size() * sizeof(uint32_t));
  return ids;
}

void put_trail(ByteWriter& w, std::span<const OdometrySample> trail) {
  w.put(static_cast<uint32_t>(trail.size()));
  for (const auto& s : trail) {
    w.put(s.t_s);
    w.put(s.x_m);
    w.put(s.y_m);
    w.put(s.steer_rad);
    w.put(s.turret_rad);
  }
}

Trail get_trail(ByteReader& r) {
  Trail t(r.count(kSampleBytes));
  for (auto& s : t) {
    s.t_s = r.get<double>();
    s.x_m = r.get<float>();
    s.y_m = r.get<float>();
    s.steer_rad = r.get<float>();
    s.turret_rad = r.get<float>();
  }
  return t;
}

// Format 2 adds a flags byte after the kind. 0x01 (point markers): the
// descriptor is shared, not stored here. Format 3 (the same record type; a
// file of either version is decoded alike): 0x02 (rectangles): found on
// colour edges. 0x04 (point markers): the corners are the axis-aligned box
// (x0, y0), (x1, y0), (x1, y1), (x0, y1), stored as those four floats (16
// bytes, not 32): a point marker's patch square is one, bit for bit, and no
// arithmetic on the floats can change them.
constexpr uint8_t kMarkerShared = 0x01;
constexpr uint8_t kMarkerColourEdges = 0x02;
constexpr uint8_t kMarkerBox = 0x04;
// Format 4: 0x08 (SSD patches): the template's pixels range-coded, lossless
// (u16 side, u32 byte count, the coder's bytes): each pixel's residual from
// LOCO-I's median predictor, modelled by the local gradient. Templates of
// real views come to about two thirds of their size; a template the coding
// would not shrink is stored raw, without the flag.
constexpr uint8_t kMarkerCodedTemplate = 0x08;
constexpr int kMaxCodedTemplateSide = 255;

struct TemplateModels {
  detail::BitModel zero[7], magnitude[7][detail::kMaxExpGolombBits + 1];
};

// The median predictor of pixel (x, y) from its left a, upper b and upper
// left c neighbours (128 outside the template), and its context: how busy
// those neighbours are.
struct Prediction {
  int value = 0, context = 0;
};
Prediction predict(const uint8_t* p, int side, int x, int y) {
  const int a = x > 0 ? p[y * side + x - 1] : y > 0 ? p[(y - 1) * side + x] : 128;
  const int b = y > 0 ? p[(y - 1) * side + x] : a;
  const int c = x > 0 && y > 0 ? p[(y - 1) * side + x - 1] : b;
  const int value = c >= std::max(a, b) ? std::min(a, b) : c <= std::min(a, b) ? std::max(a, b) : a + b - c;
  const int activity = std::abs(a - c) + std::abs(b - c);
  const int context = activity < 2 ? 0 : activity < 4 ? 1 : activity < 8 ? 2 : activity < 16 ? 3 : activity < 32 ? 4
                      : activity < 64 ? 5 : 6;
  return {value, context};
}

struct WriterSink {
  ByteWriter& w;
  void put(uint8_t b) { w.put(b); }
};

void put_coded_template(ByteWriter& w, const PatchDescriptor& t) {
  TemplateModels m;
  WriterSink sink{w};
  detail::RangeEncoder<WriterSink> e(sink);
  const int side = t.side;
  for (int y = 0; y < side; ++y)
    for (int x = 0; x < side; ++x) {
      const Prediction p = predict(t.pixels.data(), side, x, y);
      const int r = t.pixels[static_cast<std::size_t>(y) * side + x] - p.value;
      e.bit(m.zero[p.context], r != 0);
      if (r == 0) continue;
      e.bypass(r < 0);
      e.exp_golomb(m.magnitude[p.context], static_cast<uint32_t>(std::abs(r) - 1));
    }
  e.finish();
}

bool get_coded_template(std::span<const uint8_t> coded, uint16_t template_side, std::vector<uint8_t>& pixels) {
  if (template_side == 0 || template_side > kMaxCodedTemplateSide) return false;
  TemplateModels m;
  detail::RangeDecoder d(coded);
  const int side = template_side;
  pixels.assign(static_cast<std::size_t>(side) * side, 0);
  for (int y = 0; y < side && d.ok(); ++y)
    for (int x = 0; x < side; ++x) {
      const Prediction p = predict(pixels.data(), side, x, y);
      int r = 0;
      if (d.bit(m.zero[p.context]) != 0) {
        const bool negative = d.bypass() != 0;
        uint32_t v = 0;
        if (!d.exp_golomb(m.magnitude[p.context], v) || v > 254) return false;
        r = negative ? -static_cast<int>(v + 1) : static_cast<int>(v + 1);
      }
      const int value = p.value + r;
      if (value < 0 || value > 255) return false;
      pixels[static_cast<std::size_t>(y) * side + x] = static_cast<uint8_t>(value);
    }
  return d.done();
}

bool is_box(const std::array<Point2, 4>& c) {
  return c[1].y == c[0].y && c[2].x == c[1].x && c[3].x == c[0].x && c[3].y == c[2].y;
}

void put_marker(ByteWriter& w, const Marker& m, bool v2, bool coded_templates) {
  // A deferred map's template as the file had it: its bytes again (no
  // decoding, no coding). Only the format-3 and -1 writers (tests) need
  // pixels from it.
  if (!m.patch.coded.empty() && !(v2 && m.shared_descriptor) && m.kind == MarkerKind::SsdPatch &&
      !coded_templates) {
    Marker decoded = m;
    decoded.patch.coded.clear();
    if (!decode_template(m.patch.coded, m.patch.side, decoded.patch.pixels.edit())) decoded.patch.pixels.clear();
    return put_marker(w, decoded, v2, coded_templates);
  }
  w.put(m.id);
  w.put(m.kind);
  const bool point = m.kind != MarkerKind::Rectangle;
  const bool shared = v2 && m.shared_descriptor && point;
  const bool box = v2 && point && is_box(m.corners);
  const std::size_t flags_at = w.size();
  const auto flags = static_cast<uint8_t>((shared ? kMarkerShared : 0) | (box ? kMarkerBox : 0) |
                                          (!point && m.rectangle.colour_edges ? kMarkerColourEdges : 0));
  if (v2) w.put(flags);
  if (box) {
    w.put(m.corners[0].x);
    w.put(m.corners[0].y);
    w.put(m.corners[2].x);
    w.put(m.corners[2].y);
  } else {
    for (const auto& c : m.corners) {
      w.put(c.x);
      w.put(c.y);
    }
  }
  if (!shared) switch (m.kind) {
    case MarkerKind::SsdPatch: {
      w.put(m.patch.side);
      if (!m.patch.coded.empty()) {
        const auto coded_flags = static_cast<uint8_t>(flags | kMarkerCodedTemplate);
        w.patch(flags_at, &coded_flags, sizeof coded_flags);
        w.put(static_cast<uint32_t>(m.patch.coded.size()));
        w.bytes(m.patch.coded.data(), m.patch.coded.size());
        break;
      }
      const std::size_t count_at = w.size();
      w.put(static_cast<uint32_t>(m.patch.pixels.size()));
      const std::size_t start = w.size();
      const bool codable = coded_templates && m.patch.side <= kMaxCodedTemplateSide && m.patch.side > 0 &&
                           m.patch.pixels.size() == std::size_t{m.patch.side} * m.patch.side;
      if (codable) {
        put_coded_template(w, m.patch);
        const std::size_t coded = w.size() - start;
        if (coded < m.patch.pixels.size()) {
          const auto count = static_cast<uint32_t>(coded);
          const auto coded_flags = static_cast<uint8_t>(flags | kMarkerCodedTemplate);
          w.patch(count_at, &count, sizeof count);
          w.patch(flags_at, &coded_flags, sizeof coded_flags);
          break;
        }
        w.rewind(start);
      }
      w.bytes(m.patch.pixels.data(), m.patch.pixels.size());
      break;
    }
    case MarkerKind::ColourPatch: {
      const auto& c = m.colour;
      w.put(c.hue_bins);
      w.put(c.saturation_bins);
      w.put(c.area_px);
      w.put(static_cast<uint32_t>(c.histogram.size()));
      uint32_t nonzero = 0;
      for (float v : c.histogram) nonzero += v != 0.0f;
      w.put(nonzero);
      for (std::size_t i = 0; i < c.histogram.size(); ++i) {
        if (c.histogram[i] == 0.0f) continue;
        w.put(static_cast<uint32_t>(i));
        w.put(c.histogram[i]);
      }
      break;
    }
    case MarkerKind::Rectangle:
      w.put(m.rectangle.aspect);
      w.put(m.rectangle.interior_mean);
      w.put(m.rectangle.interior_stddev);
      w.put(m.rectangle.edge_contrast);
      break;
  }
  w.put(static_cast<uint8_t>(m.depth.known));
  if (m.depth.known) {
    w.put(m.depth.depth_m);
    w.put(m.depth.depth_var);
    w.put(m.depth.height_m);
    w.put(m.depth.height_var);
  }
}

bool get_marker(ByteReader& r, Marker& m, bool v2, bool defer) {
  m.id = r.get<uint32_t>();
  const auto kind = r.get<uint8_t>();
  if (kind > static_cast<uint8_t>(MarkerKind::Rectangle)) return false;
  m.kind = static_cast<MarkerKind>(kind);
  uint8_t flags = 0;
  if (v2) {
    flags = r.get<uint8_t>();
    const uint8_t allowed = m.kind == MarkerKind::Rectangle ? kMarkerColourEdges
                            : m.kind == MarkerKind::SsdPatch ? kMarkerShared | kMarkerBox | kMarkerCodedTemplate
                                                             : kMarkerShared | kMarkerBox;
    if ((flags & ~allowed) != 0) return false;
    if ((flags & kMarkerShared) != 0 && (flags & kMarkerCodedTemplate) != 0) return false;
    m.shared_descriptor = (flags & kMarkerShared) != 0;
  }
  if ((flags & kMarkerBox) != 0) {
    const float x0 = r.get<float>(), y0 = r.get<float>(), x1 = r.get<float>(), y1 = r.get<float>();
    m.corners = {{{x0, y0}, {x1, y0}, {x1, y1}, {x0, y1}}};
  } else {
    for (auto& c : m.corners) {
      c.x = r.get<float>();
      c.y = r.get<float>();
    }
  }
  if (!m.shared_descriptor) switch (m.kind) {  // shared: Map::add_key_scene shares it in
    case MarkerKind::SsdPatch: {
      m.patch.side = r.get<uint16_t>();
      if ((flags & kMarkerCodedTemplate) != 0) {
        const auto n = r.count(1);
        if (!r.ok() || m.patch.side == 0 || m.patch.side > kMaxCodedTemplateSide) return false;
        if (defer) {
          m.patch.coded.resize(n);
          r.bytes(m.patch.coded.data(), m.patch.coded.size());
          if (!r.ok() || m.patch.coded.empty()) return false;
          break;
        }
        thread_local std::vector<uint8_t> coded;
        coded.resize(n);
        r.bytes(coded.data(), coded.size());
        if (!r.ok() || !get_coded_template(coded, m.patch.side, m.patch.pixels.edit())) return false;
        break;
      }
      m.patch.pixels.resize(r.count(1));
      r.bytes(m.patch.pixels.data(), m.patch.pixels.size());
      if (m.patch.pixels.size() != std::size_t{m.patch.side} * m.patch.side) return false;
      break;
    }
    case MarkerKind::ColourPatch: {
      auto& c = m.colour;
      c.hue_bins = r.get<uint16_t>();
      c.saturation_bins = r.get<uint16_t>();
      c.area_px = r.get<float>();
      const auto bins = r.get<uint32_t>();
      if (bins != uint32_t{c.hue_bins} * c.saturation_bins) return false;
      const auto nonzero = r.count(8);
      if (nonzero > bins) return false;
      c.histogram.assign(bins, 0.0f);
      for (uint32_t k = 0; k < nonzero && r.ok(); ++k) {
        const auto i = r.get<uint32_t>();
        const auto v = r.get<float>();
        if (i >= bins) return false;
        c.histogram[i] = v;
      }
      break;
    }
    case MarkerKind::Rectangle:
      m.rectangle.colour_edges = (flags & kMarkerColourEdges) != 0;
      m.rectangle.aspect = r.get<float>();
      m.rectangle.interior_mean = r.get<float>();
      m.rectangle.interior_stddev = r.get<float>();
      m.rectangle.edge_contrast = r.get<float>();
      break;
  }
  const auto known = r.get<uint8_t>();
  if (known > 1) return false;
  m.depth.known = known == 1;
  if (m.depth.known) {
    m.depth.depth_m = r.get<float>();
    m.depth.depth_var = r.get<float>();
    m.depth.height_m = r.get<float>();
    m.depth.height_var = r.get<float>();
  }
  return r.ok();
}

template <typename Body>
std::size_t encode_with(std::span<uint8_t> out, Body&& body) {
  ByteWriter w(out);
  body(w);
  return w.size();
}

std::string malformed(RecordType t, const ByteReader& r) {
  return std::string("malformed ") + name(t) + " payload (at payload byte " + std::to_string(r.pos()) + ")";
}

}  // namespace

namespace {

std::size_t encode_key_scene_as(std::span<uint8_t> out, const KeyScene& k, bool append,
                                std::span<const OdometrySample> trail, bool v2, bool coded_templates) {
  return encode_with(out, [&](ByteWriter& w) {
    w.put(k.id);
    w.put(k.sequence);
    w.put(k.frame.seq);
    w.put(k.frame.stamp_s);
    put_string(w, k.frame.file);
    w.put(k.pose.x_m);
    w.put(k.pose.y_m);
    w.put(k.pose.steer_rad);
    w.put(k.pose.turret_rad);
    w.put(k.reason);
    w.put(static_cast<uint8_t>(k.servoable));
    w.put(static_cast<uint32_t>(k.markers.size()));
    for (const auto& m : k.markers) put_marker(w, m, v2, coded_templates);
    w.put(k.thumbnail.width);
    w.put(k.thumbnail.height);
    const bool coded = v2 && !k.thumbnail.coded.empty();
    if (v2) w.put(coded ? thumbnail_codec(k.thumbnail.coded) : ThumbnailCodec::Raw);
    const auto& bytes = coded ? k.thumbnail.coded : k.thumbnail.pixels;
    w.put(static_cast<uint32_t>(bytes.size()));
    w.bytes(bytes.data(), bytes.size());
    w.put(static_cast<uint8_t>(append));
    put_trail(w, trail);
  });
}

}  // namespace

std::size_t encode_key_scene(std::span<uint8_t> out, const KeyScene& k, bool append,
                             std::span<const OdometrySample> trail) {
  return encode_key_scene_as(out, k, append, trail, true, true);
}

std::size_t encode_key_scene_v3(std::span<uint8_t> out, const KeyScene& k, bool append,
                                std::span<const OdometrySample> trail) {
  return encode_key_scene_as(out, k, append, trail, true, false);
}

std::size_t encode_key_scene_v1(std::span<uint8_t> out, const KeyScene& k, bool append,
                                std::span<const OdometrySample> trail) {
  return encode_key_scene_as(out, k, append, trail, false, false);
}

std::size_t encode_append(std::span<uint8_t> out, uint32_t sequence, uint32_t key_scene,
                          std::span<const OdometrySample> trail) {
  return encode_with(out, [&](ByteWriter& w) {
    w.put(sequence);
    w.put(key_scene);
    put_trail(w, trail);
  });
}

std::size_t encode_split(std::span<uint8_t> out, uint32_t sequence, uint32_t index, uint32_t new_sequence) {
  return encode_with(out, [&](ByteWriter& w) {
    w.put(sequence);
    w.put(index);
    w.put(new_sequence);
  });
}

std::size_t encode_location(std::span<uint8_t> out, const Location& l) {
  return encode_with(out, [&](ByteWriter& w) {
    w.put(l.id);
    w.put(l.kind);
    put_ids(w, l.key_scenes);
  });
}

std::size_t encode_place(std::span<uint8_t> out, const Place& p) {
  return encode_with(out, [&](ByteWriter& w) {
    put_string(w, p.name);
    w.put(p.key_scene);
  });
}

std::size_t encode_sequence(std::span<uint8_t> out, const Sequence& s) {
  return encode_with(out, [&](ByteWriter& w) {
    w.put(s.id);
    put_ids(w, s.key_scenes);
    w.put(static_cast<uint32_t>(s.trails.size()));
    for (const auto& t : s.trails) put_trail(w, t);
  });
}

bool decode_template(std::span<const uint8_t> coded, uint16_t side, std::vector<uint8_t>& pixels) {
  return get_coded_template(coded, side, pixels);
}

std::string decode_deferred(Map& map, const std::function<void(std::size_t)>& decoded) {
  // Marker id -> its latest sighting so far, whose pixels a shared copy of
  // the same stream takes instead of decoding it again.
  std::unordered_map<uint32_t, const Marker*> latest;
  latest.reserve(map.key_scenes.size() * 4);
  for (KeyScene& k : map.key_scenes) {
    Thumbnail& t = k.thumbnail;
    if (t.pixels.empty() && !t.coded.empty() && !decode_thumbnail(t.coded, t.width, t.height, t.pixels))
      return "key scene " + std::to_string(k.id) + ": malformed thumbnail";
    for (Marker& m : k.markers) {
      if (m.kind != MarkerKind::SsdPatch) continue;
      if (!m.patch.coded.empty()) {
        const auto it = latest.find(m.id);
        if (m.shared_descriptor && it != latest.end() && it->second->patch.side == m.patch.side &&
            it->second->patch.coded == m.patch.coded)
          m.patch.pixels = it->second->patch.pixels;
        else if (!decode_template(m.patch.coded, m.patch.side, m.patch.pixels.edit()))
          return "key scene " + std::to_string(k.id) + ": marker " + std::to_string(m.id) + ": malformed SSD template";
      }
      latest[m.id] = &m;
    }
    if (decoded) decoded(static_cast<std::size_t>(&k - map.key_scenes.data()) + 1);
  }
  // Decoded: the templates are as teaching made them, pixels only (a
  // snapshot codes them again).
  for (KeyScene& k : map.key_scenes)
    for (Marker& m : k.markers) m.patch.coded = {};
  return "";
}

std::string apply_record(Map& map, RecordType type, std::span<const uint8_t> payload, bool defer) {
  ByteReader r(payload);
  switch (type) {
    case RecordType::KeySceneV1:
    case RecordType::KeyScene: {
      const bool v2 = type == RecordType::KeyScene;
      KeyScene k;
      k.id = r.get<uint32_t>();
      k.sequence = r.get<uint32_t>();
      k.frame.seq = r.get<uint64_t>();
      k.frame.stamp_s = r.get<double>();
      k.frame.file = get_string(r);
      k.pose.x_m = r.get<double>();
      k.pose.y_m = r.get<double>();
      k.pose.steer_rad = r.get<double>();
      k.pose.turret_rad = r.get<double>();
      const auto reason = r.get<uint8_t>();
      const auto servoable = r.get<uint8_t>();
      if (reason > static_cast<uint8_t>(Reason::End) || servoable > 1) return malformed(type, r);
      k.reason = static_cast<Reason>(reason);
      k.servoable = servoable == 1;
      k.markers.resize(r.count(v2 ? 4 + 1 + 1 + 16 + 1 : 4 + 1 + 32 + 1));  // each marker's least
      for (auto& m : k.markers)
        if (!get_marker(r, m, v2, defer)) return malformed(type, r);
      k.thumbnail.width = r.get<uint16_t>();
      k.thumbnail.height = r.get<uint16_t>();
      const auto codec = v2 ? r.get<uint8_t>() : uint8_t{0};
      if (codec > static_cast<uint8_t>(ThumbnailCodec::DctRange)) return malformed(type, r);
      auto& bytes = codec == 0 ? k.thumbnail.pixels : k.thumbnail.coded;
      bytes.resize(r.count(1));
      r.bytes(bytes.data(), bytes.size());
      if (!r.ok()) return malformed(type, r);
      // The coded bytes say their codec too (thumbnail.hpp): they must agree.
      if (codec != 0 && (bytes.empty() || static_cast<uint8_t>(thumbnail_codec(bytes)) != codec))
        return malformed(type, r);
      if (codec == 0 && k.thumbnail.pixels.size() != std::size_t{k.thumbnail.width} * k.thumbnail.height)
        return malformed(type, r);
      if (codec != 0 && !defer &&
          !decode_thumbnail(k.thumbnail.coded, k.thumbnail.width, k.thumbnail.height, k.thumbnail.pixels))
        return malformed(type, r);
      const auto append = r.get<uint8_t>();
      const Trail trail = get_trail(r);
      if (append > 1 || !r.done()) return malformed(type, r);
      return map.add_key_scene(std::move(k), append == 1, trail);
    }
    case RecordType::Append: {
      const auto seq = r.get<uint32_t>();
      const auto key = r.get<uint32_t>();
      const Trail trail = get_trail(r);
      if (!r.done()) return malformed(type, r);
      return map.append(seq, key, trail);
    }
    case RecordType::Split: {
      const auto seq = r.get<uint32_t>();
      const auto index = r.get<uint32_t>();
      const auto new_seq = r.get<uint32_t>();
      if (!r.done()) return malformed(type, r);
      return map.split(seq, index, new_seq);
    }
    case RecordType::Location: {
      Location l;
      l.id = r.get<uint32_t>();
      const auto kind = r.get<uint8_t>();
      l.key_scenes = get_ids(r);
      if (kind > static_cast<uint8_t>(LocationKind::Both) || !r.done()) return malformed(type, r);
      l.kind = static_cast<LocationKind>(kind);
      return map.put_location(std::move(l));
    }
    case RecordType::Place: {
      Place p;
      p.name = get_string(r);
      p.key_scene = r.get<uint32_t>();
      if (!r.done()) return malformed(type, r);
      return map.put_place(std::move(p));
    }
    case RecordType::Sequence: {
      Sequence s;
      s.id = r.get<uint32_t>();
      s.key_scenes = get_ids(r);
      s.trails.resize(r.count(4));
      for (auto& t : s.trails) t = get_trail(r);
      if (!r.done()) return malformed(type, r);
      return map.put_sequence(std::move(s));
    }
    case RecordType::Commit:
      return payload.empty() ? "" : malformed(type, r);
  }
  return "unknown record type " + std::to_string(static_cast<int>(type));
}

}  // namespace mapstore
