// The teach journal: the tracking loop hands each map edit (key scene,
// append, split, location, place) to a non-real-time writer thread that
// appends it to the map file and fdatasyncs it, so teaching never touches
// the disk. The producer side never allocates, locks or blocks: it encodes
// the record straight into one of a fixed set of preallocated slots and
// passes the slot's index through an rt::SpscRing; the writer returns the
// slot through a second ring once the bytes are queued in the file. Every
// record is durable within one poll period plus one write and fdatasync
// (5 ms + a few ms on a healthy disk; the promise is under 1 s).
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <span>
#include <string>
#include <thread>

#include "map_store/map_file.hpp"
#include "pipeline/map_edit_sink.hpp"
#include "rt/result.hpp"
#include "rt/spsc_ring.hpp"

namespace pipeline {

struct MapJournalConfig {
  std::size_t slots = 16;               // records in flight between the loop and the disk
  std::size_t slot_bytes = 256 * 1024;  // the largest record payload the loop may hand over
  int64_t poll_ns = 5'000'000;          // the writer's idle poll
  // Idle this long after a write, the writer seals the file (one small
  // Commit record and fdatasync), so that the last batch, too, is vouched
  // for and any later damage to it is refused rather than cut off.
  int64_t seal_after_ns = 200'000'000;
  // The one-line notes of prepare() (a map of an older format upgraded, and
  // where the old file was kept), from its caller's thread; unset: to stderr.
  std::function<void(const std::string&)> log;
  // Open with the map's templates and thumbnails left coded
  // (mapstore::Decode::Deferred): the caller runs mapstore::decode_deferred
  // on the map before anything reads their pixels.
  bool defer_decoding = false;
};

struct MapJournalStats {
  uint64_t queued = 0;          // tickets handed out
  uint64_t durable = 0;         // tickets written and fdatasync'ed
  uint64_t batches = 0;         // fdatasyncs
  uint64_t rejected_full = 0;   // pushes refused because every slot was in flight
  uint64_t rejected_size = 0;   // pushes refused because the record was larger than a slot
  int64_t max_latency_ns = 0;   // push to durable, worst record so far
};

class MapJournal {
 public:
  // Opens the map at `path` for teaching (recovering it: `map` receives what
  // is already there, `note` the torn-tail or stale-temp message, if any),
  // or creates it when it does not exist; then starts the writer thread.
  // A map of an older format version is left as it is (a session that only
  // repeats never writes it); records are refused on it until prepare().
  static rt::Result<std::unique_ptr<MapJournal>> open(const std::string& path, mapstore::Map& map, std::string& note,
                                                      const MapJournalConfig& config = {});
  ~MapJournal();  // close()
  MapJournal(const MapJournal&) = delete;
  MapJournal& operator=(const MapJournal&) = delete;

  // Producer side: one thread (the tracking loop). Each returns the record's
  // ticket (1, 2, 3, ... in push order), or 0 when nothing was queued
  // because every slot is in flight or the record is larger than a slot
  // (stats() says which); the caller keeps the edit and tries again later.
  uint64_t key_scene(const mapstore::KeyScene& k, bool append, std::span<const mapstore::OdometrySample> trail) noexcept;
  uint64_t append(uint32_t sequence, uint32_t key_scene, std::span<const mapstore::OdometrySample> trail) noexcept;
  uint64_t split(uint32_t sequence, uint32_t index, uint32_t new_sequence) noexcept;
  uint64_t location(const mapstore::Location& l) noexcept;
  uint64_t place(const mapstore::Place& p) noexcept;

  // Before teaching pushes its first record (navd: teach start, before the
  // robot may move): upgrades a map of an older format version
  // (mapstore::MapFile::upgrade; seconds on a kilometre's map, so never on
  // the writer's first batch) and logs its note, or its error. Nothing on a
  // current map.
  // On failure the file is as it was and the journal has not failed: nothing
  // was queued, and a later prepare() tries again. Any thread but the
  // writer; the producer must not push meanwhile.
  rt::Status prepare();
  // The map file's format version (older than mapstore::kFormatVersion until
  // prepare()). Takes the writer's lock: not from the producer.
  uint32_t version();

  // Any thread: tickets 1..durable() are on disk and fdatasync'ed.
  uint64_t durable() const noexcept { return durable_.load(std::memory_order_acquire); }
  // Any thread: the writer has hit an I/O error (error() has the first);
  // durable() advances again only if a later write and fdatasync succeed.
  bool failed() const noexcept { return failed_.load(std::memory_order_acquire); }
  std::string error() const;  // the writer's first error, once failed()
  MapJournalStats stats() const noexcept;

  // Writes, syncs and seals everything queued, stops the writer and closes
  // the file; the first I/O error, if there was one. Not from the producer.
  rt::Status close();

 private:
  struct Pending {
    uint32_t slot = 0;
    uint32_t size = 0;
    mapstore::RecordType type{};
    uint64_t ticket = 0;
    int64_t pushed_ns = 0;
  };

  MapJournal(mapstore::MapFile file, const MapJournalConfig& config);
  template <typename Encode>
  uint64_t push(mapstore::RecordType type, Encode&& encode) noexcept;
  void run();
  void fail(const std::string& message);  // writer side: keeps the first error

  std::mutex file_mutex_;  // the writer's batches and seals against prepare()
  mapstore::MapFile file_;
  const MapJournalConfig config_;
  std::unique_ptr<uint8_t[]> arena_;  // slots x slot_bytes
  rt::SpscRing<Pending> queue_;       // loop -> writer
  rt::SpscRing<uint32_t> free_;       // writer -> loop: slots to reuse
  uint64_t next_ticket_ = 1;          // producer only
  std::atomic<uint64_t> durable_{0};
  std::atomic<uint64_t> batches_{0};
  std::atomic<uint64_t> rejected_full_{0};
  std::atomic<uint64_t> rejected_size_{0};
  std::atomic<uint64_t> queued_{0};
  std::atomic<int64_t> max_latency_ns_{0};
  std::atomic<bool> failed_{false};
  std::atomic<bool> stop_{false};
  std::string error_;  // written by the writer before failed_ is set
  std::thread writer_;
};

// The map builder's edits into the journal, from the tracking loop. An edit
// the journal refuses (every slot in flight, or larger than a slot) stops
// the forwarding: later edits may name what was refused, and a file whose
// replay met such a reference would be refused whole, so the file stays a
// consistent prefix of the session instead. stalled() says so; the map in
// memory is complete, and a snapshot of it (after close) saves everything.
class JournalSink final : public MapEditSink {
 public:
  explicit JournalSink(MapJournal& journal) : journal_(journal) {}
  void key_scene(const mapstore::KeyScene& k, bool append, std::span<const mapstore::OdometrySample> trail) override {
    if (!stalled_) note(journal_.key_scene(k, append, trail));
  }
  void append(uint32_t sequence, uint32_t key_scene, std::span<const mapstore::OdometrySample> trail) override {
    if (!stalled_) note(journal_.append(sequence, key_scene, trail));
  }
  void split(uint32_t sequence, uint32_t index, uint32_t new_sequence) override {
    if (!stalled_) note(journal_.split(sequence, index, new_sequence));
  }
  void location(const mapstore::Location& l) override {
    if (!stalled_) note(journal_.location(l));
  }
  void place(const mapstore::Place& p) override {
    if (!stalled_) note(journal_.place(p));
  }
  // The journal ticket of the last edit handed over (durable once
  // MapJournal::durable() reaches it), and whether forwarding stopped.
  uint64_t last_ticket() const noexcept { return last_ticket_; }
  bool stalled() const noexcept { return stalled_; }

 private:
  void note(uint64_t ticket) noexcept {
    if (ticket == 0)
      stalled_ = true;
    else
      last_ticket_ = ticket;
  }
  MapJournal& journal_;
  uint64_t last_ticket_ = 0;
  bool stalled_ = false;
};

}  // namespace pipeline
