// The one interface the capture thread reads frames through, whatever the
// camera is: a V4L2 device, a recorded sequence, the simulator's stream, or
// the synthetic test pattern used for dry runs. A source fills a frame-pool
// slot in place and says what happened; it never throws.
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

}  // namespace fio
