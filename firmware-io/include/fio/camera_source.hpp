// The one interface the capture thread reads frames through, whatever the
// camera is: a V4L2 device, a recorded sequence, the simulator's stream, or
// the synthetic test pattern used for dry runs. A source fills a frame-pool
// slot in place and says what happened; it never throws.
//
// Every source delivers exactly the configured CameraSpec: spec.width x
// spec.height in spec.format, whatever the device, file or stream holds.
// Pixel formats are converted (grey, BGR, BGRA in; grey or BGR out); a frame
// of another size is refused (Failed, naming the file or device and both
// sizes) and never resized: the calibration and the taught routes belong to
// one image size. Where the size is known up front (V4L2 after negotiation,
// a video file, a directory's first image) open() refuses instead.
//
// Once warm, grab() does not allocate, neither while frames flow nor while a
// source keeps failing the same way (its message is built when the failure
// changes), except inside OpenCV's decoders: V4L2 capture, video files and
// PNG or JPEG sequences allocate there; the synthetic source, the stream and
// PGM sequences (read directly) do not.
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include "rt/frame_pool.hpp"
#include "rt/result.hpp"

namespace fio {

enum class GrabStatus : uint8_t {
  Frame,    // the slot holds a new frame
  Timeout,  // nothing within the wait; try again
  End,      // a recorded sequence ran out
  Failed,   // this grab failed; see last_error(). Whether the next one can
            // succeed depends on the source (see each make_*_source)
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

// A moving test pattern paced at spec.fps (0: unpaced): lets every thread run
// with no camera attached. Grabs: Frame, or Timeout when the next frame is
// not due within the wait; Failed only for a slot too small for spec.
std::unique_ptr<CameraSource> make_synthetic_source(const CameraSpec& spec);

// A V4L2 device (a path such as /dev/video0, or an index) through OpenCV's
// V4L2 backend, asking for spec's size, rate and FOURCC (e.g. "YUYV",
// "MJPG"; empty: the driver's choice). Waits with VideoCapture::waitAny, so
// a silent camera is a timeout, not a hang. open() refuses a device that
// will not deliver spec's size. Grabs: Frame, Timeout, Failed (retrieve
// failed, or a frame of the wrong size; the next grab tries again).
std::unique_ptr<CameraSource> make_v4l2_source(const std::string& device, const CameraSpec& spec,
                                               const std::string& fourcc);

// A recorded sequence: a directory of images (PGM, PNG, JPEG, read in name
// order; other files are ignored) or a video file. spec.fps > 0 paces
// playback; 0 delivers frames as fast as they are taken. open() refuses a
// directory whose first image is unreadable or not spec's size, and a video
// whose frames are not spec's size, naming the file. Grabs: Frame per image;
// an image mid-sequence that is unreadable or of the wrong size is one Failed
// naming that file, and the next grab moves on to the next image; after the
// last image (or the video's last frame), End on every grab. Timeout only
// when paced and the next frame is not due within the wait.
std::unique_ptr<CameraSource> make_sequence_source(const std::string& path, const CameraSpec& spec);

// nomad-sim's frame stream on a Unix socket (fio/frame_stream.hpp);
// reconnects by itself when the simulator comes back. Grey and colour
// streams are converted to spec.format. Grabs: Frame; Timeout when no whole
// frame arrived within the wait, including while the simulator is down (the
// reason is in last_error()); Failed, then a reconnect on the next grab, when
// the simulator closed the stream, sent a bad header or a frame of another
// size (a misconfigured simulator fails again on every reconnect).
std::unique_ptr<CameraSource> make_stream_source(const std::string& socket_path, const CameraSpec& spec);

}  // namespace fio
