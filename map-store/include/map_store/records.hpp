// The journal's records: each is one edit of the Map (model.hpp), encoded as
// a little-endian payload. Encoders write into a caller's buffer without
// allocating and return the size the record needs, whether or not it fitted,
// so the tracking loop can encode straight into a fixed ring slot. A file is
// replayed by applying its records in order (apply_record).
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <span>
#include <string>
#include <vector>

#include "map_store/model.hpp"

namespace mapstore {

enum class RecordType : uint8_t {
  // Map::add_key_scene as format 1 wrote it (every descriptor in full, raw
  // thumbnail pixels): still read, written only by encode_key_scene_v1.
  KeySceneV1 = 1,
  Append = 2,    // Map::append
  Split = 3,     // Map::split
  Location = 4,  // Map::put_location
  Place = 5,     // Map::put_place
  Sequence = 6,  // Map::put_sequence (snapshots)
  // No edit: its header's durable_seq vouches for the records before it, so
  // that damage to the last batch written is not mistaken for a torn write
  // (MapFile::seal). Empty payload.
  Commit = 7,
  // Map::add_key_scene (format 2): shared descriptors by reference, the
  // thumbnail through its codec (thumbnail.hpp).
  KeyScene = 8,
};
const char* name(RecordType t);
bool known_record_type(uint8_t t);

std::size_t encode_key_scene(std::span<uint8_t> out, const KeyScene& k, bool append,
                             std::span<const OdometrySample> trail);
// As formats 2 and 3 wrote RecordType::KeyScene, for tests of reading old
// maps: SSD templates raw (no flag 0x08). The thumbnail is stored as it is
// coded: give it a codec-1 coding (or none) for a faithful old record.
std::size_t encode_key_scene_v3(std::span<uint8_t> out, const KeyScene& k, bool append,
                                std::span<const OdometrySample> trail);
// The format-1 layout (RecordType::KeySceneV1), for tests of reading old
// maps: every descriptor in full, the thumbnail's pixels raw.
std::size_t encode_key_scene_v1(std::span<uint8_t> out, const KeyScene& k, bool append,
                                std::span<const OdometrySample> trail);
std::size_t encode_append(std::span<uint8_t> out, uint32_t sequence, uint32_t key_scene,
                          std::span<const OdometrySample> trail);
std::size_t encode_split(std::span<uint8_t> out, uint32_t sequence, uint32_t index, uint32_t new_sequence);
std::size_t encode_location(std::span<uint8_t> out, const Location& l);
std::size_t encode_place(std::span<uint8_t> out, const Place& p);
std::size_t encode_sequence(std::span<uint8_t> out, const Sequence& s);

// Encodes into a new vector (for the non-real-time side: snapshots, tools).
template <typename Encode>
std::vector<uint8_t> encoded(Encode&& encode) {
  std::vector<uint8_t> v(encode(std::span<uint8_t>{}));
  encode(std::span<uint8_t>(v));
  return v;
}

// Decodes one payload and applies it; empty string, or what was wrong. With
// `defer`, a range-coded SSD template is kept as PatchDescriptor::coded and a
// coded thumbnail as Thumbnail::coded, their pixels left empty and their
// streams unchecked (the record's CRCs were), for decode_deferred.
std::string apply_record(Map& map, RecordType type, std::span<const uint8_t> payload, bool defer = false);

// Decodes what a deferred replay left coded: every template and thumbnail,
// in key-scene order (a shared template is decoded once, with its first
// sighting). Empty string, or the first key scene and marker whose stream is
// malformed (a map that passed its CRCs: written by a bug). Seconds on a
// kilometre's map: for a worker thread, never the tracking loop. `decoded`,
// when given, is called after each key scene with how many are done (navd's
// status says how far a big map's loading has come).
std::string decode_deferred(Map& map, const std::function<void(std::size_t)>& decoded = {});
// A range-coded SSD template (marker flag 0x08) of side x side into
// `pixels`; false when the stream is malformed.
bool decode_template(std::span<const uint8_t> coded, uint16_t side, std::vector<uint8_t>& pixels);

}  // namespace mapstore
