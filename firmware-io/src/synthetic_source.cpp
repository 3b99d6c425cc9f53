// Synthetic camera: a bright disc drifting over a gradient, paced at the
// configured frame rate, so a dry run exercises capture, the frame pool and
// the tracking loop with real pixel work. Rendered straight into the slot in
// the configured format (a grey pattern, replicated to three channels for
// BGR), allocation-free.
#include <cmath>

#include "fio/camera_source.hpp"
#include "rt/clock.hpp"
#include "source_support.hpp"

namespace fio {
namespace {

class SyntheticSource final : public CameraSource {
 public:
  explicit SyntheticSource(const CameraSpec& spec) : spec_(spec), pacer_(spec.fps) {}

  rt::Status open() override {
    pacer_.restart();
    return rt::Ok{};
  }

  GrabStatus grab(rt::FrameSlot& slot, int timeout_ms) override {
    if (!detail::slot_fits(spec_, slot, "synthetic camera", error_)) return GrabStatus::Failed;
    if (!pacer_.wait(timeout_ms)) return GrabStatus::Timeout;
    ++seq_;
    const double t = static_cast<double>(seq_) / (spec_.fps > 0 ? spec_.fps : 30.0);  // unpaced: move as if at 30 fps
    const int cx = static_cast<int>(spec_.width * (0.5 + 0.3 * std::sin(t)));
    const int cy = static_cast<int>(spec_.height * (0.5 + 0.2 * std::cos(0.7 * t)));
    const int r2 = (spec_.height / 10) * (spec_.height / 10);
    const int bpp = rt::bytes_per_pixel(spec_.format);
    for (int y = 0; y < spec_.height; ++y) {
      uint8_t* out = slot.data + static_cast<std::size_t>(y) * spec_.width * bpp;
      const int dy2 = (y - cy) * (y - cy);
      for (int x = 0; x < spec_.width; ++x) {
        const int dx = x - cx;
        const uint8_t v = dx * dx + dy2 < r2 ? 230 : static_cast<uint8_t>((x + y) * 60 / (spec_.width + spec_.height));
        for (int c = 0; c < bpp; ++c) *out++ = v;
      }
    }
    slot.meta.seq = seq_;
    slot.meta.stamp_ns = rt::now_ns();
    slot.meta.width = spec_.width;
    slot.meta.height = spec_.height;
    slot.meta.format = spec_.format;
    return GrabStatus::Frame;
  }

  std::string describe() const override {
    return "synthetic " + detail::describe_frame(spec_.width, spec_.height, spec_.format) + " @ " +
           std::to_string(spec_.fps) + " fps";
  }
  const std::string& last_error() const override { return error_.text(); }

 private:
  CameraSpec spec_;
  detail::FramePacer pacer_;
  uint64_t seq_ = 0;
  detail::ErrorText error_;
};

}  // namespace

std::unique_ptr<CameraSource> make_synthetic_source(const CameraSpec& spec) {
  return std::make_unique<SyntheticSource>(spec);
}

}  // namespace fio
