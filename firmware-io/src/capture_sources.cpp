// The V4L2 and recorded-sequence camera sources, and store_frame: see
// fio/camera_source.hpp.
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include <algorithm>
#include <cctype>
#include <cstring>
#include <filesystem>
#include <vector>

#include "fio/camera_source.hpp"
#include "rt/clock.hpp"

namespace fio {

GrabStatus store_frame(const cv::Mat& image, rt::PixelFormat format, rt::FrameSlot& slot, uint64_t seq,
                       std::string& error) {
  const int channels = rt::bytes_per_pixel(format);
  const std::size_t bytes = image.total() * static_cast<std::size_t>(channels);
  if (image.empty() || bytes > slot.capacity_bytes) {
    error = "frame " + std::to_string(image.cols) + "x" + std::to_string(image.rows) +
            " does not fit a frame-pool slot of " + std::to_string(slot.capacity_bytes) + " bytes";
    return GrabStatus::Failed;
  }
  cv::Mat dst(image.rows, image.cols, channels == 3 ? CV_8UC3 : CV_8UC1, slot.data);
  if (image.channels() == channels) image.copyTo(dst);
  else if (channels == 1) cv::cvtColor(image, dst, image.channels() == 4 ? cv::COLOR_BGRA2GRAY : cv::COLOR_BGR2GRAY);
  else cv::cvtColor(image, dst, cv::COLOR_GRAY2BGR);
  slot.meta.seq = seq;
  slot.meta.stamp_ns = rt::now_ns();
  slot.meta.width = image.cols;
  slot.meta.height = image.rows;
  slot.meta.format = format;
  return GrabStatus::Frame;
}

namespace {

class V4l2Source final : public CameraSource {
 public:
  V4l2Source(std::string device, CameraSpec spec, std::string fourcc)
      : device_(std::move(device)), spec_(spec), fourcc_(std::move(fourcc)) {}

  rt::Status open() override {
    const bool index = !device_.empty() && std::all_of(device_.begin(), device_.end(), ::isdigit);
    const bool ok = index ? cap_.open(std::stoi(device_), cv::CAP_V4L2) : cap_.open(device_, cv::CAP_V4L2);
    if (!ok || !cap_.isOpened()) return rt::make_error(device_ + ": cannot open as a V4L2 camera");
    if (fourcc_.size() == 4)
      cap_.set(cv::CAP_PROP_FOURCC, cv::VideoWriter::fourcc(fourcc_[0], fourcc_[1], fourcc_[2], fourcc_[3]));
    cap_.set(cv::CAP_PROP_FRAME_WIDTH, spec_.width);
    cap_.set(cv::CAP_PROP_FRAME_HEIGHT, spec_.height);
    cap_.set(cv::CAP_PROP_FPS, spec_.fps);
    return rt::Ok{};
  }

  GrabStatus grab(rt::FrameSlot& slot, int timeout_ms) override {
    std::vector<int> ready;
    try {
      std::vector<cv::VideoCapture> caps{cap_};
      if (!cv::VideoCapture::waitAny(caps, ready, static_cast<int64_t>(timeout_ms) * rt::kNsPerMs)) return GrabStatus::Timeout;
      if (ready.empty()) return GrabStatus::Timeout;
      if (!cap_.retrieve(image_)) {
        error_ = device_ + ": retrieve failed";
        return GrabStatus::Failed;
      }
    } catch (const cv::Exception& e) {
      error_ = device_ + ": " + e.msg;
      return GrabStatus::Failed;
    }
    const GrabStatus st = store_frame(image_, spec_.format, slot, ++seq_, error_);
    if (st == GrabStatus::Failed) error_ = device_ + ": " + error_;
    return st;
  }

  std::string describe() const override { return "V4L2 " + device_; }
  const std::string& last_error() const override { return error_; }

 private:
  std::string device_;
  CameraSpec spec_;
  std::string fourcc_;
  cv::VideoCapture cap_;
  cv::Mat image_;
  uint64_t seq_ = 0;
  std::string error_;
};

bool is_image_file(const std::filesystem::path& p) {
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), ::tolower);
  return ext == ".pgm" || ext == ".png" || ext == ".jpg" || ext == ".jpeg";
}

class SequenceSource final : public CameraSource {
 public:
  SequenceSource(std::string path, CameraSpec spec) : path_(std::move(path)), spec_(spec) {}

  rt::Status open() override {
    std::error_code ec;
    if (std::filesystem::is_directory(path_, ec)) {
      for (const auto& e : std::filesystem::directory_iterator(path_, ec))
        if (e.is_regular_file() && is_image_file(e.path())) files_.push_back(e.path().string());
      std::sort(files_.begin(), files_.end());
      if (files_.empty()) return rt::make_error(path_ + ": no PGM, PNG or JPEG images in this directory");
    } else if (std::filesystem::is_regular_file(path_, ec)) {
      if (!video_.open(path_)) return rt::make_error(path_ + ": cannot be opened as a video");
    } else {
      return rt::make_error(path_ + ": no such directory or video file", ENOENT);
    }
    next_ns_ = rt::now_ns();
    return rt::Ok{};
  }

  GrabStatus grab(rt::FrameSlot& slot, int timeout_ms) override {
    if (spec_.fps > 0) {
      const int64_t now = rt::now_ns();
      if (next_ns_ - now > static_cast<int64_t>(timeout_ms) * rt::kNsPerMs) {
        rt::sleep_until(now + static_cast<int64_t>(timeout_ms) * rt::kNsPerMs);
        return GrabStatus::Timeout;
      }
      rt::sleep_until(next_ns_);
      next_ns_ += static_cast<int64_t>(rt::kNsPerSec / spec_.fps);
    }
    std::string where = path_;
    if (!files_.empty()) {
      if (index_ >= files_.size()) return GrabStatus::End;
      where = files_[index_++];
      image_ = cv::imread(where, spec_.format == rt::PixelFormat::Gray8 ? cv::IMREAD_GRAYSCALE : cv::IMREAD_COLOR);
      if (image_.empty()) {
        error_ = where + ": not a readable image";
        return GrabStatus::Failed;
      }
    } else if (!video_.read(image_) || image_.empty()) {
      return GrabStatus::End;
    }
    const GrabStatus st = store_frame(image_, spec_.format, slot, ++seq_, error_);
    if (st == GrabStatus::Failed) error_ = where + ": " + error_;
    return st;
  }

  std::string describe() const override {
    return "sequence " + path_ + (files_.empty() ? " (video)" : " (" + std::to_string(files_.size()) + " images)");
  }
  const std::string& last_error() const override { return error_; }

 private:
  std::string path_;
  CameraSpec spec_;
  std::vector<std::string> files_;
  std::size_t index_ = 0;
  cv::VideoCapture video_;
  cv::Mat image_;
  int64_t next_ns_ = 0;
  uint64_t seq_ = 0;
  std::string error_;
};

}  // namespace

std::unique_ptr<CameraSource> make_v4l2_source(const std::string& device, const CameraSpec& spec,
                                               const std::string& fourcc) {
  return std::make_unique<V4l2Source>(device, spec, fourcc);
}

std::unique_ptr<CameraSource> make_sequence_source(const std::string& path, const CameraSpec& spec) {
  return std::make_unique<SequenceSource>(path, spec);
}

}  // namespace fio
