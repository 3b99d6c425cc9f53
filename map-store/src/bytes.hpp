// Little-endian field encoding for the map's records. The writer never
// allocates: it fills a caller's buffer and keeps counting past its end, so
// one pass tells a caller the size a record needs (the journal's ring slots
// are fixed) and whether it fitted. The reader is bounds-checked: a short or
// malformed payload is reported, never read past.
#pragma once

#include <bit>
#include <cstdint>
#include <cstring>
#include <span>
#include <string>
#include <type_traits>

namespace mapstore::detail {

static_assert(std::endian::native == std::endian::little, "the map format is little-endian; add byte swaps here");

class ByteWriter {
 public:
  explicit ByteWriter(std::span<uint8_t> out) : out_(out) {}
  template <typename T>
  void put(T v) {
    static_assert(std::is_arithmetic_v<T> || std::is_enum_v<T>);
    bytes(&v, sizeof v);
  }
  void bytes(const void* p, std::size_t n) {
    if (pos_ + n <= out_.size() && n > 0) std::memcpy(out_.data() + pos_, p, n);
    pos_ += n;
  }
  std::size_t size() const { return pos_; }
  bool fits() const { return pos_ <= out_.size(); }
  // Overwrites what was written at `at` (a count or flag known only later).
  void patch(std::size_t at, const void* p, std::size_t n) {
    if (at + n <= out_.size() && n > 0) std::memcpy(out_.data() + at, p, n);
  }
  // Takes back everything written from `at` on.
  void rewind(std::size_t at) { pos_ = at; }

 private:
  std::span<uint8_t> out_;
  std::size_t pos_ = 0;
};

class ByteReader {
 public:
  explicit ByteReader(std::span<const uint8_t> in) : in_(in) {}
  template <typename T>
  T get() {
    T v{};
    bytes(&v, sizeof v);
    return v;
  }
  void bytes(void* p, std::size_t n) {
    if (!ok_ || n > in_.size() - pos_) {
      ok_ = false;
      return;
    }
    if (n > 0) std::memcpy(p, in_.data() + pos_, n);
    pos_ += n;
  }
  // A count that must leave at least `min_each` bytes per element, so a
  // damaged count cannot ask for a giant allocation.
  uint32_t count(std::size_t min_each) {
    const auto n = get<uint32_t>();
    if (ok_ && min_each > 0 && n > (in_.size() - pos_) / min_each) ok_ = false;
    return ok_ ? n : 0;
  }
  bool ok() const { return ok_; }
  bool done() const { return ok_ && pos_ == in_.size(); }
  std::size_t pos() const { return pos_; }
  void fail() { ok_ = false; }

 private:
  std::span<const uint8_t> in_;
  std::size_t pos_ = 0;
  bool ok_ = true;
};

}  // namespace mapstore::detail
