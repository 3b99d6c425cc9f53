// The key scenes' grey thumbnails in a few hundred bytes instead of width x
// height: a small baseline-JPEG-like transform codec (8 x 8 DCT, the JPEG
// luminance quantisation table scaled by a quality, zig-zag order,
// exponential-Golomb codes for the DC differences and the (run, level)
// pairs). Lossy: the map keeps the coded bytes and their decoding side by
// side (Thumbnail::coded and ::pixels), so re-encoding a map (snapshots)
// copies the bytes and never loses more. Standard library only.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "map_store/model.hpp"

namespace mapstore {

// Codecs of a key scene record's thumbnail. Dct (formats 2 and 3): the
// levels in exp-Golomb codes. DctRange (format 4): the same levels, so the
// same pixels, range-coded with adaptive models, about a sixth smaller.
enum class ThumbnailCodec : uint8_t { Raw = 0, Dct = 1, DctRange = 2 };
// A coded thumbnail's first byte is its quality, with this bit set for
// DctRange: the bytes say which codec they are.
inline constexpr uint8_t kRangeCodedQuality = 0x80;

// 1..100 as JPEG's; 75 keeps a 64 x 48 view of a corridor readable on the
// contact sheet at about a tenth of its raw size.
inline constexpr int kThumbnailQuality = 75;

// Codes width x height grey pixels (row-major) into `coded` (replaced).
// Dct is what formats 2 and 3 wrote (tests and fixtures).
void encode_thumbnail(std::span<const uint8_t> pixels, int width, int height, int quality,
                      std::vector<uint8_t>& coded, ThumbnailCodec codec = ThumbnailCodec::DctRange);
// Which of Dct and DctRange coded bytes are (their first byte says).
ThumbnailCodec thumbnail_codec(std::span<const uint8_t> coded);
// Decodes either codec into `pixels` (resized to width x height); false
// when `coded` is malformed (short, long, out of range) for that size.
bool decode_thumbnail(std::span<const uint8_t> coded, int width, int height, std::vector<uint8_t>& pixels);

// A thumbnail of raw pixels as the map stores it: coded at `quality` and its
// pixels replaced by their decoding. Empty thumbnails are left alone.
void compress_thumbnail(Thumbnail& t, int quality = kThumbnailQuality);

}  // namespace mapstore
