// What every camera source shares, private to firmware-io: frame pacing on
// absolute deadlines, last_error() text that is rebuilt only when the failure
// changes, and delivering an image into a frame-pool slot in exactly the
// configured size and pixel format. All of it allocation-free once warm, so
// the camera thread does not touch the heap while frames flow or while a
// source keeps failing the same way.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

#include <opencv2/core/mat.hpp>

#include "fio/camera_source.hpp"

namespace fio::detail {

// Paces frames at a fixed rate. A grab that comes late gets its frame at
// once and the schedule restarts from then: a camera does not burst to catch
// up, and neither does a replay.
class FramePacer {
 public:
  explicit FramePacer(double fps);  // fps <= 0 or not finite: unpaced
  void restart();                   // the next frame is due now
  // True when the next frame falls due within timeout_ms: sleeps until then
  // and schedules the one after. False: slept timeout_ms, nothing was due.
  bool wait(int timeout_ms);

 private:
  int64_t period_ns_ = 0;
  int64_t next_ns_ = 0;
};

// last_error() text. set(key, build) calls build() only when key differs
// from the failure held, so a source that fails on every grab (the simulator
// is down, the camera sends the wrong size) formats its message once.
// forget() after a good frame: the next failure is news again.
class ErrorText {
 public:
  template <typename Build>
  void set(uint64_t key, Build&& build) {
    if (held_ && key == key_) return;
    text_ = build();
    key_ = key;
    held_ = true;
  }
  void forget() { held_ = false; }
  const std::string& text() const { return text_; }

 private:
  std::string text_;
  uint64_t key_ = 0;
  bool held_ = false;
};

// Keys for ErrorText: a failure kind and up to three small numbers (errno,
// width, height) that tell two failures of one kind apart.
constexpr uint64_t error_key(uint8_t kind, uint64_t a = 0, uint64_t b = 0, uint64_t c = 0) {
  return static_cast<uint64_t>(kind) | (a & 0xffff) << 8 | (b & 0xffff) << 24 | (c & 0xffffff) << 40;
}

// "640x480 grey", "640x480 BGR": how messages name a frame.
std::string describe_frame(int width, int height, rt::PixelFormat format);

// Bytes of one frame as spec describes it.
std::size_t frame_bytes(const CameraSpec& spec);

// The slot can hold one spec frame; otherwise sets the error (naming where)
// and returns false.
bool slot_fits(const CameraSpec& spec, const rt::FrameSlot& slot, std::string_view where, ErrorText& error);

// Writes an 8-bit grey, BGR or BGRA image into slot as spec.format, converting
// the pixel format as needed, and stamps the slot's metadata (seq, now).
// Refuses (Failed, the error naming where) an image whose size is not spec's:
// the calibration and the taught routes belong to one image size, so
// resizing would hide a misconfigured camera instead of reporting it.
GrabStatus store_frame(const cv::Mat& image, const CameraSpec& spec, rt::FrameSlot& slot, uint64_t seq,
                       std::string_view where, ErrorText& error);

}  // namespace fio::detail
