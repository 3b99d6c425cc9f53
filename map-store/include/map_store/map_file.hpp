// One map, one file: a 64-byte header, then length-prefixed records, each
// with masked CRC32Cs and a sequence number. A snapshot is the file written
// whole (to a temporary, fsync'ed, renamed over the map, directory fsync'ed);
// the journal is what teaching appends to it afterwards; opening replays
// both. Damage inside what was already durable is refused by file and byte
// offset; a torn tail (records that were never fdatasync'ed) is cut off with
// a message saying what was dropped and where. README.md has the layout.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "map_store/model.hpp"
#include "map_store/records.hpp"

namespace mapstore {

// 4: format 3's records plus range-coded thumbnails (codec 2) and SSD
// templates (marker flag 0x08), both lossless over what format 3 stored
// (the same thumbnail pixels, the same template pixels) and a format-3
// reader refuses mid-file. 3: format 2's records with the marker flags 0x02 (a rectangle found on
// colour edges) and 0x04 (a point marker's corners as a 16-byte box), which
// a format-2 reader refuses as malformed mid-file; its version tells it at
// byte 8 instead. 2: key scenes as RecordType::KeyScene (shared descriptors,
// coded thumbnails). Versions 1 to 3 are read with their meaning unchanged;
// MapFile::upgrade (teach start, before anything is appended) rewrites them
// as a version-4 snapshot (the old file kept beside it), and a MapFile
// refuses to append to them, so no file ever mixes versions.
inline constexpr uint32_t kFormatVersion = 4;
inline constexpr uint32_t kOldestFormatVersion = 1;
// Header flags: an unknown compat bit may be ignored, an unknown incompat bit
// means this build cannot read the file. None are defined yet.
inline constexpr uint32_t kKnownCompatFlags = 0;
inline constexpr uint32_t kKnownIncompatFlags = 0;
inline constexpr std::size_t kFileHeaderBytes = 64;
inline constexpr std::size_t kRecordHeaderBytes = 36;
inline constexpr uint32_t kMaxRecordPayload = 16u << 20;
// Record flag: a reader that does not know the record's type may skip it.
inline constexpr uint8_t kRecordSkippable = 0x01;

struct Status {
  std::string message;  // empty when it succeeded; else names the file and, where one exists, the byte offset
  int code = 0;         // errno when the OS refused
  bool ok() const { return message.empty(); }
};

struct FileHeader {
  uint32_t version = kFormatVersion;
  uint32_t compat_flags = 0;
  uint32_t incompat_flags = 0;
  uint64_t epoch = 0;             // random per file write: ties records to their snapshot
  uint64_t created_unix_ns = 0;
  uint64_t snapshot_records = 0;  // records 1..N were fsync'ed before the file existed
};

// What reading a file found.
struct ReadReport {
  FileHeader header;
  uint64_t records = 0;     // records that verified and were applied
  uint64_t valid_bytes = 0; // header + those records
  uint64_t file_bytes = 0;
  uint64_t vouched_seq = 0; // records 1..vouched_seq are in the snapshot, vouched for by a later record, or commits
  bool torn_tail = false;   // bytes after valid_bytes were never durable and are dropped
  std::string note;         // the one log line about a torn tail or a removed temp file
};

// Whether opening decodes the map's range-coded SSD templates and coded
// thumbnails (Now), or keeps them coded for decode_deferred (records.hpp)
// on another thread (Deferred): most of a big map's open. The CRCs, the
// framing and every edit are checked either way.
enum class Decode { Now, Deferred };

// Reads a map without changing anything on disk (navmap, tests): `map` is
// replaced by the file's on success. A torn tail is reported in `report`
// and left in the file.
Status read_map(const std::string& path, Map& map, ReadReport& report);
// The same over bytes already in memory; `name` stands for the file in messages.
Status parse_map(const std::string& name, std::span<const uint8_t> bytes, Map& map, ReadReport& report,
                 Decode decode = Decode::Now);

// Verifies every byte: a torn tail is also a failure here. On failure
// `bad_offset` is the offset of the first bad record (or 0 for the header).
struct CheckResult {
  Status status;
  ReadReport report;
  uint64_t bad_offset = 0;
};
CheckResult check_map(const std::string& path);

// Writes `map` as a new snapshot: temp file, fsync, rename over `path`,
// fsync of the directory. A crash at any point leaves either the old file or
// the new one. Any journal appended to the old file is superseded. Refused
// while a MapFile holds the map open for appending.
Status write_snapshot(const std::string& path, const Map& map);

// The temporary a snapshot is written to before its rename.
std::string snapshot_temp_path(const std::string& path);

// A map file open for appending (one writer per file).
class MapFile {
 public:
  MapFile() = default;
  ~MapFile();
  MapFile(MapFile&& o) noexcept;
  MapFile& operator=(MapFile&& o) noexcept;
  MapFile(const MapFile&) = delete;
  MapFile& operator=(const MapFile&) = delete;

  // A new, empty map (a snapshot of no records); refuses an existing file.
  static Status create(const std::string& path, MapFile& out);
  // Recovery: removes a stale snapshot temp file, replays the snapshot and
  // journal into `map`, truncates a torn tail (report.note says what was
  // dropped and where), and leaves the file open for appending. A file of
  // an older format version is not written at all (not even its torn tail
  // cut), so a session that never appends leaves it byte for byte as it
  // was; upgrade() must come before anything is appended to it.
  static Status open(const std::string& path, Map& map, ReadReport& report, MapFile& out,
                     Decode decode = Decode::Now);

  // On a file of an older format version: rewrites it as a version-4
  // snapshot (verified in memory, then temp file, fsync, the old file kept
  // as MAP.v<old> (a hard link, or a copy fsync'ed under a temporary name
  // and renamed where the filesystem has no hard links) and the directory
  // fsync'ed, rename, directory fsync; take_note() then says so and names the
  // kept file). A crash at any step leaves the old file or the new one, each
  // the whole map, and the old one under its kept name once the rename may
  // have happened. On failure the map file is as it was (a kept name may
  // exist, the old file's own bytes) and is still of the old version; the
  // caller may try again. Nothing on a current file. Seconds of work on a
  // kilometre's map: navd runs it at teach start, before the robot moves.
  Status upgrade();
  // Queues one record (no I/O yet); flags: kRecordSkippable or 0. Refused on
  // a file of an older format version (upgrade() first).
  Status append(RecordType type, std::span<const uint8_t> payload, uint8_t flags = 0);
  // Writes what append() queued and fdatasyncs it: on success every record
  // appended so far is durable.
  Status sync();
  // When records were synced that no later record vouches for yet, appends
  // a Commit record that does and syncs it: afterwards damage anywhere in
  // the file is refused instead of being cut off as a torn tail. For clean
  // closes and idle moments; costs one more fdatasync.
  Status seal();

  bool is_open() const { return fd_ >= 0; }
  const std::string& path() const { return path_; }
  uint64_t last_seq() const { return next_seq_ - 1; }
  uint64_t durable_seq() const { return durable_seq_; }
  uint64_t size() const { return durable_size_ + pending_.size(); }
  uint64_t epoch() const { return epoch_; }
  // The file's format version: older than kFormatVersion until upgrade().
  uint32_t version() const { return version_; }
  // The upgrade's one log line (empty before one), taken once.
  std::string take_note() { return std::exchange(note_, {}); }

 private:
  void close();
  void frame(RecordType type, std::span<const uint8_t> payload, uint8_t flags);
  int fd_ = -1;
  std::string path_;
  uint64_t epoch_ = 0;
  uint64_t next_seq_ = 1;
  uint64_t durable_seq_ = 0;
  uint64_t durable_size_ = 0;
  uint64_t vouched_seq_ = 0;  // as ReadReport::vouched_seq, for what this writer wrote too
  uint32_t version_ = kFormatVersion;
  std::string note_;
  std::vector<uint8_t> pending_;
};

// Test seam: the link(2) by which an upgrade keeps the old file. A test
// points it at one that fails as vfat's does (EPERM) to take the copy path.
extern int (*upgrade_link)(const char* from, const char* to);
// Test seam: the rename(2) without replacing by which the copy made where
// there are no hard links takes its name (renameat2, RENAME_NOREPLACE). A
// test points it at one that refuses the flag (EINVAL), as some FUSE and
// network filesystems do, to take the plain rename after a look.
extern int (*upgrade_rename_noreplace)(const char* from, const char* to);

}  // namespace mapstore
