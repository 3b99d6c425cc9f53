// The map's editing rules: the same checks guard live teaching and replay,
// so a file can only ever describe a map that teaching could have built.
#include "map_store/model.hpp"

#include <algorithm>

#include "map_store/records.hpp"

namespace mapstore {

const char* name(MarkerKind k) {
  switch (k) {
    case MarkerKind::SsdPatch: return "ssd";
    case MarkerKind::ColourPatch: return "colour";
    case MarkerKind::Rectangle: return "rectangle";
  }
  return "unknown";
}

const char* name(Reason r) {
  switch (r) {
    case Reason::Start: return "start";
    case Reason::Appeared: return "appeared";
    case Reason::Disappeared: return "disappeared";
    case Reason::Junction: return "junction";
    case Reason::Mark: return "mark";
    case Reason::End: return "end";
  }
  return "unknown";
}

const char* name(LocationKind k) {
  switch (k) {
    case LocationKind::Convergence: return "convergence";
    case LocationKind::Divergence: return "divergence";
    case LocationKind::Both: return "both";
  }
  return "unknown";
}

namespace {

template <typename V, typename Pred>
auto find_in(V& v, Pred pred) -> decltype(&*v.begin()) {
  auto it = std::find_if(v.begin(), v.end(), pred);
  return it == v.end() ? nullptr : &*it;
}

std::string id_text(const char* what, uint32_t id) { return std::string(what) + " " + std::to_string(id); }

}  // namespace

bool PatchDescriptor::operator==(const PatchDescriptor& o) const {
  if (side != o.side) return false;
  if (coded.empty() == o.coded.empty()) return coded.empty() ? pixels == o.pixels : coded == o.coded;
  // One decoded, one not: the pixels the coded one stands for.
  const PatchDescriptor& c = coded.empty() ? o : *this;
  const PatchDescriptor& p = coded.empty() ? *this : o;
  std::vector<uint8_t> decoded;
  return decode_template(c.coded, c.side, decoded) && p.pixels == decoded;
}

bool Thumbnail::operator==(const Thumbnail& o) const {
  if (width != o.width || height != o.height || coded != o.coded) return false;
  // The coded bytes decide the pixels; a deferred map's are not decoded yet.
  return coded.empty() ? pixels == o.pixels : pixels.empty() || o.pixels.empty() || pixels == o.pixels;
}

const KeyScene* Map::key_scene(uint32_t id) const {
  return find_in(key_scenes, [id](const KeyScene& k) { return k.id == id; });
}
const Sequence* Map::sequence(uint32_t id) const {
  return find_in(sequences, [id](const Sequence& s) { return s.id == id; });
}
const Location* Map::location(uint32_t id) const {
  return find_in(locations, [id](const Location& l) { return l.id == id; });
}
const Place* Map::place(const std::string& n) const {
  return find_in(places, [&n](const Place& p) { return p.name == n; });
}

std::string Map::add_key_scene(KeyScene k, bool append_it, std::span<const OdometrySample> trail, Trail* room) {
  if (key_scene(k.id) != nullptr) return id_text("duplicate key scene", k.id);
  for (auto& m : k.markers) {
    if (!m.shared_descriptor) continue;
    if (m.kind == MarkerKind::Rectangle) return id_text("shared descriptor of rectangle marker", m.id);
    // A marker's last sighting is nearly always in the last few key scenes.
    const Marker* earlier = nullptr;
    for (auto it = key_scenes.rbegin(); it != key_scenes.rend() && earlier == nullptr; ++it)
      earlier = find_in(it->markers, [&m](const Marker& e) { return e.id == m.id; });
    if (earlier == nullptr || earlier->kind != m.kind)
      return id_text("shared descriptor of a marker no earlier key scene holds: marker", m.id);
    m.patch = earlier->patch;
    m.colour = earlier->colour;
  }
  const uint32_t id = k.id, seq = k.sequence;
  key_scenes.push_back(std::move(k));
  if (!append_it) return trail.empty() ? "" : id_text("odometry trail without an append for key scene", id);
  std::string err = append(seq, id, trail, room);
  if (!err.empty()) key_scenes.pop_back();
  return err;
}

std::string Map::append(uint32_t seq_id, uint32_t key_id, std::span<const OdometrySample> trail, Trail* room) {
  if (key_scene(key_id) == nullptr) return id_text("append of unknown key scene", key_id);
  auto* s = find_in(sequences, [seq_id](const Sequence& x) { return x.id == seq_id; });
  if (s == nullptr || s->key_scenes.empty()) {
    if (!trail.empty()) return id_text("odometry trail before the first key scene of sequence", seq_id);
    if (s == nullptr) s = &sequences.emplace_back(Sequence{seq_id, {}, {}});
  } else {
    if (s->key_scenes.back() == key_id)
      return id_text("key scene appended twice in a row to sequence", seq_id) + " (" + id_text("key scene", key_id) + ")";
    if (room != nullptr) {
      room->assign(trail.begin(), trail.end());
      s->trails.push_back(std::move(*room));
    } else {
      s->trails.emplace_back(trail.begin(), trail.end());
    }
  }
  s->key_scenes.push_back(key_id);
  return "";
}

std::string Map::split(uint32_t seq_id, uint32_t index, uint32_t new_seq) {
  if (sequence(new_seq) != nullptr) return id_text("split into existing sequence", new_seq);
  auto* s = find_in(sequences, [seq_id](const Sequence& x) { return x.id == seq_id; });
  if (s == nullptr) return id_text("split of unknown sequence", seq_id);
  if (index == 0 || index + 1 >= s->key_scenes.size())
    return id_text("split of sequence", seq_id) + " at " + std::to_string(index) + " of " +
           std::to_string(s->key_scenes.size()) + " key scenes (must leave two non-trivial parts)";
  Sequence tail{new_seq, {s->key_scenes.begin() + index, s->key_scenes.end()},
                {s->trails.begin() + index, s->trails.end()}};
  s->key_scenes.resize(index + 1);
  s->trails.resize(index);
  sequences.push_back(std::move(tail));
  return "";
}

std::string Map::put_location(Location l) {
  if (l.key_scenes.empty()) return id_text("location without key scenes", l.id);
  for (uint32_t k : l.key_scenes)
    if (key_scene(k) == nullptr) return id_text("location", l.id) + " names unknown " + id_text("key scene", k);
  if (auto* old = find_in(locations, [&l](const Location& x) { return x.id == l.id; }))
    *old = std::move(l);
  else
    locations.push_back(std::move(l));
  return "";
}

std::string Map::put_place(Place p) {
  if (p.name.empty()) return "place without a name";
  if (key_scene(p.key_scene) == nullptr) return "place '" + p.name + "' names unknown " + id_text("key scene", p.key_scene);
  if (auto* old = find_in(places, [&p](const Place& x) { return x.name == p.name; }))
    *old = std::move(p);
  else
    places.push_back(std::move(p));
  return "";
}

std::string Map::put_sequence(Sequence s) {
  const std::size_t want_trails = s.key_scenes.empty() ? 0 : s.key_scenes.size() - 1;
  if (s.trails.size() != want_trails)
    return id_text("sequence", s.id) + " has " + std::to_string(s.trails.size()) + " odometry trails for " +
           std::to_string(s.key_scenes.size()) + " key scenes";
  for (uint32_t k : s.key_scenes)
    if (key_scene(k) == nullptr) return id_text("sequence", s.id) + " names unknown " + id_text("key scene", k);
  if (auto* old = find_in(sequences, [&s](const Sequence& x) { return x.id == s.id; }))
    *old = std::move(s);
  else
    sequences.push_back(std::move(s));
  return "";
}

}  // namespace mapstore
