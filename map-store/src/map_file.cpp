// The map file: header, record framing, the read/recovery scan, snapshots
// and the appending writer. The rule that separates a torn tail from
// corruption: every record carries `durable_seq`, the last sequence number
// that had been fdatasync'ed when it was written. Damage at record N is
// corruption when N belongs to the snapshot or any later valid record says N
// was already durable; otherwise N was never promised to anyone and the tail
// from N on is cut off.
#include "map_store/map_file.hpp"

#include <dirent.h>
#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <random>
#include <string_view>
#include <utility>

#include "bytes.hpp"
#include "map_store/crc32c.hpp"

namespace mapstore {

using detail::ByteReader;
using detail::ByteWriter;

namespace {

constexpr uint8_t kMagic[8] = {'N', 'A', 'V', 'D', 'M', 'A', 'P', 0x1a};
constexpr std::size_t kHeaderCrcAt = kFileHeaderBytes - 4;

std::string at(const std::string& path, uint64_t offset) { return path + ": byte " + std::to_string(offset) + ": "; }

Status os_error(const std::string& what, const std::string& path) {
  const int e = errno;
  return Status{what + " " + path + ": " + std::strerror(e), e};
}

Status write_all(int fd, const uint8_t* p, std::size_t n, const std::string& path) {
  while (n > 0) {
    const ssize_t w = ::write(fd, p, n);
    if (w < 0) {
      if (errno == EINTR) continue;
      return os_error("cannot write", path);
    }
    p += w;
    n -= static_cast<std::size_t>(w);
  }
  return {};
}

Status read_all(const std::string& path, std::vector<uint8_t>& out) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return os_error("cannot open map", path);
  struct stat st {};
  if (::fstat(fd, &st) != 0) {
    Status s = os_error("cannot stat map", path);
    ::close(fd);
    return s;
  }
  out.resize(static_cast<std::size_t>(st.st_size));
  std::size_t got = 0;
  while (got < out.size()) {
    const ssize_t r = ::read(fd, out.data() + got, out.size() - got);
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) {
      Status s = r < 0 ? os_error("cannot read map", path) : Status{path + ": file shrank while being read"};
      ::close(fd);
      return s;
    }
    got += static_cast<std::size_t>(r);
  }
  ::close(fd);
  return {};
}

std::string directory_of(const std::string& path) {
  const auto slash = path.find_last_of('/');
  if (slash == std::string::npos) return ".";
  return slash == 0 ? "/" : path.substr(0, slash);
}

Status fsync_directory(const std::string& path) {
  const std::string dir = directory_of(path);
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return os_error("cannot open directory", dir);
  Status s;
  if (::fsync(fd) != 0) s = os_error("cannot fsync directory", dir);
  ::close(fd);
  return s;
}

uint64_t random_epoch() {
  std::random_device rd;
  uint64_t e = 0;
  while (e == 0) e = (uint64_t{rd()} << 32) ^ rd();
  return e;
}

uint64_t now_unix_ns() {
  return static_cast<uint64_t>(
      std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch()).count());
}

std::array<uint8_t, kFileHeaderBytes> encode_header(const FileHeader& h) {
  std::array<uint8_t, kFileHeaderBytes> b{};
  ByteWriter w(b);
  w.bytes(kMagic, sizeof kMagic);
  w.put(h.version);
  w.put(h.compat_flags);
  w.put(h.incompat_flags);
  w.put(static_cast<uint32_t>(kFileHeaderBytes));
  w.put(h.epoch);
  w.put(h.created_unix_ns);
  w.put(h.snapshot_records);
  const uint32_t crc = mask_crc(crc32c(std::span<const uint8_t>(b.data(), kHeaderCrcAt)));
  std::memcpy(b.data() + kHeaderCrcAt, &crc, 4);
  return b;
}

Status decode_header(const std::string& path, std::span<const uint8_t> file, FileHeader& h) {
  if (file.size() < kFileHeaderBytes)
    return {at(path, 0) + "too short for a map header (" + std::to_string(file.size()) + " of " +
            std::to_string(kFileHeaderBytes) + " bytes)"};
  if (std::memcmp(file.data(), kMagic, sizeof kMagic) != 0) return {at(path, 0) + "not a navd map (wrong magic)"};
  ByteReader r(file.subspan(sizeof kMagic, kFileHeaderBytes - sizeof kMagic));
  h.version = r.get<uint32_t>();
  h.compat_flags = r.get<uint32_t>();
  h.incompat_flags = r.get<uint32_t>();
  const auto header_bytes = r.get<uint32_t>();
  h.epoch = r.get<uint64_t>();
  h.created_unix_ns = r.get<uint64_t>();
  h.snapshot_records = r.get<uint64_t>();
  // Version before CRC: a newer format may checksum its header differently.
  if (h.version > kFormatVersion || h.version < kOldestFormatVersion)
    return {at(path, 8) + "map format version " + std::to_string(h.version) + "; this build of navd reads versions " +
            std::to_string(kOldestFormatVersion) + " to " + std::to_string(kFormatVersion) +
            (h.version > kFormatVersion ? " (a map written by a newer navd?)" : "")};
  uint32_t stored = 0;
  std::memcpy(&stored, file.data() + kHeaderCrcAt, 4);
  if (unmask_crc(stored) != crc32c(file.first(kHeaderCrcAt)))
    return {at(path, kHeaderCrcAt) + "map header checksum mismatch (the header is damaged)"};
  if (header_bytes != kFileHeaderBytes)
    return {at(path, 20) + "header size " + std::to_string(header_bytes) + ", expected " + std::to_string(kFileHeaderBytes)};
  if (const uint32_t unknown = h.incompat_flags & ~kKnownIncompatFlags; unknown != 0) {
    char hex[16];
    std::snprintf(hex, sizeof hex, "0x%x", unknown);
    return {at(path, 16) + "map needs features this build of navd lacks (incompat flags " + hex + ")"};
  }
  return {};
}

struct RecordView {
  uint64_t seq = 0, durable_seq = 0;
  uint8_t type = 0, flags = 0;
  std::span<const uint8_t> payload;
  std::size_t total = 0;
};

uint32_t epoch_tag(uint64_t epoch) { return static_cast<uint32_t>(epoch); }

// Framing only: both checksums, the epoch and the bounds. Empty when the
// record at `off` verifies.
std::string parse_record(std::span<const uint8_t> file, std::size_t off, uint32_t tag, RecordView& v) {
  if (file.size() - off < kRecordHeaderBytes)
    return "incomplete record header (" + std::to_string(file.size() - off) + " bytes before the end of the file)";
  const uint8_t* h = file.data() + off;
  uint32_t header_crc = 0;
  std::memcpy(&header_crc, h, 4);
  if (unmask_crc(header_crc) != crc32c(std::span<const uint8_t>(h + 4, kRecordHeaderBytes - 4)))
    return "record header checksum mismatch";
  ByteReader r(std::span<const uint8_t>(h + 4, kRecordHeaderBytes - 4));
  const auto length = r.get<uint32_t>();
  v.seq = r.get<uint64_t>();
  v.durable_seq = r.get<uint64_t>();
  const auto rec_tag = r.get<uint32_t>();
  v.type = r.get<uint8_t>();
  v.flags = r.get<uint8_t>();
  r.get<uint16_t>();
  const auto payload_crc = r.get<uint32_t>();
  if (rec_tag != tag) return "record from another epoch (a journal that does not belong to this snapshot)";
  if (length > kMaxRecordPayload) return "record length " + std::to_string(length) + " over the limit";
  if (length > file.size() - off - kRecordHeaderBytes)
    return "record of " + std::to_string(length) + " payload bytes runs past the end of the file";
  v.payload = file.subspan(off + kRecordHeaderBytes, length);
  if (unmask_crc(payload_crc) != crc32c(v.payload)) return "record payload checksum mismatch";
  v.total = kRecordHeaderBytes + length;
  return {};
}

void encode_record(std::vector<uint8_t>& out, uint64_t seq, uint64_t durable_seq, uint32_t tag, RecordType type,
                   uint8_t flags, std::span<const uint8_t> payload) {
  const std::size_t start = out.size();
  out.resize(start + kRecordHeaderBytes + payload.size());
  uint8_t* h = out.data() + start;
  ByteWriter w(std::span<uint8_t>(h + 4, kRecordHeaderBytes - 4));
  w.put(static_cast<uint32_t>(payload.size()));
  w.put(seq);
  w.put(durable_seq);
  w.put(tag);
  w.put(type);
  w.put(flags);
  w.put(uint16_t{0});
  w.put(mask_crc(crc32c(payload)));
  const uint32_t header_crc = mask_crc(crc32c(std::span<const uint8_t>(h + 4, kRecordHeaderBytes - 4)));
  std::memcpy(h, &header_crc, 4);
  if (!payload.empty()) std::memcpy(h + kRecordHeaderBytes, payload.data(), payload.size());
}

// Was record `seq` promised durable by any verifying record after `from`?
bool confirmed_later(std::span<const uint8_t> file, std::size_t from, uint32_t tag, uint64_t seq) {
  for (std::size_t p = from; p + kRecordHeaderBytes <= file.size(); ++p) {
    uint32_t t = 0;
    std::memcpy(&t, file.data() + p + 24, 4);
    if (t != tag) continue;  // cheap filter before the checksums
    RecordView v;
    if (parse_record(file, p, tag, v).empty() && v.durable_seq >= seq) return true;
  }
  return false;
}

// Replays `file` into `map`. A torn tail is a failure only when `strict`.
Status scan(const std::string& path, std::span<const uint8_t> file, Map& map, ReadReport& rep, bool strict,
            uint64_t& bad_offset, bool defer = false) {
  rep = ReadReport{};
  rep.file_bytes = file.size();
  bad_offset = 0;
  if (Status s = decode_header(path, file, rep.header); !s.ok()) return s;
  const uint32_t tag = epoch_tag(rep.header.epoch);
  std::size_t off = kFileHeaderBytes;
  while (off < file.size()) {
    const uint64_t expected = rep.records + 1;
    RecordView v;
    std::string why = parse_record(file, off, tag, v);
    if (why.empty() && v.seq != expected)
      why = "sequence number " + std::to_string(v.seq) + " where " + std::to_string(expected) + " was expected";
    if (!why.empty()) {
      bad_offset = off;
      const bool durable = expected <= rep.header.snapshot_records || confirmed_later(file, off + 1, tag, expected);
      if (durable || strict) {
        const char* kind = durable ? " (it was durable: this is damage, not a torn write)"
                                   : " (a torn tail: never fdatasync'ed; opening for teaching drops it)";
        return {at(path, off) + "record " + std::to_string(expected) + ": " + why + kind};
      }
      rep.torn_tail = true;
      rep.note = path + ": torn tail at byte " + std::to_string(off) + " (" + why + "): dropping " +
                 std::to_string(file.size() - off) + " bytes; " + std::to_string(rep.records) +
                 " records survive, up to sequence number " + std::to_string(rep.records);
      break;
    }
    if (!known_record_type(v.type)) {
      if ((v.flags & kRecordSkippable) == 0) {
        bad_offset = off;
        return {at(path, off) + "record " + std::to_string(v.seq) + " has type " + std::to_string(v.type) +
                " that this build of navd does not know (a map written by a newer navd?)"};
      }
    } else if (std::string e = apply_record(map, static_cast<RecordType>(v.type), v.payload, defer); !e.empty()) {
      bad_offset = off;
      return {at(path, off) + "record " + std::to_string(v.seq) + " (" + name(static_cast<RecordType>(v.type)) +
              "): " + e};
    }
    ++rep.records;
    const bool commit = v.type == static_cast<uint8_t>(RecordType::Commit);
    rep.vouched_seq = std::max({rep.vouched_seq, v.durable_seq, commit ? v.seq : 0,
                                std::min(rep.records, rep.header.snapshot_records)});
    off += v.total;
  }
  rep.valid_bytes = off;
  return {};
}

Status write_new_file(const std::string& tmp, const std::vector<uint8_t>& bytes) {
  const int fd = ::open(tmp.c_str(), O_CREAT | O_TRUNC | O_WRONLY | O_CLOEXEC, 0644);
  if (fd < 0) return os_error("cannot create", tmp);
  Status s = write_all(fd, bytes.data(), bytes.size(), tmp);
  if (s.ok() && ::fsync(fd) != 0) s = os_error("cannot fsync", tmp);
  ::close(fd);
  if (!s.ok()) ::unlink(tmp.c_str());
  return s;
}

std::vector<uint8_t> snapshot_bytes(const Map& map, uint64_t epoch) {
  std::vector<uint8_t> file(kFileHeaderBytes);  // the header goes in once the records are counted
  uint64_t seq = 0;
  const uint32_t tag = epoch_tag(epoch);
  auto add = [&](RecordType type, const std::vector<uint8_t>& payload) {
    ++seq;
    encode_record(file, seq, seq - 1, tag, type, 0, payload);
  };
  for (const auto& k : map.key_scenes)
    add(RecordType::KeyScene, encoded([&](std::span<uint8_t> o) { return encode_key_scene(o, k, false, {}); }));
  for (const auto& s : map.sequences)
    add(RecordType::Sequence, encoded([&](std::span<uint8_t> o) { return encode_sequence(o, s); }));
  for (const auto& l : map.locations)
    add(RecordType::Location, encoded([&](std::span<uint8_t> o) { return encode_location(o, l); }));
  for (const auto& p : map.places)
    add(RecordType::Place, encoded([&](std::span<uint8_t> o) { return encode_place(o, p); }));
  FileHeader h;
  h.epoch = epoch;
  h.created_unix_ns = now_unix_ns();
  h.snapshot_records = seq;
  const auto head = encode_header(h);
  std::copy(head.begin(), head.end(), file.begin());
  return file;
}

// Reads the map file `path` names, refusing unless it is the one held open
// as `held` (a writer's file, locked): the bytes an upgrade rewrites must be
// the locked file's own.
Status read_held(const std::string& path, int held, std::vector<uint8_t>& out) {
  struct stat h {}, named {};
  if (::fstat(held, &h) != 0) return os_error("cannot stat map", path);
  if (Status s = read_all(path, out); !s.ok()) return s;
  if (::stat(path.c_str(), &named) != 0 || named.st_dev != h.st_dev || named.st_ino != h.st_ino)
    return {path + ": the map was replaced by another process while this one held it open for writing; nothing was "
                   "written"};
  return {};
}

// Filesystems without hard links (vfat, exfat, some FUSE mounts) refuse
// link(2) with one of these; the old file is copied there instead.
bool link_unsupported(int e) { return e == EPERM || e == EOPNOTSUPP || e == EXDEV || e == EMLINK || e == ENOSYS; }

// Whether the file `name` (stat'ed as `st`) holds exactly `bytes`: a copy an
// upgrade made before it crashed.
bool holds(const std::string& name, const struct stat& st, std::span<const uint8_t> bytes) {
  if (static_cast<uint64_t>(st.st_size) != bytes.size()) return false;
  std::vector<uint8_t> there;
  return read_all(name, there).ok() && std::equal(there.begin(), there.end(), bytes.begin(), bytes.end());
}

// The old file's bytes as `kept`, crash-ordered as a snapshot: written to
// `kept`.tmp, fsync'ed, renamed (never over an existing file). The caller
// fsyncs the directory before the map's own name moves.
Status copy_old_file(std::span<const uint8_t> old, mode_t mode, const std::string& kept) {
  const std::string tmp = kept + ".tmp";
  const int fd = ::open(tmp.c_str(), O_CREAT | O_TRUNC | O_WRONLY | O_CLOEXEC, mode);
  if (fd < 0) return os_error("cannot create", tmp);
  Status s = write_all(fd, old.data(), old.size(), tmp);
  if (s.ok() && ::fsync(fd) != 0) s = os_error("cannot fsync", tmp);
  ::close(fd);
  if (s.ok() && upgrade_rename_noreplace(tmp.c_str(), kept.c_str()) != 0) {
    // Some FUSE and network filesystems refuse rename's flags (EINVAL). The
    // map's lock keeps other upgraders out, so a look for the name and then
    // a plain rename is as safe there; a name taken is EEXIST as before.
    struct stat k {};
    if (errno != EINVAL) {
      s = os_error("cannot keep the old map as", kept);
    } else if (::lstat(kept.c_str(), &k) == 0) {
      errno = EEXIST;
      s = os_error("cannot keep the old map as", kept);
    } else if (errno != ENOENT || ::rename(tmp.c_str(), kept.c_str()) != 0) {
      s = os_error("cannot keep the old map as", kept);
    }
  }
  if (!s.ok()) ::unlink(tmp.c_str());
  return s;
}

// A name beside `path` for the file of format `from` an upgrade keeps:
// MAP.v2, or MAP.v2.1, MAP.v2.2, ... when that is taken by another file.
// The name may already hold the old file from an upgrade that crashed
// before its rename: the file itself (`held`, linked) or a copy of its
// bytes (`old`); either is reused. A hard link costs no space; where the
// filesystem has none, `copied` says the bytes were copied.
Status keep_old_file(const std::string& path, int held, uint32_t from, std::span<const uint8_t> old, mode_t mode,
                     std::string& kept, bool& copied) {
  copied = false;
  struct stat h {};
  if (::fstat(held, &h) != 0) return os_error("cannot stat map", path);
  const std::string base = path + ".v" + std::to_string(from);
  // A name that appears between the look and the link is looked at again.
  for (int n = 0, tries = 0; n < 100 && tries < 200; ++tries) {
    kept = n == 0 ? base : base + "." + std::to_string(n);
    struct stat k {};
    if (::stat(kept.c_str(), &k) == 0) {
      if (k.st_dev == h.st_dev && k.st_ino == h.st_ino) return {};
      if (holds(kept, k, old)) {
        copied = true;
        return {};
      }
      ++n;
      continue;
    }
    if (errno != ENOENT) return os_error("cannot stat", kept);
    if (upgrade_link(path.c_str(), kept.c_str()) == 0) return {};
    if (errno == EEXIST) continue;
    if (!link_unsupported(errno)) return os_error("cannot keep the old map as", kept);
    copied = true;
    const Status s = copy_old_file(old, mode, kept);
    if (s.code == EEXIST) continue;
    return s;
  }
  return {path + ": cannot keep the old map: " + base + " and its 99 numbered successors are other files"};
}

// The upgrade of the map file held open and locked as `fd` (format `from`,
// `records` records when it was opened), as a snapshot in the current
// format, before anything is appended: a version-N reader would otherwise
// meet newer records mid-file. The old file stays beside it under another
// name (keep_old_file), for a navd that reads only version `from`.
// Crash-safe at every step: the snapshot is replayed in memory and must give
// the same map; then temp created exclusively and locked (no other writer
// can take the new file between its rename and this writer's use of it),
// written, fsync'ed; the old file kept under its name and the directory
// fsync'ed (so the name survives before the map's own name moves); the temp
// renamed over the map, the directory fsync'ed. `renamed` says whether the
// new file became the map: then `fd` is it and `fresh` describes it, even
// when the directory's last fsync failed.
Status upgrade(const std::string& path, uint32_t from, uint64_t records, int& fd, ReadReport& fresh, std::string& note,
               bool& renamed) {
  renamed = false;
  const std::string failed = path + ": cannot upgrade from map format version " + std::to_string(from) +
                             " (the file is left as it was): ";
  std::vector<uint8_t> old;
  if (Status s = read_held(path, fd, old); !s.ok()) return {failed + s.message, s.code};
  Map map;
  ReadReport was;
  uint64_t bad = 0;
  if (Status s = scan(path, old, map, was, false, bad); !s.ok()) return {failed + s.message};
  if (was.records != records || was.header.version != from)
    return {failed + "it changed since it was opened (" + std::to_string(was.records) + " records, version " +
            std::to_string(was.header.version) + ")"};
  const std::vector<uint8_t> bytes = snapshot_bytes(map, random_epoch());
  // The old file goes only for one that is known to replay to the same map.
  Map check;
  if (Status s = scan(path, bytes, check, fresh, true, bad); !s.ok() || !(check == map))
    return {failed + "its version-" + std::to_string(kFormatVersion) + " snapshot does not replay to the same map (a bug)" +
            (s.ok() ? "" : ": " + s.message)};
  struct stat st {};
  if (::fstat(fd, &st) != 0) {
    const Status e = os_error("cannot stat map", path);
    return {failed + e.message, e.code};
  }
  const mode_t mode = st.st_mode & 07777;
  const std::string tmp = snapshot_temp_path(path);
  const int nfd = ::open(tmp.c_str(), O_CREAT | O_EXCL | O_WRONLY | O_APPEND | O_CLOEXEC, mode);
  if (nfd < 0) {
    const Status e = os_error("cannot create", tmp);
    return {failed + e.message, e.code};
  }
  std::string kept;
  bool copied = false;
  Status s;
  if (::flock(nfd, LOCK_EX | LOCK_NB) != 0) s = os_error("cannot lock", tmp);
  if (s.ok()) s = write_all(nfd, bytes.data(), bytes.size(), tmp);
  if (s.ok() && ::fsync(nfd) != 0) s = os_error("cannot fsync", tmp);
  if (s.ok()) s = keep_old_file(path, fd, from, old, mode, kept, copied);
  if (s.ok()) s = fsync_directory(path);
  if (s.ok() && ::rename(tmp.c_str(), path.c_str()) != 0) s = os_error("cannot rename the upgraded map over", path);
  if (!s.ok()) {
    // A kept name, if made, stays: it holds the map's own bytes, and the
    // next upgrade finds and reuses it.
    ::unlink(tmp.c_str());
    ::close(nfd);
    return {failed + s.message, s.code};
  }
  // Renamed: the new file is the map from here on, even if the directory's
  // fsync fails (then only its name may not yet survive a power cut).
  ::close(fd);
  fd = nfd;
  renamed = true;
  note = path + ": upgraded from map format version " + std::to_string(from) + " to " + std::to_string(kFormatVersion) +
         " before teaching (" + std::to_string(fresh.records) + " records, written as a snapshot); the version-" +
         std::to_string(from) + " file is kept as " + kept + (copied ? " (a copy: no hard links here)" : "") +
         " for an older navd";
  if (!was.note.empty()) note += "; " + was.note;
  return fsync_directory(path);
}

}  // namespace

int (*upgrade_link)(const char* from, const char* to) = ::link;
int (*upgrade_rename_noreplace)(const char* from, const char* to) = [](const char* from, const char* to) {
  return ::renameat2(AT_FDCWD, from, AT_FDCWD, to, RENAME_NOREPLACE);
};

std::string snapshot_temp_path(const std::string& path) { return path + ".tmp"; }

Status parse_map(const std::string& name, std::span<const uint8_t> bytes, Map& map, ReadReport& report,
                 Decode decode) {
  uint64_t bad = 0;
  Map replayed;
  Status s = scan(name, bytes, replayed, report, false, bad, decode == Decode::Deferred);
  if (s.ok()) map = std::move(replayed);
  return s;
}

Status read_map(const std::string& path, Map& map, ReadReport& report) {
  std::vector<uint8_t> bytes;
  if (Status s = read_all(path, bytes); !s.ok()) return s;
  return parse_map(path, bytes, map, report);
}

CheckResult check_map(const std::string& path) {
  CheckResult c;
  std::vector<uint8_t> bytes;
  c.status = read_all(path, bytes);
  if (!c.status.ok()) return c;
  Map map;
  c.status = scan(path, bytes, map, c.report, true, c.bad_offset);
  return c;
}

Status write_snapshot(const std::string& path, const Map& map) {
  // A writer's appends would go on into the replaced file and be lost:
  // refuse while one holds the map (its lock is the MapFile's flock).
  const int held = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (held < 0 && errno != ENOENT) return os_error("cannot open map", path);
  if (held >= 0 && ::flock(held, LOCK_EX | LOCK_NB) != 0) {
    Status s = os_error("cannot snapshot a map open for writing:", path);
    ::close(held);
    return s;
  }
  const std::string tmp = snapshot_temp_path(path);
  Status s = write_new_file(tmp, snapshot_bytes(map, random_epoch()));
  if (s.ok() && ::rename(tmp.c_str(), path.c_str()) != 0) {
    s = os_error("cannot rename snapshot over", path);
    ::unlink(tmp.c_str());
  }
  if (s.ok()) s = fsync_directory(path);
  if (held >= 0) ::close(held);
  return s;
}

MapFile::~MapFile() { close(); }

MapFile::MapFile(MapFile&& o) noexcept { *this = std::move(o); }

MapFile& MapFile::operator=(MapFile&& o) noexcept {
  if (this != &o) {
    close();
    fd_ = std::exchange(o.fd_, -1);
    path_ = std::move(o.path_);
    epoch_ = o.epoch_;
    next_seq_ = o.next_seq_;
    durable_seq_ = o.durable_seq_;
    durable_size_ = o.durable_size_;
    vouched_seq_ = o.vouched_seq_;
    version_ = o.version_;
    note_ = std::move(o.note_);
    pending_ = std::move(o.pending_);
  }
  return *this;
}

void MapFile::close() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

Status MapFile::create(const std::string& path, MapFile& out) {
  const std::string tmp = snapshot_temp_path(path);
  if (Status s = write_new_file(tmp, snapshot_bytes(Map{}, random_epoch())); !s.ok()) return s;
  // No-replace: a new map never silently overwrites an existing one.
  if (::renameat2(AT_FDCWD, tmp.c_str(), AT_FDCWD, path.c_str(), RENAME_NOREPLACE) != 0) {
    Status s = os_error("cannot create map", path);
    ::unlink(tmp.c_str());
    return s;
  }
  if (Status s = fsync_directory(path); !s.ok()) return s;
  Map empty;
  ReadReport report;
  return open(path, empty, report, out);
}

namespace {

// Whether `name` is `base`.vN.tmp or `base`.vN.M.tmp: the copy of an old map
// an upgrade was writing (copy_old_file) when it crashed.
bool is_copy_temp(std::string_view name, std::string_view base) {
  if (!name.starts_with(base) || !name.ends_with(".tmp")) return false;
  name = name.substr(base.size(), name.size() - base.size() - 4);
  if (!name.starts_with(".v")) return false;
  name.remove_prefix(2);
  int numbers = 0;
  while (!name.empty() && numbers < 2) {
    std::size_t digits = 0;
    while (digits < name.size() && name[digits] >= '0' && name[digits] <= '9') ++digits;
    if (digits == 0) return false;
    name.remove_prefix(digits);
    ++numbers;
    if (name.empty()) return true;
    if (name.front() != '.') return false;
    name.remove_prefix(1);
  }
  return false;
}

// Removes those copies beside `path`, naming each in `removed`. The kept
// file they were becoming is only renamed from a whole, fsync'ed copy, so a
// temp is never the only one of anything. Called with the map's lock held:
// no other upgrade is writing one.
Status remove_copy_temps(const std::string& path, std::string& removed) {
  const std::size_t slash = path.rfind('/');
  const std::string dir = slash == std::string::npos ? "." : slash == 0 ? "/" : path.substr(0, slash);
  const std::string base = slash == std::string::npos ? path : path.substr(slash + 1);
  DIR* d = ::opendir(dir.c_str());
  if (d == nullptr) return os_error("cannot list the directory of", path);
  std::vector<std::string> names;
  while (const dirent* e = ::readdir(d))
    if (is_copy_temp(e->d_name, base)) names.emplace_back(e->d_name);
  ::closedir(d);
  for (const std::string& name : names) {
    const std::string file = slash == std::string::npos ? name : dir + "/" + name;
    if (::unlink(file.c_str()) != 0 && errno != ENOENT) return os_error("cannot remove the upgrade's stale copy", file);
    removed += (removed.empty() ? "removed " : "; removed ") + file +
               ", left by an upgrade interrupted while it copied the old map";
  }
  return {};
}

}  // namespace

Status MapFile::open(const std::string& path, Map& map, ReadReport& report, MapFile& out, Decode decode) {
  // A temp file is a snapshot that crashed before its rename: the map file
  // is still the whole truth, so the temp goes.
  std::string removed;
  const std::string tmp = snapshot_temp_path(path);
  if (::unlink(tmp.c_str()) == 0)
    removed = "removed " + tmp + ", left by a snapshot interrupted before its rename";
  else if (errno != ENOENT)
    return os_error("cannot remove stale snapshot temp file", tmp);

  MapFile f;
  // A snapshot or an upgrade renames a new file over the map and then lets
  // go of the old one's lock: a lock taken on the file this open found by
  // name can be on one already replaced, and whatever is appended there is
  // lost. So lock, then check that the name still leads to the locked file.
  for (int attempt = 0;; ++attempt) {
    f.fd_ = ::open(path.c_str(), O_WRONLY | O_APPEND | O_CLOEXEC);
    if (f.fd_ < 0) return os_error("cannot open map for writing", path);
    if (::flock(f.fd_, LOCK_EX | LOCK_NB) != 0)
      return os_error("map is already open for writing by another process:", path);
    struct stat held {}, named {};
    if (::fstat(f.fd_, &held) != 0) return os_error("cannot stat map", path);
    if (::stat(path.c_str(), &named) == 0 && named.st_dev == held.st_dev && named.st_ino == held.st_ino) break;
    f.close();
    if (attempt == 2)
      return {path + ": the map was replaced (or removed) by another process three times while this one opened it for writing "
                     "(a snapshot or an upgrade each time); nothing was written, try again"};
  }
  f.path_ = path;
  if (Status s = remove_copy_temps(path, removed); !s.ok()) return s;

  std::vector<uint8_t> bytes;
  if (Status s = read_all(path, bytes); !s.ok()) return s;
  Map replayed;
  uint64_t bad = 0;
  if (Status s = scan(path, bytes, replayed, report, false, bad, decode == Decode::Deferred); !s.ok()) return s;
  // A file of an older version is not written here at all (a session that
  // only repeats leaves it as it was, for a rollback and on a full disk):
  // its torn tail goes with the upgrade.
  f.version_ = report.header.version;
  if (report.torn_tail && f.version_ == kFormatVersion) {
    if (::ftruncate(f.fd_, static_cast<off_t>(report.valid_bytes)) != 0 || ::fdatasync(f.fd_) != 0)
      return os_error("cannot truncate the torn tail of", path);
  } else if (report.torn_tail) {
    report.note += " (left in this version-" + std::to_string(f.version_) + " file until teaching upgrades it)";
  }
  if (!removed.empty()) report.note = report.note.empty() ? removed : report.note + "; " + removed;
  f.epoch_ = report.header.epoch;
  f.next_seq_ = report.records + 1;
  f.durable_seq_ = report.records;
  f.durable_size_ = report.valid_bytes;
  f.vouched_seq_ = report.vouched_seq;
  map = std::move(replayed);
  out = std::move(f);
  return {};
}

Status MapFile::append(RecordType type, std::span<const uint8_t> payload, uint8_t flags) {
  if (fd_ < 0) return {"map file is not open"};
  if (version_ < kFormatVersion)
    return {path_ + ": a version-" + std::to_string(version_) + " map is not appended to until it is upgraded " +
            "(MapFile::upgrade; navd does it at teach start)"};
  if (payload.size() > kMaxRecordPayload)
    return {path_ + ": a " + name(type) + " record of " + std::to_string(payload.size()) + " bytes is over the limit"};
  frame(type, payload, flags);
  return {};
}

void MapFile::frame(RecordType type, std::span<const uint8_t> payload, uint8_t flags) {
  // A Commit needs no one to vouch for it: losing it loses no edit.
  vouched_seq_ = type == RecordType::Commit ? next_seq_ : durable_seq_;
  encode_record(pending_, next_seq_++, durable_seq_, epoch_tag(epoch_), type, flags, payload);
}

Status MapFile::upgrade() {
  if (fd_ < 0) return {"map file is not open"};
  if (version_ >= kFormatVersion) return {};
  ReadReport fresh;
  bool renamed = false;
  const Status s = mapstore::upgrade(path_, version_, durable_seq_, fd_, fresh, note_, renamed);
  if (!renamed) return s;
  version_ = kFormatVersion;
  epoch_ = fresh.header.epoch;
  next_seq_ = fresh.records + 1;
  durable_seq_ = fresh.records;
  durable_size_ = fresh.valid_bytes;
  vouched_seq_ = fresh.vouched_seq;
  return s;
}

Status MapFile::seal() {
  if (Status s = sync(); !s.ok()) return s;
  // Nothing this writer appended: an old version's file stays as it is.
  if (version_ < kFormatVersion) return {};
  if (vouched_seq_ >= durable_seq_) return {};
  frame(RecordType::Commit, {}, 0);
  return sync();
}

Status MapFile::sync() {
  if (fd_ < 0) return {"map file is not open"};
  if (pending_.empty()) return {};
  if (Status s = write_all(fd_, pending_.data(), pending_.size(), path_); !s.ok()) {
    // Cut a partial write back off, so the next sync appends after the
    // last durable record instead of after garbage.
    if (::ftruncate(fd_, static_cast<off_t>(durable_size_)) != 0) close();
    s.message = at(path_, durable_size_) + s.message;
    return s;
  }
  if (::fdatasync(fd_) != 0) {
    // After a failed fdatasync the page cache may have dropped the data
    // (Linux marks it clean): nothing can be promised any more.
    Status s = os_error("cannot fdatasync", path_);
    close();
    return s;
  }
  durable_size_ += pending_.size();
  durable_seq_ = next_seq_ - 1;
  pending_.clear();
  return {};
}

}  // namespace mapstore
