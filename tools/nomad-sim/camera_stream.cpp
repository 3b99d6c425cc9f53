// CameraStream and Recorder: see camera_stream.hpp.
#include "camera_stream.hpp"

#include <fcntl.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <opencv2/imgcodecs.hpp>

#include <cerrno>
#include <cstring>
#include <filesystem>

#include "fio/frame_stream.hpp"

namespace sim {

CameraStream::~CameraStream() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  // A client that stopped reading would keep the writer in sendmsg.
  if (const int c = client_.load(); c >= 0) shutdown(c, SHUT_RDWR);
  if (thread_.joinable()) thread_.join();
  if (client_ >= 0) ::close(client_);
  if (listen_fd_ >= 0) ::close(listen_fd_);
  if (!path_.empty()) unlink(path_.c_str());
}

rt::Status CameraStream::listen(const std::string& path) {
  sockaddr_un addr{};
  if (path.size() >= sizeof(addr.sun_path)) return rt::make_error(path + ": socket path too long");
  path_ = path;
  unlink(path.c_str());
  listen_fd_ = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
  addr.sun_family = AF_UNIX;
  path.copy(addr.sun_path, sizeof(addr.sun_path) - 1);
  if (listen_fd_ < 0 || bind(listen_fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 ||
      ::listen(listen_fd_, 1) != 0) {
    const int err = errno;  // before the message is built: that may allocate
    return rt::make_error(path + ": cannot listen: " + std::strerror(err), err);
  }
  thread_ = std::thread([this] { writer(); });
  return rt::Ok{};
}

void CameraStream::offer(const cv::Mat& frame, uint64_t seq, int64_t stamp_ns) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (full_) {
      ++dropped_;
      return;
    }
    frame.copyTo(pending_);
    pending_seq_ = seq;
    pending_stamp_ = stamp_ns;
    full_ = true;
  }
  cv_.notify_one();
}

void CameraStream::writer() {
  cv::Mat frame;
  for (;;) {
    uint64_t seq = 0;
    int64_t stamp = 0;
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait(lock, [this] { return full_ || stop_; });
      if (stop_) return;
      std::swap(frame, pending_);
      seq = pending_seq_;
      stamp = pending_stamp_;
    }
    if (client_ < 0) {
      const int c = accept4(listen_fd_, nullptr, nullptr, SOCK_CLOEXEC);
      if (c >= 0) {
        // A client that stops reading for a second is dropped, not waited for.
        const timeval tv{1, 0};
        setsockopt(c, SOL_SOCKET, SO_SNDTIMEO, &tv, sizeof tv);
        client_ = c;
      }
    }
    if (client_ >= 0) {
      fio::stream::FrameHeader h;
      h.format = frame.channels() == 3 ? 1 : 0;
      h.width = static_cast<uint16_t>(frame.cols);
      h.height = static_cast<uint16_t>(frame.rows);
      h.payload_bytes = static_cast<uint32_t>(frame.total() * frame.elemSize());
      h.seq = seq;
      h.stamp_ns = stamp;
      uint8_t head[fio::stream::kHeaderBytes];
      fio::stream::encode(h, head);
      const iovec parts[2] = {{head, sizeof head}, {frame.data, h.payload_bytes}};
      std::size_t total = sizeof head + h.payload_bytes, done = 0;
      bool ok = true;
      while (done < total && ok) {
        msghdr m{};
        iovec v[2];
        int n = 0;
        std::size_t skip = done;
        for (const auto& p : parts) {
          if (skip >= p.iov_len) {
            skip -= p.iov_len;
            continue;
          }
          v[n++] = {static_cast<uint8_t*>(p.iov_base) + skip, p.iov_len - skip};
          skip = 0;
        }
        m.msg_iov = v;
        m.msg_iovlen = static_cast<std::size_t>(n);
        const ssize_t w = sendmsg(client_, &m, MSG_NOSIGNAL);
        if (w > 0) done += static_cast<std::size_t>(w);
        else if (w < 0 && errno == EINTR) continue;
        else ok = false;
      }
      if (ok) {
        ++sent_;
      } else {
        ::close(client_);  // the client went away; wait for the next one
        client_ = -1;
      }
    } else {
      ++dropped_;  // nobody is watching
    }
    std::lock_guard<std::mutex> lock(mu_);
    full_ = false;
  }
}

rt::Status Recorder::open(const std::string& dir) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) return rt::make_error(dir + ": cannot create: " + ec.message());
  dir_ = dir;
  poses_ = std::fopen((dir + "/poses.jsonl").c_str(), "w");
  if (!poses_) {
    const int err = errno;
    return rt::make_error(dir + "/poses.jsonl: " + std::strerror(err), err);
  }
  return rt::Ok{};
}

Recorder::~Recorder() {
  if (poses_) std::fclose(poses_);
}

void Recorder::write(const cv::Mat& frame, uint64_t seq, int64_t stamp_ns, const nlohmann::ordered_json& pose) {
  char name[64];
  std::snprintf(name, sizeof name, "frame_%06llu.%s", static_cast<unsigned long long>(seq),
                frame.channels() == 1 ? "pgm" : "png");
  cv::imwrite(dir_ + "/" + name, frame, {cv::IMWRITE_PNG_COMPRESSION, 1});
  nlohmann::ordered_json line = {{"frame", seq}, {"file", name}, {"stamp_ns", stamp_ns}};
  line.update(pose);
  std::fprintf(poses_, "%s\n", line.dump().c_str());
  std::fflush(poses_);
}

}  // namespace sim
