// The nomad-sim stream camera source: see fio/camera_source.hpp. Reads the
// header, then the pixels: straight into the frame-pool slot when the stream
// carries the configured format, else into a buffer made at construction and
// converted into the slot. A frame that does not arrive whole within the wait
// is a timeout; a closed socket makes the source reconnect on its next grab.
#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <vector>

#include "fio/camera_source.hpp"
#include "fio/frame_stream.hpp"
#include "rt/clock.hpp"
#include "source_support.hpp"

namespace fio {
namespace {

// ErrorText keys for this source's failures.
enum : uint8_t { kConnect = 30, kClosed, kRead, kBadHeader, kWrongSize, kPathTooLong };

class StreamSource final : public CameraSource {
 public:
  StreamSource(std::string path, CameraSpec spec)
      : path_(std::move(path)),
        spec_(spec),
        staging_(static_cast<std::size_t>(spec.width) * static_cast<std::size_t>(spec.height) * 3) {}
  ~StreamSource() override { disconnect(); }

  rt::Status open() override {
    if (!connect_now()) return rt::make_error(error_.text(), connect_errno_);
    return rt::Ok{};
  }

  GrabStatus grab(rt::FrameSlot& slot, int timeout_ms) override {
    const int64_t deadline = rt::now_ns() + static_cast<int64_t>(timeout_ms) * rt::kNsPerMs;
    if (!detail::slot_fits(spec_, slot, path_, error_)) return GrabStatus::Failed;
    if (fd_ < 0 && !connect_now()) {
      rt::sleep_until(deadline);
      return GrabStatus::Timeout;
    }
    if (header_got_ < stream::kHeaderBytes) {
      const GrabStatus st =
          read_into(head_buf_ + header_got_, stream::kHeaderBytes - header_got_, header_got_, deadline);
      if (st != GrabStatus::Frame) return st;
      if (!stream::decode(head_buf_, header_))
        return fail(detail::error_key(kBadHeader),
                    [&] { return path_ + ": not a nomad-sim frame stream (bad header)"; });
      if (header_.width != spec_.width || header_.height != spec_.height)
        return fail(detail::error_key(kWrongSize, header_.width, header_.height), [&] {
          return path_ + ": the simulator sends " + std::to_string(header_.width) + "x" +
                 std::to_string(header_.height) + " frames, configured " + std::to_string(spec_.width) + "x" +
                 std::to_string(spec_.height) + " (camera.width/height)";
        });
      payload_got_ = 0;
      torn_ = false;
      partial_slot_ = slot.data;
      convert_ = (header_.format == 1) != (spec_.format == rt::PixelFormat::Bgr8);
    }
    if (!convert_ && slot.data != partial_slot_) torn_ = true;  // the caller changed slots mid-frame
    uint8_t* dst = convert_ ? staging_.data() : slot.data;
    const GrabStatus st = read_into(dst + payload_got_, header_.payload_bytes - payload_got_, payload_got_, deadline);
    if (st != GrabStatus::Frame) return st;
    header_got_ = 0;
    if (torn_) return GrabStatus::Timeout;  // pixels split across two slots: drop the frame
    if (convert_) {
      const cv::Mat pixels(spec_.height, spec_.width, header_.format == 1 ? CV_8UC3 : CV_8UC1, staging_.data());
      if (detail::store_frame(pixels, spec_, slot, header_.seq, path_, error_) != GrabStatus::Frame)
        return GrabStatus::Failed;
    }
    slot.meta.seq = header_.seq;
    slot.meta.stamp_ns = header_.stamp_ns;
    slot.meta.width = spec_.width;
    slot.meta.height = spec_.height;
    slot.meta.format = spec_.format;
    error_.forget();
    return GrabStatus::Frame;
  }

  std::string describe() const override { return "nomad-sim stream " + path_; }
  const std::string& last_error() const override { return error_.text(); }

 private:
  // Records a failure that ends the connection; the next grab reconnects.
  template <typename Build>
  GrabStatus fail(uint64_t key, Build&& build) {
    error_.set(key, build);
    disconnect();
    return GrabStatus::Failed;
  }

  // A frame can span several grab() calls (a timeout mid-frame keeps what
  // arrived); the slot must stay the same until the frame completes, which
  // the capture thread guarantees by holding its slot until a Frame.
  GrabStatus read_into(uint8_t* dst, std::size_t want, std::size_t& got, int64_t deadline) {
    std::size_t done = 0;
    while (done < want) {
      const int64_t left = deadline - rt::now_ns();
      if (left <= 0) return GrabStatus::Timeout;
      pollfd p{fd_, POLLIN, 0};
      const int rc = poll(&p, 1, static_cast<int>((left + rt::kNsPerMs - 1) / rt::kNsPerMs));
      if (rc == 0) return GrabStatus::Timeout;
      const ssize_t n = rc > 0 ? ::read(fd_, dst + done, want - done) : -1;
      const int e = n < 0 ? errno : 0;
      if (n > 0) {
        done += static_cast<std::size_t>(n);
        got += static_cast<std::size_t>(n);
        continue;
      }
      if (e == EINTR || e == EAGAIN) continue;
      if (n == 0) return fail(detail::error_key(kClosed), [&] { return path_ + ": the simulator closed the stream"; });
      return fail(detail::error_key(kRead, static_cast<uint64_t>(e)), [&] { return path_ + ": " + std::strerror(e); });
    }
    return GrabStatus::Frame;
  }

  bool connect_now() {
    sockaddr_un addr{};
    if (path_.size() >= sizeof(addr.sun_path)) {
      error_.set(detail::error_key(kPathTooLong), [&] { return path_ + ": socket path too long"; });
      connect_errno_ = ENAMETOOLONG;
      return false;
    }
    fd_ = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    addr.sun_family = AF_UNIX;
    path_.copy(addr.sun_path, sizeof(addr.sun_path) - 1);
    if (fd_ < 0 || ::connect(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
      const int e = errno;
      connect_errno_ = e;
      error_.set(detail::error_key(kConnect, static_cast<uint64_t>(e)),
                 [&] { return path_ + ": cannot connect to the simulator's camera: " + std::strerror(e); });
      disconnect();
      return false;
    }
    header_got_ = 0;
    return true;
  }

  void disconnect() {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
    header_got_ = 0;
  }

  std::string path_;
  CameraSpec spec_;
  std::vector<uint8_t> staging_;  // one frame, 3 bytes a pixel: a frame in the other format lands here
  int fd_ = -1;
  int connect_errno_ = 0;
  uint8_t head_buf_[stream::kHeaderBytes] = {};
  std::size_t header_got_ = 0;
  std::size_t payload_got_ = 0;
  const uint8_t* partial_slot_ = nullptr;
  bool torn_ = false;
  bool convert_ = false;
  stream::FrameHeader header_;
  detail::ErrorText error_;
};

}  // namespace

std::unique_ptr<CameraSource> make_stream_source(const std::string& socket_path, const CameraSpec& spec) {
  return std::make_unique<StreamSource>(socket_path, spec);
}

}  // namespace fio
