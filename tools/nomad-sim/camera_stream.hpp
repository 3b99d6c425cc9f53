// nomad-sim's camera output: serves rendered frames to one client at a time
// on a Unix stream socket (header from fio/frame_stream.hpp, then pixels),
// and records runs to a directory that navd's sequence source replays.
// A slow client never slows the simulation: a frame it cannot take is dropped
// and counted.
#pragma once

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include <atomic>
#include <condition_variable>
#include <cstdio>
#include <mutex>
#include <string>
#include <thread>

#include "rt/result.hpp"

namespace sim {

class CameraStream {
 public:
  CameraStream() = default;
  ~CameraStream();
  rt::Status listen(const std::string& path);
  // Hands a frame to the writer thread unless it is still busy with the last.
  void offer(const cv::Mat& frame, uint64_t seq, int64_t stamp_ns);
  uint64_t sent() const { return sent_; }
  uint64_t dropped_busy() const { return dropped_; }
  bool has_client() const { return client_ >= 0; }

 private:
  void writer();
  std::string path_;
  int listen_fd_ = -1;
  std::atomic<int> client_{-1};
  std::thread thread_;
  std::mutex mu_;
  std::condition_variable cv_;
  cv::Mat pending_;
  uint64_t pending_seq_ = 0;
  int64_t pending_stamp_ = 0;
  bool full_ = false;
  bool stop_ = false;
  std::atomic<uint64_t> sent_{0};
  std::atomic<uint64_t> dropped_{0};
};

// Writes frame_NNNNNN.pgm (grey) or .png (colour) and one JSON line per frame
// to poses.jsonl: ground-truth camera pose and the robot's odometry.
class Recorder {
 public:
  rt::Status open(const std::string& dir);
  ~Recorder();
  // One poses.jsonl line: frame, file and stamp_ns, then the fields of pose.
  void write(const cv::Mat& frame, uint64_t seq, int64_t stamp_ns, const nlohmann::ordered_json& pose);
  bool enabled() const { return poses_ != nullptr; }

 private:
  std::string dir_;
  FILE* poses_ = nullptr;
};

}  // namespace sim
