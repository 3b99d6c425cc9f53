// The one interface the capture thread reads frames through, whatever the
// camera is: a V4L2 device, a recorded sequence, the simulator's stream, or
// the synthetic test pattern used for dry runs. A source fills a frame-pool
// slot in place and says what happened; it never throws.
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include <opencv2/core/mat.hpp>

#include "rt/frame_pool.hpp"
#include "rt/result.hpp"

namespace fio {

enum class GrabStatus : uint8_t {
  Frame,    // the slot holds a new frame
  Timeout,  // nothing within the wait; try again
  End,      // a recorded sequence ran out
  Failed,   // the device vanished or errored; see last_error()
};

class CameraSource {
 public:
  virtual ~CameraSource() = default;
  virtual rt::Status open() = 0;
  // Waits at most timeout_ms for the next frame and writes it into slot.
  virtual GrabStatus grab(rt::FrameSlot& slot, int timeout_ms) = 0;
  virtual std::string describe() const = 0;
  virtual const std::string& last_error() const = 0;
};

struct CameraSpec {
  int width = 640;
  int height = 480;
  double fps = 30.0;
  rt::PixelFormat format = rt::PixelFormat::Gray8;
};

// A moving test pattern paced at spec.fps: lets every thread run with no
// camera attached.
std::unique_ptr<CameraSource> make_synthetic_source(const CameraSpec& spec);

// A V4L2 device (a path such as /dev/video0, or an index) through OpenCV's
// V4L2 backend, asking for spec's size, rate and FOURCC (e.g. "YUYV",
// "MJPG"; empty: the driver's choice). Waits with VideoCapture::waitAny, so
// a silent camera is a timeout, not a hang.
std::unique_ptr<CameraSource> make_v4l2_source(const std::string& device, const CameraSpec& spec,
                                               const std::string& fourcc);

// A recorded sequence: a directory of images (PGM, PNG, JPEG, read in name
// order; other files are ignored) or a video file. spec.fps > 0 paces
// playback; 0 delivers frames as fast as they are taken.
std::unique_ptr<CameraSource> make_sequence_source(const std::string& path, const CameraSpec& spec);

// nomad-sim's frame stream on a Unix socket (fio/frame_stream.hpp);
// reconnects by itself when the simulator comes back.
std::unique_ptr<CameraSource> make_stream_source(const std::string& socket_path, const CameraSpec& spec);

// Stores an image into a pool slot in spec.format; Failed (with a message in
// error) when it does not fit.
GrabStatus store_frame(const cv::Mat& image, rt::PixelFormat format, rt::FrameSlot& slot, uint64_t seq,
                       std::string& error);

}  // namespace fio
