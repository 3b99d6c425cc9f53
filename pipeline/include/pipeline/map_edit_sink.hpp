// Where the map builder's edits go besides its own Map, in the order made:
// navd's is the teach journal (JournalSink in map_journal.hpp). The edits
// are exactly the map's record types, so a sink that replays them onto a
// copy of the starting map rebuilds the builder's map.
#pragma once

#include <cstdint>
#include <span>

#include "map_store/model.hpp"

namespace pipeline {

class MapEditSink {
 public:
  virtual ~MapEditSink() = default;
  virtual void key_scene(const mapstore::KeyScene& k, bool append, std::span<const mapstore::OdometrySample> trail) = 0;
  virtual void append(uint32_t sequence, uint32_t key_scene, std::span<const mapstore::OdometrySample> trail) = 0;
  virtual void split(uint32_t sequence, uint32_t index, uint32_t new_sequence) = 0;
  virtual void location(const mapstore::Location& l) = 0;
  virtual void place(const mapstore::Place& p) = 0;
};

}  // namespace pipeline
