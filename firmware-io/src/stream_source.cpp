// The nomad-sim stream camera source: see fio/camera_source.hpp. Reads the
// header, then the pixels straight into the frame-pool slot; a frame that
// does not arrive whole within the wait is a timeout, and a closed socket
// makes the source reconnect on its next grab.
#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "fio/camera_source.hpp"
#include "fio/frame_stream.hpp"
#include "rt/clock.hpp"

namespace fio {
namespace {

class StreamSource final : public CameraSource {
 public:
  StreamSource(std::string path, CameraSpec spec) : path_(std::move(path)), spec_(spec) {}
  ~StreamSource() override { disconnect(); }

  rt::Status open() override {
    if (!connect_now()) return rt::make_error(error_);
    return rt::Ok{};
  }

  GrabStatus grab(rt::FrameSlot& slot, int timeout_ms) override {
    const int64_t deadline = rt::now_ns() + static_cast<int64_t>(timeout_ms) * rt::kNsPerMs;
    if (fd_ < 0 && !connect_now()) {
      rt::sleep_until(deadline);
      return GrabStatus::Timeout;
    }
    uint8_t head[stream::kHeaderBytes];
    if (header_got_ < sizeof head) {
      const GrabStatus st = read_into(head_buf_ + header_got_, sizeof head - header_got_, header_got_, deadline);
      if (st != GrabStatus::Frame) return st;
      std::memcpy(head, head_buf_, sizeof head);
      if (!stream::decode(head, header_)) {
        error_ = path_ + ": not a nomad-sim frame stream (bad header)";
        disconnect();
        return GrabStatus::Failed;
      }
      if (header_.payload_bytes > slot.capacity_bytes) {
        error_ = path_ + ": frame " + std::to_string(header_.width) + "x" + std::to_string(header_.height) +
                 " does not fit a frame-pool slot";
        disconnect();
        return GrabStatus::Failed;
      }
      payload_got_ = 0;
      torn_ = false;
      partial_slot_ = slot.data;
    }
    if (slot.data != partial_slot_) torn_ = true;  // the caller changed slots mid-frame
    const GrabStatus st = read_into(slot.data + payload_got_, header_.payload_bytes - payload_got_, payload_got_, deadline);
    if (st != GrabStatus::Frame) return st;
    header_got_ = 0;
    if (torn_) return GrabStatus::Timeout;  // pixels split across two slots: drop the frame
    slot.meta.seq = header_.seq;
    slot.meta.stamp_ns = header_.stamp_ns;
    slot.meta.width = header_.width;
    slot.meta.height = header_.height;
    slot.meta.format = header_.format == 1 ? rt::PixelFormat::Bgr8 : rt::PixelFormat::Gray8;
    return GrabStatus::Frame;
  }

  std::string describe() const override { return "nomad-sim stream " + path_; }
  const std::string& last_error() const override { return error_; }

 private:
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
      if (rc < 0 && errno == EINTR) continue;
      if (rc == 0) return GrabStatus::Timeout;
      const ssize_t n = rc > 0 ? ::read(fd_, dst + done, want - done) : -1;
      if (n > 0) {
        done += static_cast<std::size_t>(n);
        got += static_cast<std::size_t>(n);
        continue;
      }
      if (n < 0 && (errno == EINTR || errno == EAGAIN)) continue;
      error_ = path_ + (n == 0 ? ": the simulator closed the stream" : std::string(": ") + std::strerror(errno));
      disconnect();
      return GrabStatus::Failed;
    }
    return GrabStatus::Frame;
  }

  bool connect_now() {
    sockaddr_un addr{};
    if (path_.size() >= sizeof(addr.sun_path)) {
      error_ = path_ + ": socket path too long";
      return false;
    }
    fd_ = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    addr.sun_family = AF_UNIX;
    path_.copy(addr.sun_path, sizeof(addr.sun_path) - 1);
    if (fd_ < 0 || ::connect(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
      error_ = path_ + ": cannot connect to the simulator's camera: " + std::strerror(errno);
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
  int fd_ = -1;
  uint8_t head_buf_[stream::kHeaderBytes] = {};
  std::size_t header_got_ = 0;
  std::size_t payload_got_ = 0;
  const uint8_t* partial_slot_ = nullptr;
  bool torn_ = false;
  stream::FrameHeader header_;
  std::string error_;
};

}  // namespace

std::unique_ptr<CameraSource> make_stream_source(const std::string& socket_path, const CameraSpec& spec) {
  return std::make_unique<StreamSource>(socket_path, spec);
}

}  // namespace fio
