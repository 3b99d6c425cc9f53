// The V4L2 and recorded-sequence camera sources: see fio/camera_source.hpp.
// Both deliver spec's size and format through detail::store_frame. The
// sequence source reads binary 8-bit PGM itself, straight into a buffer made
// at open(), so replaying what nomad-sim records (and the ViSP sets) does not
// allocate per frame; any other image goes through OpenCV's decoders.
#include <fcntl.h>
#include <unistd.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cerrno>
#include <filesystem>
#include <vector>

#include "fio/camera_source.hpp"
#include "rt/clock.hpp"
#include "source_support.hpp"

namespace fio {
namespace {

std::string size_refusal(const std::string& where, int width, int height, const CameraSpec& spec) {
  return where + ": frames are " + std::to_string(width) + "x" + std::to_string(height) + ", configured " +
         std::to_string(spec.width) + "x" + std::to_string(spec.height) + " (camera.width/height)";
}

class V4l2Source final : public CameraSource {
 public:
  V4l2Source(std::string device, CameraSpec spec, std::string fourcc)
      : device_(std::move(device)), spec_(spec), fourcc_(std::move(fourcc)), caps_(1) {
    ready_.reserve(1);
  }

  rt::Status open() override {
    cv::VideoCapture& cap = caps_.front();
    int index = 0;
    const char* end = device_.data() + device_.size();
    const auto [stop, ec] = std::from_chars(device_.data(), end, index);
    const bool ok = !device_.empty() && ec == std::errc() && stop == end ? cap.open(index, cv::CAP_V4L2)
                                                                        : cap.open(device_, cv::CAP_V4L2);
    if (!ok || !cap.isOpened()) return rt::make_error(device_ + ": cannot open as a V4L2 camera");
    if (fourcc_.size() == 4)
      cap.set(cv::CAP_PROP_FOURCC, cv::VideoWriter::fourcc(fourcc_[0], fourcc_[1], fourcc_[2], fourcc_[3]));
    cap.set(cv::CAP_PROP_FRAME_WIDTH, spec_.width);
    cap.set(cv::CAP_PROP_FRAME_HEIGHT, spec_.height);
    cap.set(cv::CAP_PROP_FPS, spec_.fps);
    const int width = static_cast<int>(cap.get(cv::CAP_PROP_FRAME_WIDTH));
    const int height = static_cast<int>(cap.get(cv::CAP_PROP_FRAME_HEIGHT));
    if (width != spec_.width || height != spec_.height) {
      cap.release();
      return rt::make_error(size_refusal(device_, width, height, spec_) +
                            "; v4l2-ctl --list-formats-ext lists the sizes it offers");
    }
    return rt::Ok{};
  }

  GrabStatus grab(rt::FrameSlot& slot, int timeout_ms) override {
    if (!detail::slot_fits(spec_, slot, device_, error_)) return GrabStatus::Failed;
    try {
      if (!cv::VideoCapture::waitAny(caps_, ready_, static_cast<int64_t>(timeout_ms) * rt::kNsPerMs) || ready_.empty())
        return GrabStatus::Timeout;
      if (!caps_.front().retrieve(image_)) {
        error_.set(detail::error_key(10), [&] { return device_ + ": retrieve failed"; });
        return GrabStatus::Failed;
      }
    } catch (const cv::Exception& e) {
      error_.set(detail::error_key(11), [&] { return device_ + ": " + e.msg; });
      return GrabStatus::Failed;
    }
    const GrabStatus st = detail::store_frame(image_, spec_, slot, seq_ + 1, device_, error_);
    if (st == GrabStatus::Frame) ++seq_;
    return st;
  }

  std::string describe() const override { return "V4L2 " + device_; }
  const std::string& last_error() const override { return error_.text(); }

 private:
  std::string device_;
  CameraSpec spec_;
  std::string fourcc_;
  std::vector<cv::VideoCapture> caps_;  // one: the form waitAny takes, kept so grabs do not build it
  std::vector<int> ready_;
  cv::Mat image_;
  uint64_t seq_ = 0;
  detail::ErrorText error_;
};

bool is_image_file(const std::filesystem::path& p) {
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), ::tolower);
  return ext == ".pgm" || ext == ".png" || ext == ".jpg" || ext == ".jpeg";
}

// Reads a binary 8-bit PGM ("P5", maxval below 256) of out's size into out
// (CV_8UC1). False for anything else (another format or size, a truncated
// or unreadable file): OpenCV then decodes it or says it cannot.
bool read_pgm(const std::string& file, cv::Mat& out) {
  const int fd = ::open(file.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return false;
  char head[512];
  const ssize_t got = ::pread(fd, head, sizeof head, 0);
  std::size_t pos = 2;
  // Header: "P5", then width, height and maxval, each after whitespace and
  // '#' comments, then one whitespace byte and the pixels.
  auto number = [&](long& v) {
    for (;;) {
      while (pos < static_cast<std::size_t>(got) && std::isspace(static_cast<unsigned char>(head[pos]))) ++pos;
      if (pos >= static_cast<std::size_t>(got) || head[pos] != '#') break;
      while (pos < static_cast<std::size_t>(got) && head[pos] != '\n') ++pos;
    }
    const std::size_t start = pos;
    v = 0;
    while (pos < static_cast<std::size_t>(got) && std::isdigit(static_cast<unsigned char>(head[pos])) && v < 1000000)
      v = v * 10 + (head[pos++] - '0');
    return pos > start;
  };
  long width = 0, height = 0, maxval = 0;
  bool ok = got > 2 && head[0] == 'P' && head[1] == '5' && number(width) && number(height) && number(maxval) &&
            pos < static_cast<std::size_t>(got) && std::isspace(static_cast<unsigned char>(head[pos])) &&
            width == out.cols && height == out.rows && maxval > 0 && maxval < 256;
  const std::size_t want = out.total();
  std::size_t done = 0;
  while (ok && done < want) {
    const ssize_t n = ::pread(fd, out.data + done, want - done, static_cast<off_t>(pos + 1 + done));
    if (n < 0 && errno == EINTR) continue;
    ok = n > 0;
    if (ok) done += static_cast<std::size_t>(n);
  }
  ::close(fd);
  return ok;
}

class SequenceSource final : public CameraSource {
 public:
  SequenceSource(std::string path, CameraSpec spec) : path_(std::move(path)), spec_(spec), pacer_(spec.fps) {}

  rt::Status open() override {
    std::error_code ec;
    files_.clear();
    index_ = 0;
    if (std::filesystem::is_directory(path_, ec)) {
      for (const auto& e : std::filesystem::directory_iterator(path_, ec))
        if (e.is_regular_file() && is_image_file(e.path())) files_.push_back(e.path().string());
      std::sort(files_.begin(), files_.end());
      if (files_.empty()) return rt::make_error(path_ + ": no PGM, PNG or JPEG images in this directory");
      pgm_.create(spec_.height, spec_.width, CV_8UC1);
      const cv::Mat* first = decode(files_.front());
      if (!first) return rt::make_error(files_.front() + ": not a readable image (the sequence's first)");
      if (first->cols != spec_.width || first->rows != spec_.height)
        return rt::make_error(size_refusal(files_.front(), first->cols, first->rows, spec_));
    } else if (std::filesystem::is_regular_file(path_, ec)) {
      if (!video_.open(path_)) return rt::make_error(path_ + ": cannot be opened as a video");
      const int width = static_cast<int>(video_.get(cv::CAP_PROP_FRAME_WIDTH));
      const int height = static_cast<int>(video_.get(cv::CAP_PROP_FRAME_HEIGHT));
      if (width != spec_.width || height != spec_.height) {
        video_.release();
        return rt::make_error(size_refusal(path_, width, height, spec_));
      }
    } else {
      return rt::make_error(path_ + ": no such directory or video file", ENOENT);
    }
    pacer_.restart();
    return rt::Ok{};
  }

  GrabStatus grab(rt::FrameSlot& slot, int timeout_ms) override {
    if (!files_.empty() && index_ >= files_.size()) return end();
    if (!detail::slot_fits(spec_, slot, path_, error_)) return GrabStatus::Failed;
    if (!pacer_.wait(timeout_ms)) return GrabStatus::Timeout;
    const std::string* where = &path_;
    const cv::Mat* image = &video_frame_;
    if (!files_.empty()) {
      where = &files_[index_++];
      error_.forget();  // each file's failure names that file
      image = decode(*where);
      if (!image) {
        error_.set(detail::error_key(20), [&] { return *where + ": not a readable image"; });
        return GrabStatus::Failed;
      }
    } else if (!video_.read(video_frame_) || video_frame_.empty()) {
      return end();
    }
    const GrabStatus st = detail::store_frame(*image, spec_, slot, seq_ + 1, *where, error_);
    if (st == GrabStatus::Frame) ++seq_;
    return st;
  }

  std::string describe() const override {
    return "sequence " + path_ + (files_.empty() ? " (video)" : " (" + std::to_string(files_.size()) + " images)");
  }
  const std::string& last_error() const override { return error_.text(); }

 private:
  // The image in file, or null when it cannot be read. PGM of spec's size
  // lands in pgm_ without allocating; anything else is OpenCV's to decode.
  const cv::Mat* decode(const std::string& file) {
    if (read_pgm(file, pgm_)) return &pgm_;
    try {
      // As stored (grey or BGR, 8-bit): store_frame converts, the same way for
      // every source, where decoders' own conversions differ by a grey level.
      decoded_ = cv::imread(file, cv::IMREAD_ANYCOLOR);
    } catch (const cv::Exception&) {
      decoded_.release();
    }
    return decoded_.empty() ? nullptr : &decoded_;
  }

  GrabStatus end() {
    error_.set(detail::error_key(21),
               [&] { return path_ + ": the recording ended after " + std::to_string(seq_) + " frames"; });
    return GrabStatus::End;
  }

  std::string path_;
  CameraSpec spec_;
  detail::FramePacer pacer_;
  std::vector<std::string> files_;
  std::size_t index_ = 0;
  cv::VideoCapture video_;
  cv::Mat video_frame_;
  cv::Mat pgm_;      // spec's size, grey: where PGM files are read
  cv::Mat decoded_;  // what OpenCV decoded
  uint64_t seq_ = 0;
  detail::ErrorText error_;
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
