// Synthetic camera: a bright disc drifting over a gradient, paced at the
// configured frame rate on absolute deadlines, so a dry run exercises capture,
// the frame pool and the tracking loop with real pixel work.
#include <cmath>
#include <cstring>

#include "fio/camera_source.hpp"
#include "rt/clock.hpp"

namespace fio {
namespace {

class SyntheticSource final : public CameraSource {
 public:
  explicit SyntheticSource(const CameraSpec& spec) : spec_(spec) {}

  rt::Status open() override {
    period_ns_ = static_cast<int64_t>(rt::kNsPerSec / spec_.fps);
    next_ns_ = rt::now_ns();
    return rt::Ok{};
  }

  GrabStatus grab(rt::FrameSlot& slot, int timeout_ms) override {
    const std::size_t bytes = static_cast<std::size_t>(spec_.width) * spec_.height;
    if (slot.capacity_bytes < bytes) {
      error_ = "frame slot too small for " + std::to_string(spec_.width) + "x" + std::to_string(spec_.height);
      return GrabStatus::Failed;
    }
    const int64_t now = rt::now_ns();
    if (next_ns_ - now > static_cast<int64_t>(timeout_ms) * rt::kNsPerMs) {
      rt::sleep_until(now + static_cast<int64_t>(timeout_ms) * rt::kNsPerMs);
      return GrabStatus::Timeout;
    }
    rt::sleep_until(next_ns_);
    next_ns_ += period_ns_;
    ++seq_;
    const double t = static_cast<double>(seq_) / spec_.fps;
    const int cx = static_cast<int>(spec_.width * (0.5 + 0.3 * std::sin(t)));
    const int cy = static_cast<int>(spec_.height * (0.5 + 0.2 * std::cos(0.7 * t)));
    const int r2 = (spec_.height / 10) * (spec_.height / 10);
    for (int y = 0; y < spec_.height; ++y) {
      uint8_t* row = slot.data + static_cast<std::size_t>(y) * spec_.width;
      const int dy2 = (y - cy) * (y - cy);
      for (int x = 0; x < spec_.width; ++x) {
        const int dx = x - cx;
        row[x] = dx * dx + dy2 < r2 ? 230 : static_cast<uint8_t>((x + y) * 60 / (spec_.width + spec_.height));
      }
    }
    slot.meta.seq = seq_;
    slot.meta.stamp_ns = rt::now_ns();
    slot.meta.width = spec_.width;
    slot.meta.height = spec_.height;
    slot.meta.format = rt::PixelFormat::Gray8;
    return GrabStatus::Frame;
  }

  std::string describe() const override {
    return "synthetic " + std::to_string(spec_.width) + "x" + std::to_string(spec_.height) + " @ " +
           std::to_string(spec_.fps) + " fps";
  }
  const std::string& last_error() const override { return error_; }

 private:
  CameraSpec spec_;
  int64_t period_ns_ = 0;
  int64_t next_ns_ = 0;
  uint64_t seq_ = 0;
  std::string error_;
};

}  // namespace

std::unique_ptr<CameraSource> make_synthetic_source(const CameraSpec& spec) {
  return std::make_unique<SyntheticSource>(spec);
}

}  // namespace fio
