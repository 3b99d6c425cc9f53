// An adaptive binary range coder (LZMA's: 11-bit probabilities, carry kept in
// a cache byte) for the map's format-4 codings of thumbnails and SSD
// templates: each bit is coded at the cost its context has learnt, so a
// coefficient or a prediction residual that is nearly always zero costs a
// fraction of a bit instead of exp-Golomb's one. The encoder writes through
// a sink's put(uint8_t) and never allocates (the journal encodes in the
// tracking loop); the decoder is bounds-checked and reports a stream that
// runs short or has bytes left over.
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <span>

namespace mapstore::detail {

// A bit's probability of being 0, in 1/2048, adapting by 1/32 of the error.
struct BitModel {
  uint16_t p = 1024;
};

inline constexpr int kMaxExpGolombBits = 20;  // no value these codings write needs more

template <typename Sink>
class RangeEncoder {
 public:
  explicit RangeEncoder(Sink& sink) : sink_(sink) {}
  void bit(BitModel& m, unsigned b) {
    const uint32_t bound = (range_ >> 11) * m.p;
    if (b == 0) {
      range_ = bound;
      m.p = static_cast<uint16_t>(m.p + ((2048 - m.p) >> 5));
    } else {
      low_ += bound;
      range_ -= bound;
      m.p = static_cast<uint16_t>(m.p - (m.p >> 5));
    }
    normalise();
  }
  void bypass(unsigned b) {  // an even bit (signs, exp-Golomb's low bits)
    range_ >>= 1;
    if (b) low_ += range_;
    normalise();
  }
  // Exp-Golomb of v >= 0 with its exponent's unary bits modelled, one
  // context per position (`ctx` holds kMaxExpGolombBits + 1).
  void exp_golomb(BitModel* ctx, uint32_t v) {
    const uint32_t x = v + 1;
    const int n = 31 - __builtin_clz(x);
    for (int i = 0; i < n; ++i) bit(ctx[std::min(i, kMaxExpGolombBits)], 1);
    bit(ctx[std::min(n, kMaxExpGolombBits)], 0);
    for (int i = n - 1; i >= 0; --i) bypass((x >> i) & 1u);
  }
  void finish() {
    for (int i = 0; i < 5; ++i) shift_low();
  }

 private:
  void normalise() {
    while (range_ < (1u << 24)) {
      range_ <<= 8;
      shift_low();
    }
  }
  void shift_low() {
    if (static_cast<uint32_t>(low_) < 0xFF000000u || (low_ >> 32) != 0) {
      const auto carry = static_cast<uint8_t>(low_ >> 32);
      uint8_t c = cache_;
      do {
        sink_.put(static_cast<uint8_t>(c + carry));
        c = 0xFF;
      } while (--cache_size_ != 0);
      cache_ = static_cast<uint8_t>(low_ >> 24);
    }
    ++cache_size_;
    low_ = (low_ & 0x00FFFFFFu) << 8;
  }
  Sink& sink_;
  uint64_t low_ = 0;
  uint32_t range_ = 0xFFFFFFFFu;
  uint8_t cache_ = 0;
  uint64_t cache_size_ = 1;
};

class RangeDecoder {
 public:
  // The first byte of every stream is 0 (the encoder's empty cache).
  explicit RangeDecoder(std::span<const uint8_t> in) : in_(in) {
    if (in_.size() < 5 || in_[0] != 0) ok_ = false;
    pos_ = 1;
    for (int i = 0; i < 4; ++i) code_ = (code_ << 8) | next();
  }
  unsigned bit(BitModel& m) {
    const uint32_t bound = (range_ >> 11) * m.p;
    unsigned b;
    if (code_ < bound) {
      range_ = bound;
      m.p = static_cast<uint16_t>(m.p + ((2048 - m.p) >> 5));
      b = 0;
    } else {
      code_ -= bound;
      range_ -= bound;
      m.p = static_cast<uint16_t>(m.p - (m.p >> 5));
      b = 1;
    }
    normalise();
    return b;
  }
  unsigned bypass() {
    range_ >>= 1;
    unsigned b = 0;
    if (code_ >= range_) {
      code_ -= range_;
      b = 1;
    }
    normalise();
    return b;
  }
  bool exp_golomb(BitModel* ctx, uint32_t& v) {
    int n = 0;
    while (bit(ctx[n]) == 1)
      if (++n > kMaxExpGolombBits || !ok_) return false;
    uint32_t x = 1;
    for (int i = 0; i < n; ++i) x = (x << 1) | bypass();
    v = x - 1;
    return ok_;
  }
  bool ok() const { return ok_; }
  // Every byte read, none past the end (the encoder's flush is exactly what
  // the decoder reads).
  bool done() const { return ok_ && pos_ == in_.size(); }

 private:
  uint32_t next() {
    if (pos_ >= in_.size()) {
      ok_ = false;
      return 0;
    }
    return in_[pos_++];
  }
  void normalise() {
    while (range_ < (1u << 24)) {
      range_ <<= 8;
      code_ = (code_ << 8) | next();
    }
  }
  std::span<const uint8_t> in_;
  std::size_t pos_ = 0;
  uint32_t code_ = 0;
  uint32_t range_ = 0xFFFFFFFFu;
  bool ok_ = true;
};

}  // namespace mapstore::detail
