// Camera sources behind the capture thread's one interface: the real ViSP
// mire-2 sequence (visp-images-data) and an opencv-doc video as recorded
// sequences, a directory with non-image files in it, nomad-sim's frame stream
// between two processes, a stream that goes silent (stall), and a V4L2 device
// that is not there.
#include <doctest/doctest.h>

#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <opencv2/imgcodecs.hpp>

#include <atomic>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <thread>
#include <vector>

#include "fio/camera_source.hpp"
#include "fio/frame_stream.hpp"
#include "rt/clock.hpp"
#include "test_paths.hpp"

namespace {

struct SlotBuffer {
  std::vector<uint8_t> bytes;
  rt::FrameSlot slot;
  explicit SlotBuffer(std::size_t n) : bytes(n) { slot = rt::FrameSlot{{}, bytes.data(), n}; }
};

int drain(fio::CameraSource& src, rt::FrameSlot& slot, int limit, std::vector<rt::FrameMeta>* metas = nullptr) {
  int frames = 0;
  for (int i = 0; i < limit; ++i) {
    const fio::GrabStatus st = src.grab(slot, 1000);
    if (st == fio::GrabStatus::End) break;
    REQUIRE_MESSAGE(st == fio::GrabStatus::Frame, src.last_error());
    if (metas) metas->push_back(slot.meta);
    ++frames;
  }
  return frames;
}

}  // namespace

TEST_CASE("the ViSP mire-2 sequence replays every image, in name order, then ends") {
  const std::string dir = "/usr/share/visp-images-data/ViSP-images/mire-2";
  auto src = fio::make_sequence_source(dir, {640, 480, 0.0});
  REQUIRE(src->open().ok());
  SlotBuffer buf(640 * 480 * 3);
  std::vector<rt::FrameMeta> metas;
  const int n = drain(*src, buf.slot, 10000, &metas);
  std::size_t expected = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir)) expected += e.path().extension() == ".pgm";
  CHECK(n == static_cast<int>(expected));
  REQUIRE(!metas.empty());
  CHECK(metas.front().width == 384);
  CHECK(metas.front().height == 288);
  CHECK(metas.back().seq == expected);
  // The last frame in the slot is the last file.
  cv::Mat last = cv::imread(dir + "/image.0501.pgm", cv::IMREAD_GRAYSCALE);
  if (!last.empty()) CHECK(cv::norm(last, cv::Mat(288, 384, CV_8UC1, buf.bytes.data()), cv::NORM_INF) == 0);
  CHECK(src->grab(buf.slot, 10) == fio::GrabStatus::End);
}

TEST_CASE("an opencv-doc video replays as a sequence") {
  auto src = fio::make_sequence_source("/usr/share/doc/opencv-doc/examples/data/vtest.avi", {768, 576, 0.0});
  auto st = src->open();
  REQUIRE_MESSAGE(st.ok(), (st.ok() ? std::string() : st.error().message));
  SlotBuffer buf(768 * 576 * 3);
  std::vector<rt::FrameMeta> metas;
  CHECK(drain(*src, buf.slot, 50, &metas) == 50);
  CHECK(metas.back().width == 768);
  CHECK(metas.back().height == 576);
}

TEST_CASE("a recording directory's other files are ignored; pacing follows fps; oversize frames are refused") {
  const std::string dir = "/tmp/navd-test-seq-" + std::to_string(getpid());
  std::filesystem::create_directories(dir);
  for (int i = 0; i < 3; ++i)
    cv::imwrite(dir + "/frame_00000" + std::to_string(i) + ".png", cv::Mat(40, 60, CV_8UC1, cv::Scalar(i * 50)));
  std::ofstream(dir + "/poses.jsonl") << "{}\n";
  std::ofstream(dir + "/notes.txt") << "not an image\n";
  auto src = fio::make_sequence_source(dir, {60, 40, 20.0});
  REQUIRE(src->open().ok());
  SlotBuffer buf(60 * 40);
  const int64_t t0 = rt::now_ns();
  CHECK(drain(*src, buf.slot, 10) == 3);
  CHECK(rt::now_ns() - t0 >= 90 * rt::kNsPerMs);  // 3 frames at 20 fps: 100 ms after the first
  CHECK(buf.bytes[0] == 100);

  SlotBuffer tiny(10);
  auto again = fio::make_sequence_source(dir, {60, 40, 0.0});
  REQUIRE(again->open().ok());
  CHECK(again->grab(tiny.slot, 100) == fio::GrabStatus::Failed);
  CHECK(again->last_error().find("frame_000000.png: frame 60x40 does not fit") != std::string::npos);
  std::filesystem::remove_all(dir);

  auto missing = fio::make_sequence_source("/nonexistent/run", {60, 40, 0.0});
  auto err = missing->open();
  REQUIRE_FALSE(err.ok());
  CHECK(err.error().message == "/nonexistent/run: no such directory or video file");
}

TEST_CASE("nomad-sim's frame stream crosses a real socket between two processes") {
  const std::string sock = "/tmp/navd-test-cam-" + std::to_string(getpid());
  testutil::ChildProcess sim(testutil::bin("nomad-sim"),
                             {"--world", NAVD_SOURCE_DIR "/tools/nomad-sim/worlds/corridor.yaml", "--camera-socket", sock,
                              "--fps", "40"});
  REQUIRE(sim.read_line(5000).rfind("pty: ", 0) == 0);
  REQUIRE(sim.read_line(5000) == "camera: " + sock);
  auto src = fio::make_stream_source(sock, {640, 480, 40.0});
  REQUIRE(src->open().ok());
  SlotBuffer buf(640 * 480);
  std::vector<rt::FrameMeta> metas;
  CHECK(drain(*src, buf.slot, 20, &metas) == 20);
  for (std::size_t i = 1; i < metas.size(); ++i) {
    CHECK(metas[i].seq > metas[i - 1].seq);
    CHECK(metas[i].stamp_ns > metas[i - 1].stamp_ns);
  }
  CHECK(metas.back().width == 640);
  CHECK(rt::now_ns() - metas.back().stamp_ns < 200 * rt::kNsPerMs);  // fresh, same clock
  cv::Mat img(480, 640, CV_8UC1, buf.bytes.data());
  cv::Scalar mean, sd;
  cv::meanStdDev(img, mean, sd);
  CHECK(sd[0] > 10);
  sim.signal(SIGTERM);
  CHECK(sim.wait(5000) == 0);
}

TEST_CASE("a stream that goes silent times out instead of blocking, and a bad header is refused") {
  const std::string path = "/tmp/navd-test-silent-" + std::to_string(getpid());
  unlink(path.c_str());
  const int lfd = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  sockaddr_un a{};
  a.sun_family = AF_UNIX;
  path.copy(a.sun_path, sizeof(a.sun_path) - 1);
  REQUIRE(bind(lfd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0);
  REQUIRE(listen(lfd, 1) == 0);
  std::atomic<bool> done{false};
  std::thread server([&] {
    const int c = accept(lfd, nullptr, nullptr);
    fio::stream::FrameHeader h;
    h.width = 8;
    h.height = 4;
    h.payload_bytes = 32;
    std::vector<uint8_t> pix(32, 7);
    for (uint64_t s = 1; s <= 2; ++s) {
      h.seq = s;
      uint8_t head[fio::stream::kHeaderBytes];
      fio::stream::encode(h, head);
      (void)!write(c, head, sizeof head);
      (void)!write(c, pix.data(), 16);  // half a frame, then the rest
      usleep(20000);
      (void)!write(c, pix.data() + 16, 16);
    }
    while (!done) usleep(10000);  // silent, connection open: a stalled camera
    const char junk[fio::stream::kHeaderBytes] = "this is not a frame header";
    (void)!write(c, junk, sizeof junk);
    usleep(100000);
    close(c);
  });
  auto src = fio::make_stream_source(path, {8, 4, 30.0});
  REQUIRE(src->open().ok());
  SlotBuffer buf(64);
  CHECK(src->grab(buf.slot, 1000) == fio::GrabStatus::Frame);
  CHECK(buf.slot.meta.seq == 1);
  CHECK(src->grab(buf.slot, 1000) == fio::GrabStatus::Frame);
  const int64_t t0 = rt::now_ns();
  CHECK(src->grab(buf.slot, 150) == fio::GrabStatus::Timeout);
  const int64_t waited = rt::now_ns() - t0;
  CHECK(waited >= 140 * rt::kNsPerMs);
  CHECK(waited < 400 * rt::kNsPerMs);
  done = true;
  CHECK(src->grab(buf.slot, 2000) == fio::GrabStatus::Failed);
  CHECK(src->last_error() == path + ": not a nomad-sim frame stream (bad header)");
  server.join();
  close(lfd);
  unlink(path.c_str());
}

TEST_CASE("a V4L2 device that is not there is a clear error") {
  auto src = fio::make_v4l2_source("/dev/video-nonexistent", {640, 480, 30.0}, "YUYV");
  auto st = src->open();
  REQUIRE_FALSE(st.ok());
  CHECK(st.error().message == "/dev/video-nonexistent: cannot open as a V4L2 camera");
}

TEST_CASE("a run recorded by nomad-sim replays through the sequence source, with a pose per frame") {
  const std::string dir = "/tmp/navd-test-record-" + std::to_string(getpid());
  std::filesystem::remove_all(dir);
  testutil::ChildProcess sim(testutil::bin("nomad-sim"),
                             {"--world", NAVD_SOURCE_DIR "/tools/nomad-sim/worlds/l_corner.yaml", "--record", dir,
                              "--fps", "20", "--duration", "1.0", "--camera-socket", dir + ".sock"});
  REQUIRE(sim.wait(10000) == 0);
  std::ifstream poses(dir + "/poses.jsonl");
  std::string line;
  int pose_lines = 0;
  while (std::getline(poses, line)) {
    CHECK(line.find("\"camera_position\"") != std::string::npos);
    CHECK(line.find("\"odom_x\"") != std::string::npos);
    ++pose_lines;
  }
  CHECK(pose_lines >= 15);
  auto src = fio::make_sequence_source(dir, {640, 480, 0.0});
  REQUIRE(src->open().ok());
  SlotBuffer buf(640 * 480);
  std::vector<rt::FrameMeta> metas;
  CHECK(drain(*src, buf.slot, 1000, &metas) == pose_lines);
  CHECK(metas.front().width == 640);
  std::filesystem::remove_all(dir);
}
