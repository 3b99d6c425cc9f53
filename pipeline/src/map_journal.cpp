// The teach journal's two sides: the loop's encode-into-a-slot push, and the
// writer thread's drain, append, fdatasync and publish of durable tickets.
#include "pipeline/map_journal.hpp"

#include <sys/stat.h>

#include <algorithm>
#include <cassert>
#include <cerrno>
#include <cstdio>
#include <vector>

#include "rt/clock.hpp"

namespace pipeline {

using mapstore::RecordType;

rt::Result<std::unique_ptr<MapJournal>> MapJournal::open(const std::string& path, mapstore::Map& map,
                                                         std::string& note, const MapJournalConfig& config) {
  if (config.slots < 1 || config.slot_bytes < 1024 || config.slot_bytes > mapstore::kMaxRecordPayload)
    return rt::make_error("map journal: slots must be at least 1 and slot_bytes between 1 KiB and 16 MiB");
  mapstore::MapFile file;
  struct stat st {};
  mapstore::Status s;
  if (::stat(path.c_str(), &st) != 0 && errno == ENOENT) {
    s = mapstore::MapFile::create(path, file);
    map = mapstore::Map{};
    note.clear();
  } else {
    mapstore::ReadReport report;
    s = mapstore::MapFile::open(path, map, report, file,
                                config.defer_decoding ? mapstore::Decode::Deferred : mapstore::Decode::Now);
    note = report.note;
  }
  if (!s.ok()) return rt::make_error(s.message, s.code);
  return std::unique_ptr<MapJournal>(new MapJournal(std::move(file), config));
}

MapJournal::MapJournal(mapstore::MapFile file, const MapJournalConfig& config)
    : file_(std::move(file)),
      config_(config),
      arena_(new uint8_t[config.slots * config.slot_bytes]),
      queue_(config.slots),
      free_(config.slots) {
  for (uint32_t i = 0; i < config.slots; ++i) {
    const bool ok = free_.try_push(i);
    assert(ok);
    (void)ok;
  }
  writer_ = std::thread([this] { run(); });
}

MapJournal::~MapJournal() { (void)close(); }

template <typename Encode>
uint64_t MapJournal::push(RecordType type, Encode&& encode) noexcept {
  uint32_t* slot = free_.front();
  if (slot == nullptr) {
    rejected_full_.fetch_add(1, std::memory_order_relaxed);
    return 0;
  }
  const std::span<uint8_t> bytes(arena_.get() + std::size_t{*slot} * config_.slot_bytes, config_.slot_bytes);
  const std::size_t size = encode(bytes);
  if (size > bytes.size()) {
    rejected_size_.fetch_add(1, std::memory_order_relaxed);
    return 0;  // the slot stays free
  }
  const Pending p{*slot, static_cast<uint32_t>(size), type, next_ticket_++, rt::now_ns()};
  free_.pop();
  // As many queue places as slots, and this slot was free: cannot be full.
  const bool ok = queue_.try_push(p);
  assert(ok);
  (void)ok;
  queued_.store(p.ticket, std::memory_order_relaxed);
  return p.ticket;
}

uint64_t MapJournal::key_scene(const mapstore::KeyScene& k, bool append_it,
                               std::span<const mapstore::OdometrySample> trail) noexcept {
  return push(RecordType::KeyScene,
              [&](std::span<uint8_t> out) { return mapstore::encode_key_scene(out, k, append_it, trail); });
}

uint64_t MapJournal::append(uint32_t sequence, uint32_t key, std::span<const mapstore::OdometrySample> trail) noexcept {
  return push(RecordType::Append,
              [&](std::span<uint8_t> out) { return mapstore::encode_append(out, sequence, key, trail); });
}

uint64_t MapJournal::split(uint32_t sequence, uint32_t index, uint32_t new_sequence) noexcept {
  return push(RecordType::Split,
              [&](std::span<uint8_t> out) { return mapstore::encode_split(out, sequence, index, new_sequence); });
}

uint64_t MapJournal::location(const mapstore::Location& l) noexcept {
  return push(RecordType::Location, [&](std::span<uint8_t> out) { return mapstore::encode_location(out, l); });
}

uint64_t MapJournal::place(const mapstore::Place& p) noexcept {
  return push(RecordType::Place, [&](std::span<uint8_t> out) { return mapstore::encode_place(out, p); });
}

rt::Status MapJournal::prepare() {
  const std::lock_guard<std::mutex> lock(file_mutex_);
  const mapstore::Status s = file_.upgrade();
  if (const std::string note = file_.take_note(); !note.empty()) {
    if (config_.log) config_.log(note);
    else std::fprintf(stderr, "%s\n", note.c_str());
  }
  if (!s.ok()) {
    if (config_.log) config_.log(s.message);
    else std::fprintf(stderr, "%s\n", s.message.c_str());
    return rt::make_error(s.message, s.code);
  }
  return rt::Ok{};
}

uint32_t MapJournal::version() {
  const std::lock_guard<std::mutex> lock(file_mutex_);
  return file_.version();
}

std::string MapJournal::error() const { return failed() ? error_ : std::string(); }

MapJournalStats MapJournal::stats() const noexcept {
  MapJournalStats s;
  s.queued = queued_.load(std::memory_order_relaxed);
  s.durable = durable();
  s.batches = batches_.load(std::memory_order_relaxed);
  s.rejected_full = rejected_full_.load(std::memory_order_relaxed);
  s.rejected_size = rejected_size_.load(std::memory_order_relaxed);
  s.max_latency_ns = max_latency_ns_.load(std::memory_order_relaxed);
  return s;
}

void MapJournal::run() {
  std::vector<Pending> batch;
  batch.reserve(config_.slots);
  int64_t last_write_ns = 0;
  bool sealed = true;
  for (;;) {
    // Read before draining: a stop seen here comes after every push that
    // close()'s caller made, so the drain below still finds them.
    const bool stopping = stop_.load(std::memory_order_acquire);
    while (Pending* p = queue_.front()) {
      batch.push_back(*p);
      queue_.pop();
    }
    if (batch.empty()) {
      if (stopping) return;
      if (!sealed && rt::now_ns() - last_write_ns >= config_.seal_after_ns) {
        const std::lock_guard<std::mutex> lock(file_mutex_);
        if (mapstore::Status s = file_.seal(); !s.ok()) fail(s.message);
        sealed = true;
      }
      rt::sleep_until(rt::now_ns() + config_.poll_ns);
      continue;
    }
    std::unique_lock<std::mutex> lock(file_mutex_);
    mapstore::Status s;
    for (const Pending& p : batch) {
      const std::span<const uint8_t> bytes(arena_.get() + std::size_t{p.slot} * config_.slot_bytes, p.size);
      if (s.ok()) s = file_.append(p.type, bytes);
      // append() copied the bytes: the slot can go back to the loop now.
      const bool ok = free_.try_push(p.slot);
      assert(ok);
      (void)ok;
    }
    // A failed sync keeps the records queued in the file, so a later one
    // that succeeds makes them durable too; durable() waits for that.
    if (s.ok()) s = file_.sync();
    lock.unlock();
    if (s.ok()) {
      durable_.store(batch.back().ticket, std::memory_order_release);
      batches_.fetch_add(1, std::memory_order_relaxed);
      const int64_t now = rt::now_ns();
      int64_t worst = max_latency_ns_.load(std::memory_order_relaxed);
      for (const Pending& p : batch) worst = std::max(worst, now - p.pushed_ns);
      max_latency_ns_.store(worst, std::memory_order_relaxed);
    } else {
      fail(s.message);
    }
    last_write_ns = rt::now_ns();
    sealed = false;
    batch.clear();
  }
}

void MapJournal::fail(const std::string& message) {
  if (failed()) return;
  error_ = message;
  failed_.store(true, std::memory_order_release);
}

rt::Status MapJournal::close() {
  if (writer_.joinable()) {
    stop_.store(true, std::memory_order_release);
    writer_.join();
    if (mapstore::Status s = file_.seal(); !s.ok()) fail(s.message);
    file_ = mapstore::MapFile{};
  }
  if (failed()) return rt::make_error(error_);
  return rt::Ok{};
}

}  // namespace pipeline
