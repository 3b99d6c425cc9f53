// The thumbnail codecs (see map_store/thumbnail.hpp). Codec 1's stream: u8
// quality, then per 8 x 8 block in raster order: se(DC - previous DC),
// ue(number of non-zero AC coefficients), and for each ue(zeros before it
// in zig-zag order), se(level); zero bits pad the last byte. Codec 2 codes
// the same levels with the adaptive range coder (u8 quality | 0x80, then
// the coder's bytes), so both decode to the same pixels. The image is
// padded to whole blocks by repeating its last row and column.
#include "map_store/thumbnail.hpp"

#include <algorithm>
#include <array>
#include <cmath>

#include "range_coder.hpp"

namespace mapstore {

namespace {

constexpr int kZigZag[64] = {0,  1,  8,  16, 9,  2,  3,  10, 17, 24, 32, 25, 18, 11, 4,  5,  12, 19, 26, 33, 40, 48,
                             41, 34, 27, 20, 13, 6,  7,  14, 21, 28, 35, 42, 49, 56, 57, 50, 43, 36, 29, 22, 15, 23,
                             30, 37, 44, 51, 58, 59, 52, 45, 38, 31, 39, 46, 53, 60, 61, 54, 47, 55, 62, 63};

// JPEG's luminance table (ITU-T T.81, K.1), row-major.
constexpr int kLuminance[64] = {16, 11, 10, 16, 24,  40,  51,  61,  12, 12, 14, 19, 26,  58,  60,  55,
                                14, 13, 16, 24, 40,  57,  69,  56,  14, 17, 22, 29, 51,  87,  80,  62,
                                18, 22, 37, 56, 68,  109, 103, 77,  24, 35, 55, 64, 81,  104, 113, 92,
                                49, 64, 78, 87, 103, 121, 120, 101, 72, 92, 95, 98, 112, 100, 103, 99};

constexpr int kMaxLevel = 4096;  // far beyond any 8-bit block's coefficient
constexpr int kMaxRangeCodedSide = 1024;

std::array<int, 64> quant_table(int quality) {
  quality = std::clamp(quality, 1, 100);
  const int scale = quality < 50 ? 5000 / quality : 200 - 2 * quality;
  std::array<int, 64> q{};
  for (int i = 0; i < 64; ++i) q[i] = std::clamp((kLuminance[i] * scale + 50) / 100, 1, 255);
  return q;
}

// c[u][x] = C(u)/2 cos((2x + 1) u pi / 16): F = c f c^T, f = c^T F c.
const std::array<std::array<double, 8>, 8>& basis() {
  static const auto c = [] {
    std::array<std::array<double, 8>, 8> b{};
    for (int u = 0; u < 8; ++u)
      for (int x = 0; x < 8; ++x)
        b[u][x] = (u == 0 ? std::sqrt(0.125) : 0.5) * std::cos((2 * x + 1) * u * 3.14159265358979323846 / 16);
    return b;
  }();
  return c;
}

class BitWriter {
 public:
  explicit BitWriter(std::vector<uint8_t>& out) : out_(out) {}
  void bit(unsigned b) {
    if (used_ == 0) out_.push_back(0);
    if (b) out_.back() |= static_cast<uint8_t>(0x80u >> used_);
    used_ = (used_ + 1) % 8;
  }
  void ue(uint32_t v) {  // exponential-Golomb, order 0
    const uint32_t x = v + 1;
    const int n = 31 - __builtin_clz(x);
    for (int i = 0; i < n; ++i) bit(0);
    for (int i = n; i >= 0; --i) bit((x >> i) & 1u);
  }
  void se(int v) { ue(v > 0 ? 2 * static_cast<uint32_t>(v) - 1 : 2 * static_cast<uint32_t>(-v)); }

 private:
  std::vector<uint8_t>& out_;
  int used_ = 0;
};

class BitReader {
 public:
  explicit BitReader(std::span<const uint8_t> in) : in_(in) {}
  bool bit(unsigned& b) {
    if (pos_ >= in_.size() * 8) return false;
    b = (in_[pos_ / 8] >> (7 - pos_ % 8)) & 1u;
    ++pos_;
    return true;
  }
  bool ue(uint32_t& v) {
    int n = 0;
    unsigned b = 0;
    for (;;) {
      if (!bit(b)) return false;
      if (b) break;
      if (++n > 20) return false;  // no value of this codec needs more
    }
    uint32_t x = 1;
    for (int i = 0; i < n; ++i) {
      if (!bit(b)) return false;
      x = (x << 1) | b;
    }
    v = x - 1;
    return true;
  }
  bool se(int& v) {
    uint32_t u = 0;
    if (!ue(u)) return false;
    v = u % 2 ? static_cast<int>((u + 1) / 2) : -static_cast<int>(u / 2);
    return true;
  }
  // Only the zero bits padding the last byte remain.
  bool done() const { return (in_.size() * 8 - pos_) < 8; }

 private:
  std::span<const uint8_t> in_;
  std::size_t pos_ = 0;
};

// Codec 2's models, fresh per thumbnail (each decodes on its own).
struct LevelModels {
  detail::BitModel dc_zero, dc_magnitude[detail::kMaxExpGolombBits + 1];
  detail::BitModel has_ac[2];  // by whether the block before had any
  // Per zig-zag position, by the coefficient before it: 0, +-1, larger.
  detail::BitModel significant[64][3], last[64][3];
  detail::BitModel above_one[64], magnitude[8][detail::kMaxExpGolombBits + 1];
};

// The sink codec 2's range coder writes through: the coded vector.
struct VectorSink {
  std::vector<uint8_t>& out;
  void put(uint8_t b) { out.push_back(b); }
};

// A block's quantised levels (row-major) from its 8 x 8 pixels.
void block_levels(std::span<const uint8_t> pixels, int width, int height, int bx, int by, const std::array<int, 64>& q,
                  int level[64]) {
  const auto& c = basis();
  double f[8][8], t[8][8];
  for (int y = 0; y < 8; ++y)
    for (int x = 0; x < 8; ++x) {
      const int sy = std::min(by + y, height - 1), sx = std::min(bx + x, width - 1);
      f[y][x] = pixels[static_cast<std::size_t>(sy) * width + sx] - 128.0;
    }
  for (int u = 0; u < 8; ++u)  // rows: t = c f^T per column, then F = c t^T
    for (int y = 0; y < 8; ++y) {
      double s = 0;
      for (int x = 0; x < 8; ++x) s += c[u][x] * f[y][x];
      t[u][y] = s;
    }
  for (int v = 0; v < 8; ++v)
    for (int u = 0; u < 8; ++u) {
      double s = 0;
      for (int y = 0; y < 8; ++y) s += c[v][y] * t[u][y];
      const int i = v * 8 + u;
      level[i] = static_cast<int>(std::lround(s / q[i]));
    }
}

// The block's pixels (those inside the image) from its levels.
void block_pixels(const int level[64], const std::array<int, 64>& q, int width, int height, int bx, int by,
                  std::vector<uint8_t>& pixels) {
  const auto& c = basis();
  double F[8][8], t[8][8];
  for (int i = 0; i < 64; ++i) F[i / 8][i % 8] = static_cast<double>(level[i]) * q[i];
  for (int v = 0; v < 8; ++v)  // f = c^T F c
    for (int x = 0; x < 8; ++x) {
      double s = 0;
      for (int u = 0; u < 8; ++u) s += F[v][u] * c[u][x];
      t[v][x] = s;
    }
  for (int y = 0; y < 8 && by + y < height; ++y)
    for (int x = 0; x < 8 && bx + x < width; ++x) {
      double s = 0;
      for (int v = 0; v < 8; ++v) s += c[v][y] * t[v][x];
      pixels[static_cast<std::size_t>(by + y) * width + bx + x] =
          static_cast<uint8_t>(std::clamp(std::lround(s + 128.0), 0L, 255L));
    }
}

// Codec 1: se(DC step), ue(non-zero AC count), then ue(run), se(level) each.
void put_block_golomb(BitWriter& w, const int level[64], int dc_step) {
  w.se(dc_step);
  uint32_t nonzero = 0;
  for (int k = 1; k < 64; ++k) nonzero += level[kZigZag[k]] != 0;
  w.ue(nonzero);
  uint32_t run = 0;
  for (int k = 1; k < 64; ++k) {
    const int l = level[kZigZag[k]];
    if (l == 0) {
      ++run;
      continue;
    }
    w.ue(run);
    w.se(l);
    run = 0;
  }
}

bool get_block_golomb(BitReader& r, int level[64], int& dc_step) {
  if (!r.se(dc_step)) return false;
  uint32_t nonzero = 0;
  if (!r.ue(nonzero) || nonzero > 63) return false;
  int k = 0;
  for (uint32_t n = 0; n < nonzero; ++n) {
    uint32_t run = 0;
    int l = 0;
    if (!r.ue(run) || !r.se(l)) return false;
    k += static_cast<int>(run) + 1;
    if (k > 63 || l == 0 || std::abs(l) > kMaxLevel) return false;
    level[kZigZag[k]] = l;
  }
  return true;
}

// Codec 2: the DC step (zero?, sign, magnitude), whether any AC follows,
// then per zig-zag position up to the last non-zero one: significant?,
// and if so sign, above one?, the magnitude, and whether it was the last.
template <typename Sink>
void put_block_range(detail::RangeEncoder<Sink>& e, LevelModels& m, const int level[64], int dc_step, bool& had_ac) {
  e.bit(m.dc_zero, dc_step != 0);
  if (dc_step != 0) {
    e.bypass(dc_step < 0);
    e.exp_golomb(m.dc_magnitude, static_cast<uint32_t>(std::abs(dc_step) - 1));
  }
  int last = 0;
  for (int k = 1; k < 64; ++k)
    if (level[kZigZag[k]] != 0) last = k;
  e.bit(m.has_ac[had_ac], last > 0);
  had_ac = last > 0;
  int before = 0;
  for (int k = 1; k <= last; ++k) {
    const int l = level[kZigZag[k]];
    e.bit(m.significant[k][before], l != 0);
    if (l == 0) {
      before = 0;
      continue;
    }
    const int a = std::abs(l);
    e.bypass(l < 0);
    e.bit(m.above_one[k], a > 1);
    if (a > 1) e.exp_golomb(m.magnitude[std::min(k / 8, 7)], static_cast<uint32_t>(a - 2));
    if (k < 63) e.bit(m.last[k][before], k == last);
    before = a > 1 ? 2 : 1;
  }
}

bool get_block_range(detail::RangeDecoder& d, LevelModels& m, int level[64], int& dc_step, bool& had_ac) {
  dc_step = 0;
  if (d.bit(m.dc_zero) != 0) {
    const bool negative = d.bypass() != 0;
    uint32_t v = 0;
    if (!d.exp_golomb(m.dc_magnitude, v) || v >= 2 * kMaxLevel) return false;
    dc_step = negative ? -static_cast<int>(v + 1) : static_cast<int>(v + 1);
  }
  const bool any = d.bit(m.has_ac[had_ac]) != 0;
  had_ac = any;
  int before = 0;
  for (int k = 1; any; ++k) {
    if (k > 63) return false;
    if (d.bit(m.significant[k][before]) == 0) {
      if (k == 63) return false;  // the last position must be the last non-zero one
      before = 0;
      continue;
    }
    const bool negative = d.bypass() != 0;
    int a = 1;
    if (d.bit(m.above_one[k]) != 0) {
      uint32_t v = 0;
      if (!d.exp_golomb(m.magnitude[std::min(k / 8, 7)], v) || v > kMaxLevel) return false;
      a = static_cast<int>(v) + 2;
    }
    level[kZigZag[k]] = negative ? -a : a;
    if (k == 63 || d.bit(m.last[k][before]) != 0) break;
    before = a > 1 ? 2 : 1;
  }
  return d.ok();
}

}  // namespace

void encode_thumbnail(std::span<const uint8_t> pixels, int width, int height, int quality,
                      std::vector<uint8_t>& coded, ThumbnailCodec codec) {
  coded.clear();
  // Room for the raw size at once: the codes are a fraction of it, so the
  // coders' push_backs never reallocate (they did ~8 times per view).
  coded.reserve(pixels.size() + 1);
  quality = std::clamp(quality, 1, 100);
  const bool range = codec != ThumbnailCodec::Dct;
  coded.push_back(static_cast<uint8_t>(quality | (range ? kRangeCodedQuality : 0)));
  if (width <= 0 || height <= 0 || pixels.size() != static_cast<std::size_t>(width) * height) return;
  const auto q = quant_table(quality);
  BitWriter w(coded);
  VectorSink sink{coded};
  detail::RangeEncoder<VectorSink> e(sink);
  LevelModels models;
  bool had_ac = false;
  int previous_dc = 0;
  for (int by = 0; by < height; by += 8)
    for (int bx = 0; bx < width; bx += 8) {
      int level[64];
      block_levels(pixels, width, height, bx, by, q, level);
      if (range)
        put_block_range(e, models, level, level[0] - previous_dc, had_ac);
      else
        put_block_golomb(w, level, level[0] - previous_dc);
      previous_dc = level[0];
    }
  if (range) e.finish();
}

ThumbnailCodec thumbnail_codec(std::span<const uint8_t> coded) {
  return !coded.empty() && (coded[0] & kRangeCodedQuality) != 0 ? ThumbnailCodec::DctRange : ThumbnailCodec::Dct;
}

bool decode_thumbnail(std::span<const uint8_t> coded, int width, int height, std::vector<uint8_t>& pixels) {
  if (coded.empty() || width <= 0 || height <= 0) return false;
  const bool range = thumbnail_codec(coded) == ThumbnailCodec::DctRange;
  const int quality = coded[0] & ~kRangeCodedQuality;
  if (quality < 1 || quality > 100) return false;
  // Every 8x8 block costs at least two bits in codec 1 (its DC step and its
  // count); in codec 2 two modelled bits, each at least 0.02 bit (a model's
  // probability stops short of 2017/2048), and codec 2 is for thumbnails of
  // at most 1024 x 1024: a size the bytes cannot hold is refused before the
  // pixels are sized, or a 77-byte record claiming 65535 x 65535 would ask
  // for 4 GB.
  const std::size_t blocks = static_cast<std::size_t>((width + 7) / 8) * static_cast<std::size_t>((height + 7) / 8);
  const std::size_t bits = (coded.size() - 1) * 8;
  if (range ? width > kMaxRangeCodedSide || height > kMaxRangeCodedSide || blocks > bits * 25 + 64
            : blocks * 2 > bits)
    return false;
  const auto q = quant_table(quality);
  pixels.assign(static_cast<std::size_t>(width) * height, 0);
  BitReader r(coded.subspan(1));
  detail::RangeDecoder d(range ? coded.subspan(1) : std::span<const uint8_t>{});
  LevelModels models;
  bool had_ac = false;
  int dc = 0;
  for (int by = 0; by < height; by += 8)
    for (int bx = 0; bx < width; bx += 8) {
      int level[64] = {};
      int step = 0;
      if (!(range ? get_block_range(d, models, level, step, had_ac) : get_block_golomb(r, level, step))) return false;
      dc += step;
      if (std::abs(dc) > kMaxLevel) return false;
      level[0] = dc;
      block_pixels(level, q, width, height, bx, by, pixels);
    }
  return range ? d.done() : r.done();
}

void compress_thumbnail(Thumbnail& t, int quality) {
  if (t.width == 0 || t.height == 0 || t.pixels.size() != std::size_t{t.width} * t.height) return;
  // Coded and decoded in scratch buffers of the thread, then copied: t.coded
  // takes only the code's size (not encode's room for the raw size), and
  // neither allocates once the scratch has grown and t's buffers have room.
  thread_local std::vector<uint8_t> coded, decoded;
  encode_thumbnail(t.pixels, t.width, t.height, quality, coded);
  t.coded.assign(coded.begin(), coded.end());
  if (decode_thumbnail(t.coded, t.width, t.height, decoded))
    std::copy(decoded.begin(), decoded.end(), t.pixels.begin());
  else
    t.coded.clear();  // cannot happen for what encode wrote; the raw pixels stay
}

}  // namespace mapstore
