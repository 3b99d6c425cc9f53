// FramePacer, ErrorText's helpers and store_frame: see source_support.hpp.
#include "source_support.hpp"

#include <opencv2/imgproc.hpp>

#include <cmath>

#include "rt/clock.hpp"

namespace fio::detail {

FramePacer::FramePacer(double fps)
    : period_ns_(std::isfinite(fps) && fps > 0 ? static_cast<int64_t>(rt::kNsPerSec / fps) : 0) {}

void FramePacer::restart() { next_ns_ = rt::now_ns(); }

bool FramePacer::wait(int timeout_ms) {
  if (period_ns_ <= 0) return true;
  const int64_t now = rt::now_ns();
  const int64_t timeout_ns = static_cast<int64_t>(timeout_ms) * rt::kNsPerMs;
  if (next_ns_ - now > timeout_ns) {
    rt::sleep_until(now + timeout_ns);
    return false;
  }
  if (now - next_ns_ >= period_ns_) next_ns_ = now;  // a period or more late: restart, do not burst
  rt::sleep_until(next_ns_);
  next_ns_ += period_ns_;
  return true;
}

std::string describe_frame(int width, int height, rt::PixelFormat format) {
  return std::to_string(width) + "x" + std::to_string(height) + (format == rt::PixelFormat::Bgr8 ? " BGR" : " grey");
}

std::size_t frame_bytes(const CameraSpec& spec) {
  return static_cast<std::size_t>(spec.width) * static_cast<std::size_t>(spec.height) *
         static_cast<std::size_t>(rt::bytes_per_pixel(spec.format));
}

bool slot_fits(const CameraSpec& spec, const rt::FrameSlot& slot, std::string_view where, ErrorText& error) {
  if (frame_bytes(spec) <= slot.capacity_bytes) return true;
  error.set(error_key(1, 0, 0, slot.capacity_bytes), [&] {
    return std::string(where) + ": frame-pool slot of " + std::to_string(slot.capacity_bytes) + " bytes < one " +
           describe_frame(spec.width, spec.height, spec.format) + " frame";
  });
  return false;
}

GrabStatus store_frame(const cv::Mat& image, const CameraSpec& spec, rt::FrameSlot& slot, uint64_t seq,
                       std::string_view where, ErrorText& error) {
  if (!slot_fits(spec, slot, where, error)) return GrabStatus::Failed;
  const int in = image.channels();
  if (image.empty() || image.depth() != CV_8U || (in != 1 && in != 3 && in != 4)) {
    error.set(error_key(2, static_cast<uint64_t>(image.type())), [&] {
      return std::string(where) + ": unsupported image type (OpenCV type " + std::to_string(image.type()) +
             "); expected 8-bit grey, BGR or BGRA";
    });
    return GrabStatus::Failed;
  }
  if (image.cols != spec.width || image.rows != spec.height) {
    error.set(error_key(3, static_cast<uint64_t>(image.cols), static_cast<uint64_t>(image.rows)), [&] {
      return std::string(where) + ": frame is " + std::to_string(image.cols) + "x" + std::to_string(image.rows) +
             ", configured " + std::to_string(spec.width) + "x" + std::to_string(spec.height) +
             " (camera.width/height)";
    });
    return GrabStatus::Failed;
  }
  const bool grey = spec.format == rt::PixelFormat::Gray8;
  cv::Mat dst(spec.height, spec.width, grey ? CV_8UC1 : CV_8UC3, slot.data);
  if (in == dst.channels()) image.copyTo(dst);
  else if (grey) cv::cvtColor(image, dst, in == 4 ? cv::COLOR_BGRA2GRAY : cv::COLOR_BGR2GRAY);
  else cv::cvtColor(image, dst, in == 4 ? cv::COLOR_BGRA2BGR : cv::COLOR_GRAY2BGR);
  slot.meta.seq = seq;
  slot.meta.stamp_ns = rt::now_ns();
  slot.meta.width = spec.width;
  slot.meta.height = spec.height;
  slot.meta.format = spec.format;
  error.forget();
  return GrabStatus::Frame;
}

}  // namespace fio::detail
