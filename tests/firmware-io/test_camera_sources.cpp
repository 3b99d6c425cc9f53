// Camera sources behind the capture thread's one interface: every source
// delivers exactly the configured size and pixel format (grey and colour in,
// grey and colour out), refuses other sizes naming the file or stream, says
// what a sequence of unreadable images does, paces without bursting, and
// grabs without allocating once warm. Real parts: the ViSP mire-2 sequence
// (visp-images-data), an opencv-doc video, nomad-sim's stream between two
// processes, an in-test stream server on a real socket, and a V4L2 device
// that is not there (this machine has no camera).
#include <doctest/doctest.h>

#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <array>
#include <atomic>
#include <cerrno>
#include <csignal>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <thread>
#include <vector>

#include "alloc_counter.hpp"
#include "fio/camera_source.hpp"
#include "fio/frame_stream.hpp"
#include "rt/clock.hpp"
#include "test_paths.hpp"

namespace {

using fio::GrabStatus;
using rt::PixelFormat;

struct SlotBuffer {
  std::vector<uint8_t> bytes;
  rt::FrameSlot slot;
  explicit SlotBuffer(std::size_t n) : bytes(n) { slot = rt::FrameSlot{{}, bytes.data(), n}; }
  cv::Mat image() const {
    return cv::Mat(slot.meta.height, slot.meta.width, slot.meta.format == PixelFormat::Bgr8 ? CV_8UC3 : CV_8UC1,
                   const_cast<uint8_t*>(bytes.data()));
  }
};

int drain(fio::CameraSource& src, rt::FrameSlot& slot, int limit, std::vector<rt::FrameMeta>* metas = nullptr) {
  int frames = 0;
  for (int i = 0; i < limit; ++i) {
    const GrabStatus st = src.grab(slot, 1000);
    if (st == GrabStatus::End) break;
    REQUIRE_MESSAGE(st == GrabStatus::Frame, src.last_error());
    if (metas) metas->push_back(slot.meta);
    ++frames;
  }
  return frames;
}

std::string open_error(fio::CameraSource& src) {
  const rt::Status st = src.open();
  return st.ok() ? std::string("(opened)") : st.error().message;
}

// A scratch directory removed at the end of the test.
struct TempDir {
  std::string path;
  explicit TempDir(const std::string& name) : path("/tmp/navd-test-" + name + "-" + std::to_string(getpid())) {
    std::filesystem::remove_all(path);
    std::filesystem::create_directories(path);
  }
  ~TempDir() { std::filesystem::remove_all(path); }
  std::string operator/(const std::string& file) const { return path + "/" + file; }
};

// An in-test nomad-sim: serves the given frames (grey or BGR Mats) on a Unix
// socket to one client, `repeat` times over, then keeps the connection open
// until destroyed. Everything it sends is encoded up front, so it does not
// allocate while a test counts the source's allocations.
class FrameServer {
 public:
  FrameServer(const std::string& path, const std::vector<cv::Mat>& frames, int repeat) : path_(path) {
    uint64_t seq = 0;
    for (int r = 0; r < repeat; ++r) {
      for (const cv::Mat& f : frames) {
        fio::stream::FrameHeader h;
        h.format = f.channels() == 3 ? 1 : 0;
        h.width = static_cast<uint16_t>(f.cols);
        h.height = static_cast<uint16_t>(f.rows);
        h.payload_bytes = static_cast<uint32_t>(f.total() * f.elemSize());
        h.seq = ++seq;
        h.stamp_ns = rt::now_ns();
        const std::size_t at = bytes_.size();
        bytes_.resize(at + fio::stream::kHeaderBytes + h.payload_bytes);
        fio::stream::encode(h, bytes_.data() + at);
        std::memcpy(bytes_.data() + at + fio::stream::kHeaderBytes, f.data, h.payload_bytes);
      }
    }
    unlink(path.c_str());
    listen_fd_ = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    path.copy(a.sun_path, sizeof(a.sun_path) - 1);
    REQUIRE(bind(listen_fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0);
    REQUIRE(listen(listen_fd_, 1) == 0);
    thread_ = std::thread([this] {
      client_ = accept(listen_fd_, nullptr, nullptr);
      std::size_t done = 0;
      while (client_ >= 0 && done < bytes_.size()) {
        const ssize_t w = send(client_, bytes_.data() + done, bytes_.size() - done, MSG_NOSIGNAL);
        if (w <= 0) break;
        done += static_cast<std::size_t>(w);
      }
      while (!stop_) usleep(5000);
    });
  }
  ~FrameServer() {
    stop_ = true;
    if (client_ < 0) shutdown(listen_fd_, SHUT_RDWR);  // unblocks accept when nobody came
    thread_.join();
    if (client_ >= 0) close(client_);
    close(listen_fd_);
    unlink(path_.c_str());
  }

 private:
  std::string path_;
  std::vector<uint8_t> bytes_;
  int listen_fd_ = -1;
  std::atomic<int> client_{-1};
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

cv::Mat grey_frame(int w, int h, uint8_t base) {
  cv::Mat m(h, w, CV_8UC1);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) m.at<uint8_t>(y, x) = static_cast<uint8_t>(base + x + y);
  return m;
}

cv::Mat colour_frame(int w, int h) {
  cv::Mat m(h, w, CV_8UC3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      m.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<uint8_t>(200 - x), static_cast<uint8_t>(100 + y), 50);
  return m;
}

// Grabs one frame per image in `inputs` and checks each came out in `want`'s
// format, converted as OpenCV converts it.
void check_converted(fio::CameraSource& src, PixelFormat want, const std::vector<cv::Mat>& inputs) {
  SlotBuffer buf(inputs.front().total() * 3);
  for (const cv::Mat& in : inputs) {
    REQUIRE_MESSAGE(src.grab(buf.slot, 1000) == GrabStatus::Frame, src.last_error());
    CHECK(buf.slot.meta.format == want);
    CHECK(buf.slot.meta.width == in.cols);
    CHECK(buf.slot.meta.height == in.rows);
    cv::Mat expect = in;
    if (in.channels() != rt::bytes_per_pixel(want))
      cv::cvtColor(in, expect, want == PixelFormat::Gray8 ? cv::COLOR_BGR2GRAY : cv::COLOR_GRAY2BGR);
    CHECK(cv::norm(buf.image(), expect, cv::NORM_INF) == 0);
  }
}

}  // namespace

TEST_CASE("the synthetic source renders the configured size in grey and in BGR") {
  SlotBuffer grey(64 * 48), bgr(64 * 48 * 3);
  auto g = fio::make_synthetic_source({64, 48, 0.0, PixelFormat::Gray8});
  auto c = fio::make_synthetic_source({64, 48, 0.0, PixelFormat::Bgr8});
  REQUIRE(g->open().ok());
  REQUIRE(c->open().ok());
  REQUIRE(g->grab(grey.slot, 100) == GrabStatus::Frame);
  REQUIRE(c->grab(bgr.slot, 100) == GrabStatus::Frame);
  CHECK(grey.slot.meta.format == PixelFormat::Gray8);
  CHECK(bgr.slot.meta.format == PixelFormat::Bgr8);
  CHECK(bgr.slot.meta.width == 64);
  CHECK(bgr.slot.meta.height == 48);
  // The same pattern: each BGR pixel is the grey pixel three times.
  cv::Mat back;
  cv::cvtColor(bgr.image(), back, cv::COLOR_BGR2GRAY);
  CHECK(cv::norm(back, grey.image(), cv::NORM_INF) == 0);
  std::vector<cv::Mat> planes;
  cv::split(bgr.image(), planes);
  CHECK(cv::norm(planes[0], planes[2], cv::NORM_INF) == 0);

  SlotBuffer small(64 * 48);  // holds grey, not BGR
  CHECK(c->grab(small.slot, 100) == GrabStatus::Failed);
  CHECK(c->last_error() == "synthetic camera: frame-pool slot of 3072 bytes < one 64x48 BGR frame");
}

TEST_CASE("paced sources restart their schedule after a late grab instead of bursting") {
  auto src = fio::make_synthetic_source({32, 24, 20.0});
  REQUIRE(src->open().ok());
  SlotBuffer buf(32 * 24);
  REQUIRE(src->grab(buf.slot, 1000) == GrabStatus::Frame);
  usleep(400000);  // the consumer falls eight periods behind
  REQUIRE(src->grab(buf.slot, 1000) == GrabStatus::Frame);
  const int64_t late = rt::now_ns();
  REQUIRE(src->grab(buf.slot, 1000) == GrabStatus::Frame);
  REQUIRE(src->grab(buf.slot, 1000) == GrabStatus::Frame);
  CHECK(rt::now_ns() - late >= 90 * rt::kNsPerMs);  // two periods of 50 ms, not eight frames at once
  // A frame not due within the wait is a timeout.
  CHECK(src->grab(buf.slot, 5) == GrabStatus::Timeout);
}

TEST_CASE("the ViSP mire-2 sequence replays every image, in name order, then ends") {
  const std::string dir = "/usr/share/visp-images-data/ViSP-images/mire-2";
  auto src = fio::make_sequence_source(dir, {384, 288, 0.0});
  REQUIRE(src->open().ok());
  SlotBuffer buf(384 * 288 * 3);
  std::vector<rt::FrameMeta> metas;
  const int n = drain(*src, buf.slot, 10000, &metas);
  std::size_t expected = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir)) expected += e.path().extension() == ".pgm";
  CHECK(n == static_cast<int>(expected));
  REQUIRE(!metas.empty());
  CHECK(metas.front().width == 384);
  CHECK(metas.front().height == 288);
  CHECK(metas.back().seq == expected);
  // The last frame in the slot is the last file, as OpenCV reads it.
  cv::Mat last = cv::imread(dir + "/image.0501.pgm", cv::IMREAD_GRAYSCALE);
  REQUIRE_FALSE(last.empty());
  CHECK(cv::norm(last, buf.image(), cv::NORM_INF) == 0);
  CHECK(src->grab(buf.slot, 10) == GrabStatus::End);
  CHECK(src->last_error() == dir + ": the recording ended after " + std::to_string(expected) + " frames");

  auto wrong = fio::make_sequence_source(dir, {640, 480, 0.0});
  CHECK(open_error(*wrong) == dir + "/image.0001.pgm: frames are 384x288, configured 640x480 (camera.width/height)");
}

TEST_CASE("a sequence of grey and colour images comes out in the configured format") {
  TempDir dir("seq-formats");
  const cv::Mat grey = grey_frame(40, 30, 10);
  const cv::Mat colour = colour_frame(40, 30);
  cv::imwrite(dir / "a.pgm", grey);
  cv::imwrite(dir / "b.png", colour);
  {  // a PGM whose header carries a comment, as other tools write them
    std::ofstream f(dir / "c.pgm", std::ios::binary);
    f << "P5\n# made by hand\n40 30\n255\n";
    f.write(reinterpret_cast<const char*>(grey.data), static_cast<std::streamsize>(grey.total()));
  }
  for (const PixelFormat want : {PixelFormat::Gray8, PixelFormat::Bgr8}) {
    CAPTURE(static_cast<int>(want));
    auto src = fio::make_sequence_source(dir.path, {40, 30, 0.0, want});
    REQUIRE(src->open().ok());
    check_converted(*src, want, {grey, colour, grey});
    SlotBuffer buf(40 * 30 * 3);
    CHECK(src->grab(buf.slot, 100) == GrabStatus::End);
  }
}

TEST_CASE("a sequence with unreadable or wrongly sized images: open refuses the first, a later one fails once") {
  TempDir dir("seq-bad");
  cv::imwrite(dir / "f1.pgm", grey_frame(40, 30, 0));
  std::ofstream(dir / "f2.png") << "not a png";
  cv::imwrite(dir / "f3.pgm", grey_frame(20, 10, 0));
  cv::imwrite(dir / "f4.pgm", grey_frame(40, 30, 5));
  auto src = fio::make_sequence_source(dir.path, {40, 30, 0.0});
  REQUIRE(src->open().ok());
  SlotBuffer buf(40 * 30);
  CHECK(src->grab(buf.slot, 100) == GrabStatus::Frame);
  CHECK(src->grab(buf.slot, 100) == GrabStatus::Failed);
  CHECK(src->last_error() == dir / "f2.png: not a readable image");
  CHECK(src->grab(buf.slot, 100) == GrabStatus::Failed);
  CHECK(src->last_error() == dir / "f3.pgm: frame is 20x10, configured 40x30 (camera.width/height)");
  CHECK(src->grab(buf.slot, 100) == GrabStatus::Frame);
  CHECK(buf.slot.meta.seq == 2);
  CHECK(buf.bytes[0] == 5);
  CHECK(src->grab(buf.slot, 100) == GrabStatus::End);
  CHECK(src->grab(buf.slot, 100) == GrabStatus::End);
  CHECK(src->last_error() == dir.path + ": the recording ended after 2 frames");

  std::filesystem::remove(dir / "f1.pgm");  // now the first image is unreadable
  auto first_bad = fio::make_sequence_source(dir.path, {40, 30, 0.0});
  CHECK(open_error(*first_bad) == dir / "f2.png: not a readable image (the sequence's first)");

  TempDir all_bad("seq-all-bad");
  std::ofstream(all_bad / "x.pgm") << "P5\n";
  std::ofstream(all_bad / "y.jpg") << "";
  auto none = fio::make_sequence_source(all_bad.path, {40, 30, 0.0});
  CHECK(open_error(*none) == all_bad / "x.pgm: not a readable image (the sequence's first)");
}

TEST_CASE("an opencv-doc video replays as a sequence, in grey and in BGR, and must match the configured size") {
  const std::string video = "/usr/share/doc/opencv-doc/examples/data/vtest.avi";
  auto grey = fio::make_sequence_source(video, {768, 576, 0.0, PixelFormat::Gray8});
  auto bgr = fio::make_sequence_source(video, {768, 576, 0.0, PixelFormat::Bgr8});
  REQUIRE(open_error(*grey) == "(opened)");
  REQUIRE(open_error(*bgr) == "(opened)");
  SlotBuffer g(768 * 576), c(768 * 576 * 3);
  std::vector<rt::FrameMeta> metas;
  CHECK(drain(*grey, g.slot, 50, &metas) == 50);
  CHECK(drain(*bgr, c.slot, 50) == 50);
  CHECK(metas.back().width == 768);
  CHECK(metas.back().height == 576);
  CHECK(g.slot.meta.format == PixelFormat::Gray8);
  CHECK(c.slot.meta.format == PixelFormat::Bgr8);
  cv::Mat back;
  cv::cvtColor(c.image(), back, cv::COLOR_BGR2GRAY);
  CHECK(cv::norm(back, g.image(), cv::NORM_INF) == 0);  // frame 50 of each, converted as OpenCV converts

  auto wrong = fio::make_sequence_source(video, {640, 480, 0.0});
  CHECK(open_error(*wrong) == video + ": frames are 768x576, configured 640x480 (camera.width/height)");
}

TEST_CASE("a recording directory's other files are ignored; pacing follows fps; a small slot is refused") {
  TempDir dir("seq");
  for (int i = 0; i < 3; ++i)
    cv::imwrite(dir / ("frame_00000" + std::to_string(i) + ".png"), cv::Mat(40, 60, CV_8UC1, cv::Scalar(i * 50)));
  std::ofstream(dir / "poses.jsonl") << "{}\n";
  std::ofstream(dir / "notes.txt") << "not an image\n";
  auto src = fio::make_sequence_source(dir.path, {60, 40, 20.0});
  REQUIRE(src->open().ok());
  SlotBuffer buf(60 * 40);
  const int64_t t0 = rt::now_ns();
  CHECK(drain(*src, buf.slot, 10) == 3);
  CHECK(rt::now_ns() - t0 >= 90 * rt::kNsPerMs);  // 3 frames at 20 fps: 100 ms after the first
  CHECK(buf.bytes[0] == 100);

  SlotBuffer tiny(10);
  auto again = fio::make_sequence_source(dir.path, {60, 40, 0.0});
  REQUIRE(again->open().ok());
  CHECK(again->grab(tiny.slot, 100) == GrabStatus::Failed);
  CHECK(again->last_error() == dir.path + ": frame-pool slot of 10 bytes < one 60x40 grey frame");

  auto missing = fio::make_sequence_source("/nonexistent/run", {60, 40, 0.0});
  CHECK(open_error(*missing) == "/nonexistent/run: no such directory or video file");
}

TEST_CASE("the stream source converts grey and colour streams to the configured format and refuses other sizes") {
  const std::string path = "/tmp/navd-test-fmt-" + std::to_string(getpid());
  const cv::Mat grey = grey_frame(16, 8, 20);
  const cv::Mat colour = colour_frame(16, 8);
  for (const PixelFormat want : {PixelFormat::Gray8, PixelFormat::Bgr8}) {
    CAPTURE(static_cast<int>(want));
    FrameServer server(path, {grey, colour, grey_frame(8, 8, 0)}, 1);
    auto src = fio::make_stream_source(path, {16, 8, 30.0, want});
    REQUIRE(src->open().ok());
    check_converted(*src, want, {grey, colour});
    SlotBuffer buf(16 * 8 * 3);
    CHECK(src->grab(buf.slot, 1000) == GrabStatus::Failed);
    CHECK(src->last_error() == path + ": the simulator sends 8x8 frames, configured 16x8 (camera.width/height)");
  }
}

TEST_CASE("nomad-sim's frame stream crosses a real socket between two processes, grey and --colour") {
  const std::string sock = "/tmp/navd-test-cam-" + std::to_string(getpid());
  for (const bool colour_stream : {false, true}) {
    for (const PixelFormat want : {PixelFormat::Gray8, PixelFormat::Bgr8}) {
      CAPTURE(colour_stream);
      CAPTURE(static_cast<int>(want));
      std::vector<std::string> args{"--world", NAVD_SOURCE_DIR "/tools/nomad-sim/worlds/corridor.yaml",
                                    "--camera-socket", sock, "--fps", "40"};
      if (colour_stream) args.push_back("--colour");
      testutil::ChildProcess sim(testutil::bin("nomad-sim"), args);
      REQUIRE(sim.read_line(5000).rfind("pty: ", 0) == 0);
      REQUIRE(sim.read_line(5000) == "camera: " + sock);
      auto src = fio::make_stream_source(sock, {640, 480, 40.0, want});
      REQUIRE(src->open().ok());
      SlotBuffer buf(640 * 480 * 3);
      std::vector<rt::FrameMeta> metas;
      CHECK(drain(*src, buf.slot, 10, &metas) == 10);
      for (std::size_t i = 1; i < metas.size(); ++i) {
        CHECK(metas[i].seq > metas[i - 1].seq);
        CHECK(metas[i].stamp_ns > metas[i - 1].stamp_ns);
      }
      CHECK(metas.back().width == 640);
      CHECK(metas.back().format == want);
      const int64_t age = rt::now_ns() - metas.back().stamp_ns;
      CHECK(age >= 0);  // the same clock: another clock would be decades off
      CHECK(age < 2 * rt::kNsPerSec);
      cv::Scalar mean, sd;
      cv::meanStdDev(buf.image(), mean, sd);
      CHECK(sd[0] > 10);
      sim.signal(SIGTERM);
      CHECK(sim.wait(5000) == 0);
    }
  }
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
  CHECK(src->grab(buf.slot, 1000) == GrabStatus::Frame);
  CHECK(buf.slot.meta.seq == 1);
  CHECK(src->grab(buf.slot, 1000) == GrabStatus::Frame);
  const int64_t t0 = rt::now_ns();
  CHECK(src->grab(buf.slot, 150) == GrabStatus::Timeout);
  const int64_t waited = rt::now_ns() - t0;
  CHECK(waited >= 140 * rt::kNsPerMs);
  CHECK(waited < 400 * rt::kNsPerMs);
  done = true;
  CHECK(src->grab(buf.slot, 2000) == GrabStatus::Failed);
  CHECK(src->last_error() == path + ": not a nomad-sim frame stream (bad header)");
  server.join();
  close(lfd);
  unlink(path.c_str());
  // The simulator is gone: each grab is a timeout, with the reason kept.
  CHECK(src->grab(buf.slot, 10) == GrabStatus::Timeout);
  CHECK(src->last_error() == path + ": cannot connect to the simulator's camera: No such file or directory");
}

TEST_CASE("a V4L2 device that is not there is a clear error") {
  auto src = fio::make_v4l2_source("/dev/video-nonexistent", {640, 480, 30.0}, "YUYV");
  CHECK(open_error(*src) == "/dev/video-nonexistent: cannot open as a V4L2 camera");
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
  CHECK(pose_lines >= 5);  // 20 at 20 fps for 1 s, fewer on a loaded machine
  auto src = fio::make_sequence_source(dir, {640, 480, 0.0});
  REQUIRE(src->open().ok());
  SlotBuffer buf(640 * 480);
  std::vector<rt::FrameMeta> metas;
  CHECK(drain(*src, buf.slot, 1000, &metas) == pose_lines);
  CHECK(metas.front().width == 640);
  std::filesystem::remove_all(dir);
}

namespace {

// Grabs `n` times inside a counting scope after `warm` uncounted grabs, and
// returns the allocations; statuses land in a preallocated array.
uint64_t allocations_in_grabs(fio::CameraSource& src, rt::FrameSlot& slot, int warm, int n, GrabStatus expect,
                              int timeout_ms = 1000) {
  for (int i = 0; i < warm; ++i) REQUIRE_MESSAGE(src.grab(slot, timeout_ms) == expect, src.last_error());
  std::array<GrabStatus, 16> got{};
  REQUIRE(n <= static_cast<int>(got.size()));
  uint64_t count = 0;
  {
    testutil::CountAllocations counter;
    for (int i = 0; i < n; ++i) got[static_cast<std::size_t>(i)] = src.grab(slot, timeout_ms);
    count = counter.count();
  }
  for (int i = 0; i < n; ++i) CHECK_MESSAGE(got[static_cast<std::size_t>(i)] == expect, src.last_error());
  return count;
}

}  // namespace

TEST_CASE("the allocation counter sees new and malloc") {
  if (!testutil::alloc_counting_available()) return;  // sanitizer builds keep their own allocator
  testutil::CountAllocations counter;
  int* volatile n = new int(3);  // volatile: the compiler may not elide the pair
  delete n;
  CHECK(counter.count() == 1);
  void* volatile m = malloc(10);
  free(m);
  CHECK(counter.count() == 2);
  cv::Mat pixels(4, 4, CV_8UC1);  // OpenCV's own allocator
  CHECK(counter.count() > 2);
}

TEST_CASE("once warm, grabs do not allocate: synthetic, PGM sequence, stream, and a stream whose simulator is down") {
  if (!testutil::alloc_counting_available()) {
    MESSAGE("allocation counting is not available in a sanitizer build");
    return;
  }
  SlotBuffer buf(640 * 480 * 3);
  for (const PixelFormat want : {PixelFormat::Gray8, PixelFormat::Bgr8}) {
    CAPTURE(static_cast<int>(want));
    auto synthetic = fio::make_synthetic_source({640, 480, 0.0, want});
    REQUIRE(synthetic->open().ok());
    CHECK(allocations_in_grabs(*synthetic, buf.slot, 2, 10, GrabStatus::Frame) == 0);

    TempDir dir("seq-alloc");
    for (int i = 0; i < 10; ++i) cv::imwrite(dir / cv::format("f%d.pgm", i), grey_frame(640, 480, i));
    auto sequence = fio::make_sequence_source(dir.path, {640, 480, 0.0, want});
    REQUIRE(sequence->open().ok());
    CHECK(allocations_in_grabs(*sequence, buf.slot, 2, 8, GrabStatus::Frame) == 0);
    CHECK(allocations_in_grabs(*sequence, buf.slot, 1, 5, GrabStatus::End) == 0);

    const std::string path = "/tmp/navd-test-alloc-" + std::to_string(getpid());
    FrameServer server(path, {grey_frame(640, 480, 0), colour_frame(640, 480)}, 8);
    auto stream = fio::make_stream_source(path, {640, 480, 30.0, want});
    REQUIRE(stream->open().ok());
    CHECK(allocations_in_grabs(*stream, buf.slot, 2, 12, GrabStatus::Frame) == 0);  // both formats, converted
  }
  auto down = fio::make_stream_source("/tmp/navd-test-no-simulator", {640, 480, 30.0});
  const rt::Status refused = down->open();
  REQUIRE_FALSE(refused.ok());
  CHECK(refused.error().code == ENOENT);
  CHECK(allocations_in_grabs(*down, buf.slot, 1, 5, GrabStatus::Timeout, 5) == 0);
  CHECK(down->last_error().find("cannot connect") != std::string::npos);
}
